//! What a run tells its observers, as typed events.
//!
//! Every event a live view or a run folder needs passes here, in the order the run made it:
//! the phase it is in, each frame (metadata; pixels only to observers that ask, see
//! [`crate::observer`]), the tip estimate of that frame, each command sent to the manipulator,
//! cells started and finished, progress, warnings, one trace row per control frame, and the
//! end of the run (with the abort's cause and the safe exit when it stopped early). Events
//! carry the frame index they belong to, so an overlay drawn later lands on the right frame.
//!
//! Per-frame events hold plain numbers, no heap data, so emitting them does not allocate.

use mm_core::{Point2, Point3, Px, Um};
use mm_rig::{Command, RigErrorKind};
use serde::{Deserialize, Serialize};

use crate::follow::FollowerSpec;
use crate::trace::TraceRow;

/// The workflows of this crate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Workflow {
    /// Marker-free camera-robot calibration.
    Calibrate,
    /// Detection then tracking of the tip.
    Track,
    /// ROI self-focusing.
    Focus,
    /// Single-cell dissection.
    Dissect,
    /// Detect-focus-track-servo along a user's path.
    Dfts,
    /// Embryo deformation during injection.
    Deform,
}

impl Workflow {
    /// The name used in files and messages.
    pub fn name(self) -> &'static str {
        match self {
            Workflow::Calibrate => "calibrate",
            Workflow::Track => "track",
            Workflow::Focus => "focus",
            Workflow::Dissect => "dissect",
            Workflow::Dfts => "dfts",
            Workflow::Deform => "deform",
        }
    }
}

/// The step a run is in. Fault injection and the safe-exit tests address frames by phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Before the first frame.
    Setup,
    /// The tool moves so a detector finds the tip.
    Seek,
    /// A detector localises the tip (DFTS step 1).
    Detect,
    /// Self-focusing.
    Focus,
    /// The calibration trajectory.
    Calibrate,
    /// Fresh trajectories that validate a calibration.
    Validate,
    /// Imaging the specimen and segmenting it.
    Segment,
    /// Planning cuts or a path.
    Plan,
    /// Moving above the specimen between places.
    Transit,
    /// Coming down towards the specimen, above it.
    Approach,
    /// Sweeping the focal plane to find the apex's height.
    FocusSweep,
    /// Learning the tracker's background at the working focus.
    Background,
    /// Lowering the tool into the specimen.
    Lowering,
    /// Cutting along a path in the specimen.
    Cutting,
    /// Lifting the tool out of the specimen after a cut.
    Lifting,
    /// The visual servo along a user's path.
    Servo,
    /// Tracking a tool that moves on its own (or a recording).
    Tracking,
    /// Measuring frames of a recording or a simulated injection.
    Measure,
    /// The safe exit: stop, then lift clear.
    SafeExit,
    /// The run has ended.
    Done,
}

impl Phase {
    /// Every phase, in order.
    pub const ALL: [Phase; 20] = [
        Phase::Setup,
        Phase::Seek,
        Phase::Detect,
        Phase::Focus,
        Phase::Calibrate,
        Phase::Validate,
        Phase::Segment,
        Phase::Plan,
        Phase::Transit,
        Phase::Approach,
        Phase::FocusSweep,
        Phase::Background,
        Phase::Lowering,
        Phase::Cutting,
        Phase::Lifting,
        Phase::Servo,
        Phase::Tracking,
        Phase::Measure,
        Phase::SafeExit,
        Phase::Done,
    ];

    /// The name used in files, messages and `--sim-fault KIND@PHASE:FRAME`.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Setup => "setup",
            Phase::Seek => "seek",
            Phase::Detect => "detect",
            Phase::Focus => "focus",
            Phase::Calibrate => "calibrate",
            Phase::Validate => "validate",
            Phase::Segment => "segment",
            Phase::Plan => "plan",
            Phase::Transit => "transit",
            Phase::Approach => "approach",
            Phase::FocusSweep => "focus_sweep",
            Phase::Background => "background",
            Phase::Lowering => "lowering",
            Phase::Cutting => "cutting",
            Phase::Lifting => "lifting",
            Phase::Servo => "servo",
            Phase::Tracking => "tracking",
            Phase::Measure => "measure",
            Phase::SafeExit => "safe_exit",
            Phase::Done => "done",
        }
    }

    /// Parses a name.
    pub fn from_name(name: &str) -> Option<Phase> {
        Phase::ALL.into_iter().find(|p| p.name() == name)
    }
}

/// A frame was grabbed (pixels go separately, to observers that want them).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameMeta {
    /// Index in the camera's stream.
    pub index: u64,
    /// Exposure start, s on the rig's clock.
    pub time_s: f64,
    /// Exposure start, ns on the rig's clock (exact, for replays).
    pub timestamp_ns: u64,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
}

/// What the tip follower made of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TipState {
    /// No tip yet: the detector is still looking.
    Seeking,
    /// The tracker has the tip.
    Tracking,
    /// The tracker lost it (score below its threshold).
    Lost,
}

/// The tip estimate of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TipEstimate {
    /// The frame it belongs to.
    pub frame: u64,
    /// Seeking, tracking or lost.
    pub state: TipState,
    /// The tracker's measurement (template match), when it has one.
    pub measured_px: Option<Point2<Px>>,
    /// The Kalman filter's estimate (the prediction when lost); none while seeking.
    pub filtered_px: Option<Point2<Px>>,
    /// The tip in the robot frame through the run's calibration, once calibrated.
    pub robot_um: Option<Point2<Um>>,
    /// The tracker's NCC score.
    pub score: Option<f64>,
}

/// A command sent to the manipulator through the workspace and speed guard.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandSent {
    /// The last frame grabbed before it.
    pub after_frame: Option<u64>,
    /// When, s on the rig's clock.
    pub time_s: f64,
    /// What the workflow asked for.
    pub requested: Command,
    /// What reached the device after the guard (a velocity becomes a move bounded by the
    /// workspace; none when the guard refused it or only status was read).
    pub sent: Option<Command>,
    /// Whether the device accepted it.
    pub accepted: bool,
}

/// Which device a fault came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviceRole {
    /// The camera.
    Camera,
    /// The manipulator holding the tool.
    Manipulator,
    /// The focus drive.
    Focus,
}

/// Why a run stopped early.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum AbortCause {
    /// Someone asked it to stop (stop button, cancel token).
    Cancelled,
    /// The tracker lost the tip (its score fell below its threshold), or the detector never
    /// found it.
    LostTip,
    /// A device fault, timeout or disconnection.
    DeviceFault {
        /// Which device.
        device: DeviceRole,
        /// What kind of fault.
        fault: RigErrorKind,
    },
    /// The controller could not continue.
    Controller,
    /// An observer failed (a file could not be written, a viewer fell behind).
    Observer {
        /// The observer's name.
        observer: String,
    },
    /// Any other failure: a detector, the calibration, the planner, a check.
    Failed,
}

impl AbortCause {
    /// A short name for messages.
    pub fn name(&self) -> &'static str {
        match self {
            AbortCause::Cancelled => "cancelled",
            AbortCause::LostTip => "lost_tip",
            AbortCause::DeviceFault { .. } => "device_fault",
            AbortCause::Controller => "controller",
            AbortCause::Observer { .. } => "observer",
            AbortCause::Failed => "failed",
        }
    }
}

/// What the safe exit did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SafeExitReport {
    /// The Stop reached the device.
    pub stopped: bool,
    /// Why the Stop failed, when it did.
    pub stop_error: Option<String>,
    /// The tool was lifted to the clear height (the lift finished).
    pub lifted: bool,
    /// Why the lift failed or did not finish, when it did not.
    pub lift_error: Option<String>,
    /// Where the lift started, robot µm.
    pub lift_from_um: Option<Point3<Um>>,
    /// Where the tool ended, robot µm (as the device reports it).
    pub final_position_um: Option<Point3<Um>>,
}

impl SafeExitReport {
    /// A sentence for messages: what a person at the rig must know.
    pub fn summary(&self) -> String {
        match (self.stopped, self.lifted) {
            (true, true) => "motion stopped, tool lifted".to_owned(),
            (true, false) => format!(
                "motion stopped, but the tool could not be lifted ({})",
                self.lift_error.as_deref().unwrap_or("the lift did not finish")
            ),
            (false, _) => format!(
                "the Stop did not reach the manipulator ({}): check the rig by hand",
                self.stop_error.as_deref().unwrap_or("no answer")
            ),
        }
    }
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Ending {
    /// Every step finished.
    Completed,
    /// It stopped early, went through the safe exit, and says why.
    Stopped {
        /// The phase it stopped in.
        phase: Phase,
        /// Why.
        cause: AbortCause,
        /// The message, naming what failed.
        reason: String,
        /// What the safe exit did.
        safe_exit: SafeExitReport,
    },
}

impl Ending {
    /// Whether the run completed.
    pub fn is_completed(&self) -> bool {
        matches!(self, Ending::Completed)
    }
}

/// Progress of a run: how much is done and when it should end.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Units done.
    pub done: u64,
    /// Units in all.
    pub total: u64,
    /// What is counted.
    pub unit: ProgressUnit,
    /// Share done, 0..=1.
    pub fraction: f64,
    /// Wall-clock seconds left, extrapolated from the time so far.
    pub eta_s: Option<f64>,
}

/// What a run's progress counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProgressUnit {
    /// Cells (or figures) cut.
    Cells,
    /// Calibration points visited.
    Points,
    /// Frames processed.
    Frames,
    /// Reference steps of a path.
    Steps,
}

impl ProgressUnit {
    /// The plural noun, for a progress bar.
    pub fn name(self) -> &'static str {
        match self {
            ProgressUnit::Cells => "cells",
            ProgressUnit::Points => "points",
            ProgressUnit::Frames => "frames",
            ProgressUnit::Steps => "steps",
        }
    }
}

/// One planned path, for overlays.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannedPath {
    /// The cell it frees (the label), or 0 for a figure.
    pub cell: u32,
    /// The closed path, image px.
    pub points_px: Vec<Point2<Px>>,
}

/// What a follower was told to do besides observing frames (a replay repeats these).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "action", rename_all = "snake_case")]
pub enum FollowerAction {
    /// A new follower replaced the old one.
    Start {
        /// How it was built.
        spec: FollowerSpec,
    },
    /// The tracker restarted at a point another sensor gave.
    RestartAt {
        /// Where, image px.
        at: Point2<Px>,
        /// The time given, s.
        time_s: f64,
        /// Whether the restart took.
        accepted: bool,
    },
    /// A background is learnt at the current focal plane.
    RelearnBackground,
    /// Back to the background of every plane, restarted at a point.
    RestoreBackground {
        /// Where, image px.
        at: Point2<Px>,
        /// The time given, s.
        time_s: f64,
    },
    /// The tracker was dropped; the detector seeds a new one.
    Reset,
}

/// Everything a run tells its observers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// The run began.
    Started {
        /// Which workflow.
        workflow: Workflow,
        /// Where the frames come from ("simulator scene tissue seed 7", a rig file's name).
        source: String,
    },
    /// The run entered a phase.
    Phase {
        /// The phase.
        phase: Phase,
    },
    /// A frame was grabbed.
    Frame(FrameMeta),
    /// The tip estimate of a frame.
    Tip(TipEstimate),
    /// A command went to the manipulator.
    Command(CommandSent),
    /// The manipulator's status was read.
    Status {
        /// The last frame grabbed before it.
        after_frame: Option<u64>,
        /// Position, µm.
        position_um: Point3<Um>,
        /// Moving.
        moving: bool,
        /// A latched fault.
        fault: Option<RigErrorKind>,
    },
    /// The focus drive was moved.
    FocusMoved {
        /// The last frame grabbed before it.
        after_frame: Option<u64>,
        /// The new focal height, µm in the drive's scale.
        z_um: f64,
    },
    /// The follower was told something (for replay).
    Follower {
        /// The last frame grabbed before it.
        after_frame: Option<u64>,
        /// What.
        action: FollowerAction,
    },
    /// A calibration was fitted.
    Calibrated {
        /// The method.
        method: String,
        /// `robot_from_image` as the rows `[a, b, tx], [c, d, ty]`.
        robot_from_image: [[f64; 3]; 2],
        /// Mean residual on the calibration points, µm.
        residual_mean_um: f64,
        /// Points used.
        points: usize,
    },
    /// Paths were planned.
    Planned {
        /// The paths, in cutting order.
        paths: Vec<PlannedPath>,
        /// Cells refused, with the reason.
        refused: Vec<(u32, String)>,
    },
    /// Work on a cell (or a figure) began.
    CellStarted {
        /// The label.
        cell: u32,
        /// Its place in the order, from 0.
        index: usize,
        /// Cells planned.
        count: usize,
    },
    /// A cell (or a figure) is done.
    CellFinished {
        /// The label.
        cell: u32,
        /// The whole path was followed.
        completed: bool,
        /// The simulator's verdict (intact, damaged, not_freed), when there is one.
        outcome: Option<String>,
        /// Mean path error, µm, when measured.
        path_error_mean_um: Option<f64>,
    },
    /// Progress and ETA.
    Progress(Progress),
    /// What the run is doing, for a person watching (a log line).
    Info {
        /// The message.
        message: String,
    },
    /// Something a person should know, which did not stop the run.
    Warning {
        /// The message.
        message: String,
    },
    /// A row of the run's per-frame trace.
    Trace(TraceRow),
    /// The run stopped early (the safe exit follows).
    Aborted {
        /// The phase.
        phase: Phase,
        /// Why.
        cause: AbortCause,
        /// The message.
        reason: String,
    },
    /// The safe exit is done.
    SafeExit(SafeExitReport),
    /// The run has ended.
    Finished {
        /// How.
        ending: Ending,
    },
}
