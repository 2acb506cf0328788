//! The one safe exit: whatever ends a run early, Stop first, wait for the tool to stop, then
//! lift it straight up the robot's z to the clear height the workflow set, and report what was
//! done. [`Run::finish`] is the only way a workflow's body reaches its caller.

use std::time::Duration;

use mm_core::Point3;
use mm_rig::{Camera, Command, Focus, Manipulator};

use crate::abort::Abort;
use crate::event::{Ending, Event, Phase, SafeExitReport};
use crate::follow::FollowStep;
use crate::run::Run;

/// Frames allowed for the tool to come to rest after the safe exit's Stop.
const STOP_FRAMES: u32 = 60;
/// Frames allowed beyond the lift's own duration for it to finish.
const LIFT_EXTRA_FRAMES: u32 = 120;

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

impl<'r, C: Camera, M: Manipulator, F: Focus> Run<'r, C, M, F> {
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
        if self.latched_at_start {
            // The lift that answered the stop has been made; nothing moves until the reset.
            report.lift_error = Some("the software stop is latched: nothing moves until it is reset".into());
            return report;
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
