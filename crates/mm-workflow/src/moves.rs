//! Moves that follow the tip: the building blocks the calibration, the dissection and the
//! DFTS workflow share (move and wait, seek with a small square until the detector finds the
//! tip, visit points and measure the tip at rest there).

use mm_calib::TipObservation;
use mm_core::{Point2, Point3, Px, Um};
use mm_rig::{Camera, Focus, Manipulator};
use mm_vision::tracker::TrackState;

use crate::event::{AbortCause, DeviceRole};
use crate::follow::FollowStep;
use crate::run::{Abort, Run};

/// Frames allowed for one move before it counts as stuck.
pub const MAX_MOVE_FRAMES: u64 = 3000;
/// Seconds per side of the seeking square.
const SEEK_SECONDS_PER_SIDE: f64 = 0.5;
/// Give up seeking after this many seeking squares.
const MAX_SEEK_SQUARES: usize = 6;
/// The seeking square's side, as a share of the smaller side of the view.
pub const SEEK_SQUARE_SHARE_OF_VIEW: f64 = 0.08;

/// One settled point: the robot's reported position, the measured and the filtered tip, and
/// (ground truth, evaluation only) where the tip really was in the image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settled {
    /// The manipulator's reported position, µm.
    pub robot: Point3<Um>,
    /// The tracker's measurement averaged over the still frames, px.
    pub measured: Point2<Px>,
    /// The Kalman estimate at the last still frame, px.
    pub filtered: Point2<Px>,
    /// Ground truth averaged over the same frames, px (evaluation only).
    pub truth: Option<Point2<Px>>,
}

/// The points a trajectory visited.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Visit {
    /// Points measured.
    pub points: Vec<Settled>,
    /// Points left out because the tracker lost the tip there.
    pub lost_points: usize,
}

impl Visit {
    /// Tip-robot pairs for the solvers: the measured tip, or the Kalman-filtered one.
    pub fn observations(&self, filtered: bool) -> Vec<TipObservation> {
        self.points
            .iter()
            .map(|p| TipObservation {
                robot: p.robot.xy(),
                tip: if filtered { p.filtered } else { p.measured },
            })
            .collect()
    }
}

impl<C: Camera, M: Manipulator, F: Focus> Run<'_, C, M, F> {
    /// Fails when the manipulator has latched a fault: a new command must not go to a device
    /// that has stopped on its own (a limit switch latches until the next move).
    pub fn check_fault(&mut self) -> Result<mm_rig::ManipulatorStatus, Abort> {
        let status = self.status()?;
        match status.fault {
            Some(fault) => Err(Abort {
                cause: AbortCause::DeviceFault {
                    device: DeviceRole::Manipulator,
                    fault,
                },
                message: format!("the manipulator reported a fault ({fault:?})"),
            }),
            None => Ok(status),
        }
    }

    /// Moves to `target` at [`Run::speed_um_per_s`] and follows the tip until the move has
    /// ended; a fault (before or during the move) or a move that does not end stops the run.
    pub fn move_to(&mut self, target: Point3<Um>) -> Result<(), Abort> {
        let speed = self.speed_um_per_s;
        self.check_fault()?;
        self.move_at(target, speed)?;
        for _ in 0..MAX_MOVE_FRAMES {
            self.step()?;
            let status = self.check_fault()?;
            if !status.moving {
                return Ok(());
            }
        }
        Err(Abort::failed(format!(
            "the move to {target:?} did not finish in {MAX_MOVE_FRAMES} frames"
        )))
    }

    /// Grabs (without following) until the manipulator has stopped, then one frame at rest.
    pub fn settle(&mut self, max_frames: u32) -> Result<(), Abort> {
        for _ in 0..max_frames {
            self.grab()?;
            let status = self.status()?;
            if let Some(fault) = status.fault {
                return Err(Abort {
                    cause: AbortCause::DeviceFault {
                        device: DeviceRole::Manipulator,
                        fault,
                    },
                    message: format!(
                        "the manipulator reported a fault ({fault}) at frame {}",
                        self.frame.info.index
                    ),
                });
            }
            if !status.moving {
                return self.grab();
            }
        }
        Err(Abort::failed(format!(
            "a move did not finish in {max_frames} frames"
        )))
    }

    /// Moves the tool around a small square about `centre` until the detector has found the
    /// tip, then back to `centre`.
    pub fn seek(&mut self, centre: Point3<Um>, side_um: f64) -> Result<(), Abort> {
        let h = side_um / 2.0;
        let corners = [(-h, -h), (h, -h), (h, h), (-h, h), (0.0, 0.0)];
        // Slow enough for the motion cue's consensus, a few px per frame.
        let travel_speed = std::mem::replace(&mut self.speed_um_per_s, side_um / SEEK_SECONDS_PER_SIDE);
        for _ in 0..MAX_SEEK_SQUARES {
            for (dx, dy) in corners {
                self.move_to(Point3::new(centre.x + dx, centre.y + dy, centre.z))?;
                if self.follower().is_some_and(|f| f.is_tracking()) {
                    self.speed_um_per_s = travel_speed;
                    return self.move_to(centre);
                }
            }
        }
        self.speed_um_per_s = travel_speed;
        let detector = self.follower().map_or("no", |f| f.detector_name());
        Err(Abort::lost_tip(format!(
            "the {detector} detector did not find the tip while the tool moved around a {side_um:.1} µm \
             square {MAX_SEEK_SQUARES} times"
        )))
    }

    /// Visits each target, lets it settle and measures the tip; points where the tracker lost
    /// the tip are counted and left out.
    pub fn visit(
        &mut self,
        targets: &[Point3<Um>],
        settle_frames: u32,
        average_frames: u32,
    ) -> Result<Visit, Abort> {
        let mut visit = Visit::default();
        for &target in targets {
            // Always arrive from the same side, so the backlash is taken up the same way at
            // every point.
            let a = self.approach_um;
            self.move_to(Point3::new(target.x - a, target.y - a, target.z))?;
            self.move_to(target)?;
            for _ in 0..settle_frames {
                self.step()?;
            }
            let (mut measured_sum, mut truth_sum) = ((0.0, 0.0), (0.0, 0.0));
            let (mut n, mut filtered, mut lost, mut truth_seen) = (0u32, None, false, true);
            for _ in 0..average_frames {
                match self.step()? {
                    FollowStep::Tracked(u) if u.state == TrackState::Tracking => {
                        if let Some(m) = u.measured {
                            measured_sum = (measured_sum.0 + m.x, measured_sum.1 + m.y);
                            n += 1;
                        }
                        filtered = Some(u.filtered);
                    }
                    _ => lost = true,
                }
                match self.true_tip() {
                    Some(t) => truth_sum = (truth_sum.0 + t.image_px.x, truth_sum.1 + t.image_px.y),
                    None => truth_seen = false,
                }
            }
            match (lost, filtered) {
                (false, Some(filtered)) if n > 0 => {
                    let robot = self.status()?.position;
                    let (k, a) = (f64::from(n), f64::from(average_frames));
                    visit.points.push(Settled {
                        robot,
                        measured: Point2::new(measured_sum.0 / k, measured_sum.1 / k),
                        filtered,
                        truth: truth_seen.then(|| Point2::new(truth_sum.0 / a, truth_sum.1 / a)),
                    });
                }
                _ => visit.lost_points += 1,
            }
        }
        Ok(visit)
    }
}
