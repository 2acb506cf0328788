//! One run of a workflow on a rig: the frame loop's services and the one safe exit.
//!
//! A [`Run`] borrows a [`Rig`] for the length of one workflow and owns what the workflow needs
//! every frame: the frame buffer, the tip follower, the observers and the cancel token. Every
//! frame the run grabs goes through [`Run::grab`], which first checks the cancel token and the
//! observers, so a stop request or a failed observer is seen within one frame. Every command
//! goes through [`Run::send`], so the guard and the observers see it.
//!
//! ## The safe exit
//! A workflow's body returns `Result<(), Abort>`; [`Run::finish`] turns an `Err` into the one
//! safe exit, whatever the cause (error, cancel, lost tip, device fault, controller error,
//! observer failure): Stop first, wait for the tool to stop, then lift it straight up the
//! robot's z to the clear height the workflow set ([`SafeExitPlan`]), and report what was done.
//! Nothing in a workflow can return past it: the body has no way to reach the caller but
//! through `finish`.

use std::sync::Arc;
use std::time::Duration;

use mm_core::{Affine2, Clock, Frame, PixelFormat, Point2, Point3, Px, RealClock, Timestamp, Um};
use mm_rig::{Camera, Command, DeviceError, Focus, Manipulator, ManipulatorStatus, MotionLimits};

use crate::cancel::CancelToken;
use crate::event::{
    AbortCause, CommandSent, DeviceRole, Ending, Event, FollowerAction, FrameMeta, Phase, Progress,
    ProgressUnit, SafeExitReport, TipEstimate, TipState, Workflow,
};
use crate::follow::{FollowStep, FollowerSpec, TipFollower};
use crate::hooks::{Evaluator, TrueTip};
use crate::observer::{ObserverSummary, Observers};
use crate::rig::Rig;

/// Frames allowed for the tool to come to rest after the safe exit's Stop.
const STOP_FRAMES: u32 = 60;
/// Frames allowed beyond the lift's own duration for it to finish.
const LIFT_EXTRA_FRAMES: u32 = 120;
/// Frame interval assumed when the camera does not say, s.
const DEFAULT_FRAME_INTERVAL_S: f64 = 1.0 / 30.0;

/// Why a run's body stopped: the cause and a message naming what failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct Abort {
    /// The kind of cause.
    pub cause: AbortCause,
    /// What happened.
    pub message: String,
}

impl Abort {
    /// A failure of a step (detector, calibration, planner, a check).
    pub fn failed(message: impl Into<String>) -> Self {
        Self {
            cause: AbortCause::Failed,
            message: message.into(),
        }
    }

    /// The tracker lost the tip, or the detector never found it.
    pub fn lost_tip(message: impl Into<String>) -> Self {
        Self {
            cause: AbortCause::LostTip,
            message: message.into(),
        }
    }

    /// The controller could not continue.
    pub fn controller(message: impl Into<String>) -> Self {
        Self {
            cause: AbortCause::Controller,
            message: message.into(),
        }
    }

    /// A device error.
    pub fn device<E: DeviceError>(device: DeviceRole, error: &E) -> Self {
        let what = match device {
            DeviceRole::Camera => "the camera",
            DeviceRole::Manipulator => "the manipulator",
            DeviceRole::Focus => "the focus drive",
        };
        Self {
            cause: AbortCause::DeviceFault {
                device,
                fault: error.kind(),
            },
            message: format!("{what} failed ({}): {error}", error.kind()),
        }
    }

    /// The same cause with context in front of the message.
    pub fn context(mut self, context: impl std::fmt::Display) -> Self {
        self.message = format!("{context}: {}", self.message);
        self
    }
}

macro_rules! failed_from {
    ($($error:ty),+) => {
        $(impl From<$error> for Abort {
            fn from(e: $error) -> Self {
                Abort::failed(e.to_string())
            }
        })+
    };
}
failed_from!(
    mm_vision::error::VisionError,
    mm_calib::CalibError,
    mm_plan::PlanError,
    mm_deform::DeformError,
    mm_core::CoreError
);

impl From<mm_control::ControlError> for Abort {
    fn from(e: mm_control::ControlError) -> Self {
        Abort::controller(e.to_string())
    }
}

/// Where the safe exit takes the tool: straight up the robot's z to at least `clear_z_um`,
/// and at least `min_lift_um` above where it stopped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafeExitPlan {
    /// Robot z clear of the specimen, µm, once the workflow knows it.
    pub clear_z_um: Option<f64>,
    /// Lift at least this far, µm.
    pub min_lift_um: f64,
    /// Lift speed, µm/s (clamped by the guard).
    pub lift_speed_um_per_s: f64,
}

impl Default for SafeExitPlan {
    fn default() -> Self {
        Self {
            clear_z_um: None,
            min_lift_um: 10.0,
            lift_speed_um_per_s: 50.0,
        }
    }
}

/// What a workflow does with each frame of the safe exit: the run, what the follower made of
/// the frame (when there is a follower), and whether the tool is lifting.
pub type ExitFrame<'a, 'r, C, M, F> = dyn FnMut(&mut Run<'r, C, M, F>, Option<FollowStep>, bool) + 'a;

/// One run of a workflow on a rig.
pub struct Run<'r, C: Camera, M: Manipulator, F: Focus> {
    rig: &'r mut Rig<C, M, F>,
    observers: Observers,
    cancel: CancelToken,
    workflow: Workflow,
    /// The frame grabbed last.
    pub frame: Frame,
    follower: Option<TipFollower>,
    phase: Phase,
    phase_frames: [u64; Phase::ALL.len()],
    frames: u64,
    lost: u64,
    /// Path speed of [`Run::move_to`], µm/s.
    pub speed_um_per_s: f64,
    /// Every point [`Run::visit`] measures is approached from this far below it in x and y, µm.
    pub approach_um: f64,
    safe: SafeExitPlan,
    robot_from_image: Option<Affine2<Um, Px>>,
    wall: RealClock,
    started: Timestamp,
}

impl<C: Camera, M: Manipulator, F: Focus> std::fmt::Debug for Run<'_, C, M, F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Run")
            .field("workflow", &self.workflow)
            .field("phase", &self.phase)
            .field("frames", &self.frames)
            .finish()
    }
}

fn phase_index(phase: Phase) -> usize {
    Phase::ALL.iter().position(|p| *p == phase).unwrap_or(0)
}

impl<'r, C: Camera, M: Manipulator, F: Focus> Run<'r, C, M, F> {
    /// Starts a run: tells the observers which workflow runs where.
    pub fn start(
        rig: &'r mut Rig<C, M, F>,
        workflow: Workflow,
        mut observers: Observers,
        cancel: CancelToken,
    ) -> Self {
        observers.set_blocking(rig.pace.is_simulated());
        let wall = RealClock::new();
        let started = wall.now();
        let mut run = Self {
            rig,
            observers,
            cancel,
            workflow,
            frame: Frame::new(1, 1, PixelFormat::Gray8)
                .unwrap_or_else(|_| unreachable!("a 1x1 frame is valid")),
            follower: None,
            phase: Phase::Setup,
            phase_frames: [0; Phase::ALL.len()],
            frames: 0,
            lost: 0,
            speed_um_per_s: 100.0,
            approach_um: 0.0,
            safe: SafeExitPlan::default(),
            robot_from_image: None,
            wall,
            started,
        };
        let source = run.rig.info.source.clone();
        run.emit(Event::Started { workflow, source });
        run
    }

    /// The rig.
    pub fn rig(&self) -> &Rig<C, M, F> {
        self.rig
    }

    /// Which workflow runs.
    pub fn workflow(&self) -> Workflow {
        self.workflow
    }

    /// Tells every observer.
    pub fn emit(&mut self, event: Event) {
        if !self.observers.is_empty() {
            self.observers.emit(&event);
        }
    }

    /// A log line for the person at the rig.
    pub fn info(&mut self, message: impl Into<String>) {
        self.emit(Event::Info {
            message: message.into(),
        });
    }

    /// A warning for the person at the rig.
    pub fn warn(&mut self, message: impl Into<String>) {
        self.emit(Event::Warning {
            message: message.into(),
        });
    }

    /// Enters a phase (fault injection counts frames per phase).
    pub fn set_phase(&mut self, phase: Phase) {
        if phase != self.phase {
            self.phase = phase;
            self.emit(Event::Phase { phase });
        }
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Frames grabbed so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Frames where the tracker had lost the tip.
    pub fn frames_lost(&self) -> u64 {
        self.lost
    }

    /// Progress: `done` of `total` units, with an ETA from the wall-clock time so far.
    pub fn progress(&mut self, done: u64, total: u64, unit: ProgressUnit) {
        let fraction = if total == 0 {
            1.0
        } else {
            (done as f64 / total as f64).clamp(0.0, 1.0)
        };
        let elapsed = self.wall.now().saturating_since(self.started).as_secs_f64();
        let eta_s = (fraction > 0.0).then(|| elapsed * (1.0 - fraction) / fraction);
        self.emit(Event::Progress(Progress {
            done,
            total,
            unit,
            fraction,
            eta_s,
        }));
    }

    /// Where the safe exit takes the tool.
    pub fn set_safe_exit(&mut self, plan: SafeExitPlan) {
        self.safe = plan;
    }

    /// The safe exit's plan in force.
    pub fn safe_exit_plan(&self) -> SafeExitPlan {
        self.safe
    }

    /// Uses a calibration from now on: tip events carry robot µm, observers get the map.
    pub fn set_calibration(
        &mut self,
        robot_from_image: Affine2<Um, Px>,
        method: String,
        residual_mean_um: f64,
        points: usize,
    ) {
        self.robot_from_image = Some(robot_from_image);
        let (m, t) = (robot_from_image.matrix, robot_from_image.translation);
        self.emit(Event::Calibrated {
            method,
            robot_from_image: [[m[0][0], m[0][1], t.x], [m[1][0], m[1][1], t.y]],
            residual_mean_um,
            points,
        });
    }

    /// The ground truth, if the rig has one (evaluation only: reports, never decisions).
    pub fn evaluator(&self) -> Option<&dyn Evaluator> {
        self.rig.evaluator.as_deref()
    }

    /// The true tip at the last frame (evaluation only).
    pub fn true_tip(&self) -> Option<TrueTip> {
        let frame = self.frame.info.index;
        self.rig.evaluator.as_ref().and_then(|e| e.tip(frame))
    }

    /// Fails when the run was asked to stop or an observer failed.
    pub fn check(&self) -> Result<(), Abort> {
        if self.cancel.is_cancelled() {
            let reason = self.cancel.reason().unwrap_or_else(|| "stop requested".into());
            return Err(Abort {
                cause: AbortCause::Cancelled,
                message: format!("stopped on request: {reason}"),
            });
        }
        if let Some(f) = self.observers.failure() {
            return Err(Abort {
                cause: AbortCause::Observer {
                    observer: f.observer.clone(),
                },
                message: format!("observer {} failed: {}", f.observer, f.message),
            });
        }
        Ok(())
    }

    /// Grabs the next frame (checks for a stop request first).
    pub fn grab(&mut self) -> Result<(), Abort> {
        self.check()?;
        self.grab_unchecked()
            .map_err(|e| Abort::device(DeviceRole::Camera, &e))
    }

    fn grab_unchecked(&mut self) -> Result<(), C::Error> {
        let index = phase_index(self.phase);
        if let Some(d) = self.rig.disturbance.as_mut() {
            d.before_frame(self.phase, self.phase_frames[index]);
        }
        self.phase_frames[index] += 1;
        self.rig.camera.grab(&mut self.frame)?;
        self.frames += 1;
        if !self.observers.is_empty() {
            let info = self.frame.info;
            self.observers.emit(&Event::Frame(FrameMeta {
                index: info.index,
                time_s: info.timestamp.as_secs_f64(),
                timestamp_ns: info.timestamp.nanos,
                width: self.frame.width(),
                height: self.frame.height(),
            }));
            if self.observers.want_frames() {
                self.observers.frame(&self.frame);
            }
        }
        Ok(())
    }

    /// The follower, once started.
    pub fn follower(&self) -> Option<&TipFollower> {
        self.follower.as_ref()
    }

    /// Replaces the follower with a new one built from `spec`.
    pub fn start_follower(&mut self, spec: FollowerSpec, template: Option<&Frame>) -> Result<(), Abort> {
        self.follower = Some(spec.build(template)?);
        self.follower_action(FollowerAction::Start { spec });
        Ok(())
    }

    fn follower_action(&mut self, action: FollowerAction) {
        let after_frame = (self.frames > 0).then_some(self.frame.info.index);
        self.emit(Event::Follower { after_frame, action });
    }

    fn follower_mut(&mut self) -> Result<&mut TipFollower, Abort> {
        self.follower
            .as_mut()
            .ok_or_else(|| Abort::failed("the workflow follows the tip before starting a follower"))
    }

    /// Grabs a frame and follows the tip in it.
    pub fn step(&mut self) -> Result<FollowStep, Abort> {
        self.grab()?;
        self.follow_latest()
    }

    /// Follows the tip in the frame grabbed last.
    pub fn follow_latest(&mut self) -> Result<FollowStep, Abort> {
        let frame = &self.frame;
        let Some(follower) = self.follower.as_mut() else {
            return Err(Abort::failed(
                "the workflow follows the tip before starting a follower",
            ));
        };
        let step = follower.observe(frame)?;
        let index = frame.info.index;
        let estimate = match step {
            FollowStep::Seeking => TipEstimate {
                frame: index,
                state: TipState::Seeking,
                measured_px: None,
                filtered_px: None,
                robot_um: None,
                score: None,
            },
            FollowStep::Tracked(u) => {
                let state = match u.state {
                    mm_vision::tracker::TrackState::Tracking => TipState::Tracking,
                    mm_vision::tracker::TrackState::Lost => TipState::Lost,
                };
                if state == TipState::Lost {
                    self.lost += 1;
                }
                let tip = u.measured.unwrap_or(u.filtered);
                TipEstimate {
                    frame: index,
                    state,
                    measured_px: u.measured,
                    filtered_px: Some(u.filtered),
                    robot_um: self.robot_from_image.map(|m| m * tip),
                    score: Some(u.score),
                }
            }
        };
        self.emit(Event::Tip(estimate));
        Ok(step)
    }

    /// Restarts the tracker at `at` (another sensor says the tip is there); false when it
    /// could not (the running tracker is kept).
    pub fn restart_tracker_at(&mut self, at: Point2<Px>, time: Timestamp) -> bool {
        let accepted = self.follower.as_mut().is_some_and(|f| f.restart_at(at, time));
        self.follower_action(FollowerAction::RestartAt {
            at,
            time_s: time.as_secs_f64(),
            accepted,
        });
        accepted
    }

    /// Learns a background at the current focal plane ([`TipFollower::relearn_background`]).
    pub fn relearn_background(&mut self) -> Result<bool, Abort> {
        let relearning = self.follower_mut()?.relearn_background()?;
        if relearning {
            self.follower_action(FollowerAction::RelearnBackground);
        }
        Ok(relearning)
    }

    /// Back to the background of every plane ([`TipFollower::restore_background`]).
    pub fn restore_background(&mut self, at: Point2<Px>, time: Timestamp) -> bool {
        let restored = self
            .follower
            .as_mut()
            .is_none_or(|f| f.restore_background(at, time));
        self.follower_action(FollowerAction::RestoreBackground {
            at,
            time_s: time.as_secs_f64(),
        });
        restored
    }

    /// Drops the tracker; the detector seeds a new one.
    pub fn reset_follower(&mut self) {
        if let Some(f) = self.follower.as_mut() {
            f.reset();
        }
        self.follower_action(FollowerAction::Reset);
    }

    /// Sends a command through the guard.
    pub fn send(&mut self, command: Command) -> Result<(), Abort> {
        let result = self.rig.arm.send(command);
        self.tell_command(command, result.is_ok());
        result.map_err(|e| Abort::device(DeviceRole::Manipulator, &e))
    }

    fn tell_command(&mut self, requested: Command, accepted: bool) {
        let sent = {
            let mut log = self
                .rig
                .log
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner());
            let last = log.last().map(|c| c.command);
            log.clear();
            last
        };
        let after_frame = (self.frames > 0).then_some(self.frame.info.index);
        let time_s = self.rig.clock.now().as_secs_f64();
        self.emit(Event::Command(CommandSent {
            after_frame,
            time_s,
            requested,
            sent,
            accepted,
        }));
    }

    /// Starts a straight move at `speed_um_per_s`.
    pub fn move_at(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), Abort> {
        self.send(Command::MoveTo {
            target,
            speed_um_per_s,
        })
    }

    /// The manipulator's position.
    pub fn position(&mut self) -> Result<Point3<Um>, Abort> {
        self.rig
            .arm
            .position()
            .map_err(|e| Abort::device(DeviceRole::Manipulator, &e))
    }

    /// The manipulator's status.
    pub fn status(&mut self) -> Result<ManipulatorStatus, Abort> {
        let status = self
            .rig
            .arm
            .status()
            .map_err(|e| Abort::device(DeviceRole::Manipulator, &e))?;
        if !self.observers.is_empty() {
            let after_frame = (self.frames > 0).then_some(self.frame.info.index);
            self.observers.emit(&Event::Status {
                after_frame,
                position_um: status.position,
                moving: status.moving,
                fault: status.fault,
            });
        }
        Ok(status)
    }

    /// The limits every command is clamped to.
    pub fn limits(&self) -> MotionLimits {
        self.rig.arm.effective_limits()
    }

    /// Tightens the guard's limits (within the rig's configured ones) until [`Run::relax_limits`]
    /// or the end of the run; returns the limits now in force.
    pub fn restrict_limits(&mut self, tighter: MotionLimits) -> Result<MotionLimits, Abort> {
        self.rig
            .arm
            .restrict(tighter)
            .map_err(|e| Abort::failed(format!("the workflow's box: {e}")))
    }

    /// Back to the rig's configured limits.
    pub fn relax_limits(&mut self) {
        self.rig.arm.relax();
    }

    /// The focal plane's height, µm in the focus drive's scale.
    pub fn focus_z(&mut self) -> Result<f64, Abort> {
        let Some(focus) = self.rig.focus.as_mut() else {
            return Err(Abort::failed(
                "this workflow needs a focus drive and the rig has none",
            ));
        };
        focus.z_um().map_err(|e| Abort::device(DeviceRole::Focus, &e))
    }

    /// Moves the focal plane.
    pub fn move_focus_to(&mut self, z_um: f64) -> Result<(), Abort> {
        let Some(focus) = self.rig.focus.as_mut() else {
            return Err(Abort::failed(
                "this workflow needs a focus drive and the rig has none",
            ));
        };
        focus
            .move_z_to(z_um)
            .map_err(|e| Abort::device(DeviceRole::Focus, &e))?;
        let after_frame = (self.frames > 0).then_some(self.frame.info.index);
        self.emit(Event::FocusMoved { after_frame, z_um });
        Ok(())
    }

    /// Nominal frame interval, s.
    pub fn frame_interval_s(&self) -> f64 {
        let fps = self.rig.camera.format().fps;
        if fps.is_finite() && fps > 0.0 {
            1.0 / fps
        } else {
            DEFAULT_FRAME_INTERVAL_S
        }
    }

    /// Ends the run: on `Err`, the safe exit (module docs); tells the observers how it ended.
    pub fn finish(&mut self, result: Result<(), Abort>) -> Ending {
        self.finish_with(result, &mut |_, _, _| {})
    }

    /// As [`Run::finish`], calling `each_frame` for every frame grabbed during the safe exit
    /// with what the follower made of it (when there is one) and `true` while lifting, e.g.
    /// for a trace row.
    pub fn finish_with(
        &mut self,
        result: Result<(), Abort>,
        each_frame: &mut ExitFrame<'_, 'r, C, M, F>,
    ) -> Ending {
        let ending = match result {
            Ok(()) => Ending::Completed,
            Err(abort) => {
                let phase = self.phase;
                self.emit(Event::Aborted {
                    phase,
                    cause: abort.cause.clone(),
                    reason: abort.message.clone(),
                });
                let safe_exit = self.safe_exit(each_frame);
                self.emit(Event::SafeExit(safe_exit.clone()));
                Ending::Stopped {
                    phase,
                    cause: abort.cause,
                    reason: abort.message,
                    safe_exit,
                }
            }
        };
        self.set_phase(Phase::Done);
        self.emit(Event::Finished {
            ending: ending.clone(),
        });
        ending
    }

    /// Closes the run: every event delivered, every observer finished; the rig's limits are
    /// the configured ones again.
    pub fn close(self) -> ObserverSummary {
        self.rig.arm.relax();
        self.observers.finish()
    }

    /// A frame during the safe exit: never fails; when the camera does not deliver, time is
    /// let pass so the manipulator still moves.
    fn exit_frame(&mut self, each_frame: &mut ExitFrame<'_, 'r, C, M, F>, lifting: bool) {
        match self.grab_unchecked() {
            Ok(()) => {
                let step = if self.follower.is_some() {
                    self.follow_latest().ok()
                } else {
                    None
                };
                each_frame(self, step, lifting);
            }
            Err(_) => {
                let dt = self.frame_interval_s();
                self.rig.pace.wait(Duration::from_nanos((dt * 1e9) as u64));
            }
        }
    }

    fn wait_until_still(
        &mut self,
        frames: u32,
        each_frame: &mut ExitFrame<'_, 'r, C, M, F>,
        lifting: bool,
    ) -> Result<(), String> {
        for _ in 0..frames {
            self.exit_frame(each_frame, lifting);
            match self.rig.arm.status() {
                Ok(s) if s.moving => continue,
                Ok(_) => return Ok(()),
                Err(e) => return Err(format!("the manipulator does not answer: {e}")),
            }
        }
        Err(format!("still moving after {frames} frames"))
    }

    /// Stop, then lift clear; never fails: what could not be done is in the report.
    fn safe_exit(&mut self, each_frame: &mut ExitFrame<'_, 'r, C, M, F>) -> SafeExitReport {
        self.set_phase(Phase::SafeExit);
        let mut report = SafeExitReport::default();
        if !self.rig.info.has_manipulator {
            report.stopped = true;
            report.lift_error = Some("the rig has no manipulator".into());
            return report;
        }
        let stop = self.rig.arm.stop();
        self.tell_command(Command::Stop, stop.is_ok());
        match stop {
            Ok(()) => report.stopped = true,
            Err(e) => {
                report.stop_error = Some(e.to_string());
                return report;
            }
        }
        if let Err(e) = self.wait_until_still(STOP_FRAMES, each_frame, false) {
            report.lift_error = Some(format!("after the stop, {e}"));
            // Try again: a tool that keeps moving must not be left so.
            let again = self.rig.arm.stop();
            self.tell_command(Command::Stop, again.is_ok());
            return report;
        }
        let from = match self.rig.arm.position() {
            Ok(p) => p,
            Err(e) => {
                report.lift_error = Some(format!("cannot read the position: {e}"));
                return report;
            }
        };
        report.lift_from_um = Some(from);
        let plan = self.safe;
        let z = plan.clear_z_um.map_or(from.z + plan.min_lift_um, |clear| {
            clear.max(from.z + plan.min_lift_um)
        });
        let target = Point3::new(from.x, from.y, z);
        let lift = Command::MoveTo {
            target,
            speed_um_per_s: plan.lift_speed_um_per_s,
        };
        let sent = self.rig.arm.send(lift);
        self.tell_command(lift, sent.is_ok());
        if let Err(e) = sent {
            report.lift_error = Some(format!("the lift was refused: {e}"));
            return report;
        }
        let speed = plan
            .lift_speed_um_per_s
            .min(self.rig.arm.effective_limits().max_speed_um_per_s);
        let lift_frames = ((z - from.z) / speed / self.frame_interval_s()).ceil().max(0.0) as u32;
        match self.wait_until_still(lift_frames.saturating_add(LIFT_EXTRA_FRAMES), each_frame, true) {
            Ok(()) => report.lifted = true,
            Err(e) => {
                report.lift_error = Some(format!("during the lift, {e}"));
                let again = self.rig.arm.stop();
                self.tell_command(Command::Stop, again.is_ok());
            }
        }
        report.final_position_um = self.rig.arm.position().ok();
        report
    }
}

/// Shared handle on a clock, for rigs built in tests.
pub fn shared_clock<K: Clock + 'static>(clock: K) -> Arc<dyn Clock> {
    Arc::new(clock)
}
