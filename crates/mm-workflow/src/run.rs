//! One run of a workflow on a rig: the frame loop's services and the one safe exit.
//!
//! A [`Run`] borrows a [`Rig`] for the length of one workflow and owns what the workflow needs
//! every frame: the frame buffer, the tip follower, the observers and the cancel token. Every
//! frame the run grabs goes through [`Run::grab`], which first checks the cancel token and the
//! observers, so a stop request or a failed observer is seen within one frame. Every command
//! goes through [`Run::send`], so the guard and the observers see it.
//!
//! A workflow's body returns `Result<(), Abort>`; [`Run::finish`] (`safe_exit`) turns an
//! `Err` into the one safe exit, whatever the cause (error, cancel, lost tip, device fault,
//! controller error, observer failure).

use std::sync::Arc;

use mm_core::{Affine2, Clock, Frame, PixelFormat, Point2, Point3, Px, RealClock, Timestamp, Um};
use mm_rig::{Camera, Command, Focus, Manipulator, ManipulatorStatus, MotionLimits};

pub use crate::abort::Abort;
use crate::cancel::CancelToken;
use crate::event::{
    AbortCause, CommandSent, DeviceRole, Event, FollowerAction, FrameMeta, Phase, Progress, ProgressUnit,
    TipEstimate, TipState, Workflow,
};
use crate::follow::{FollowStep, FollowerSpec, TipFollower};
use crate::hooks::{Evaluator, TrueTip};
use crate::observer::{ObserverSummary, Observers};
use crate::rig::Rig;
pub use crate::safe_exit::{ExitFrame, SafeExitPlan};

/// Frame interval assumed when the camera does not say, s.
const DEFAULT_FRAME_INTERVAL_S: f64 = 1.0 / 30.0;

/// One run of a workflow on a rig.
pub struct Run<'r, C: Camera, M: Manipulator, F: Focus> {
    pub(crate) rig: &'r mut Rig<C, M, F>,
    pub(crate) observers: Observers,
    pub(crate) cancel: CancelToken,
    pub(crate) workflow: Workflow,
    /// The frame grabbed last.
    pub frame: Frame,
    pub(crate) follower: Option<TipFollower>,
    pub(crate) phase: Phase,
    pub(crate) phase_frames: [u64; Phase::ALL.len()],
    pub(crate) frames: u64,
    pub(crate) lost: u64,
    /// Path speed of [`Run::move_to`], µm/s.
    pub speed_um_per_s: f64,
    /// Every point [`Run::visit`] measures is approached from this far below it in x and y, µm.
    pub approach_um: f64,
    pub(crate) safe: SafeExitPlan,
    pub(crate) robot_from_image: Option<Affine2<Um, Px>>,
    pub(crate) wall: RealClock,
    /// The stop latch was already tripped when the run began: its safe exit only stops.
    pub(crate) latched_at_start: bool,
    pub(crate) started: Timestamp,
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
        let latched_at_start = rig.latch.is_tripped();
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
            latched_at_start,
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

    /// Fails when the run was asked to stop (the cancel token or the rig's stop latch) or an
    /// observer failed.
    pub fn check(&self) -> Result<(), Abort> {
        if self.rig.latch.is_tripped() {
            let reason = self.rig.latch.reason().unwrap_or_else(|| "stop latched".into());
            return Err(Abort {
                cause: AbortCause::Cancelled,
                message: format!("the software stop is latched: {reason}"),
            });
        }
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

    pub(crate) fn grab_unchecked(&mut self) -> Result<(), C::Error> {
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

    /// Sends a command through the guard; while the stop latch is tripped only Stop goes out.
    pub fn send(&mut self, command: Command) -> Result<(), Abort> {
        if self.rig.latch.is_tripped() && command != Command::Stop {
            self.tell_command(command, false);
            return Err(Abort {
                cause: AbortCause::Cancelled,
                message: format!(
                    "the software stop is latched ({}): {command:?} was not sent",
                    self.rig.latch.reason().unwrap_or_default()
                ),
            });
        }
        let result = self.rig.arm.send(command);
        self.tell_command(command, result.is_ok());
        result.map_err(|e| Abort::device(DeviceRole::Manipulator, &e))
    }

    pub(crate) fn tell_command(&mut self, requested: Command, accepted: bool) {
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

    /// Closes the run: every event delivered, every observer finished; the rig's limits are
    /// the configured ones again.
    pub fn close(self) -> ObserverSummary {
        self.rig.arm.relax();
        self.observers.finish()
    }
}

/// Shared handle on a clock, for rigs built in tests.
pub fn shared_clock<K: Clock + 'static>(clock: K) -> Arc<dyn Clock> {
    Arc::new(clock)
}
