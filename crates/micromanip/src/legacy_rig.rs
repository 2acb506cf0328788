//! The rig loop of the workflows not yet moved to `mm-workflow` (dissect, dfts): removed once
//! they are.

use anyhow::{bail, Result};
use mm_calib::TipObservation;
use mm_core::{Frame, Point2, Point3, Px, Um};
use mm_rig::{Camera, Command, Guarded, Manipulator};
use mm_sim::{GroundTruth, SimCamera, SimManipulator};
use mm_vision::tracker::TrackState;

use crate::follow::{FollowStep, TipFollower};

/// The seeking square's side, as a share of the smaller side of the view.
pub(crate) const SEEK_SQUARE_SHARE_OF_VIEW: f64 = 0.08;
/// Seconds per side of the seeking square.
const SEEK_SECONDS_PER_SIDE: f64 = 0.5;
/// Give up seeking after this many seeking squares.
const MAX_SEEK_SQUARES: usize = 6;
/// Frames allowed for one move before it counts as stuck.
const MAX_MOVE_FRAMES: u64 = 3000;

/// One settled point: the robot's reported position, the measured and the filtered tip, and
/// (simulator) where the tip really was in the image.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Settled {
    robot: Point3<Um>,
    measured: Point2<Px>,
    filtered: Point2<Px>,
    truth: Point2<Px>,
}

pub(crate) struct Rig {
    pub(crate) camera: SimCamera,
    pub(crate) arm: Guarded<SimManipulator>,
    pub(crate) truth: GroundTruth,
    pub(crate) follower: TipFollower,
    pub(crate) frame: Frame,
    pub(crate) frames: u64,
    pub(crate) lost: u64,
    pub(crate) speed_um_per_s: f64,
    pub(crate) approach_um: f64,
}

impl Rig {
    /// Grabs and follows one frame.
    pub(crate) fn step(&mut self) -> Result<FollowStep> {
        self.camera.grab(&mut self.frame)?;
        self.frames += 1;
        let step = self.follower.observe(&self.frame)?;
        if let FollowStep::Tracked(u) = step {
            if u.state == TrackState::Lost {
                self.lost += 1;
            }
        }
        Ok(step)
    }

    /// Moves to `target` and follows the tip until the move has ended.
    pub(crate) fn move_to(&mut self, target: Point3<Um>) -> Result<()> {
        self.arm.send(Command::MoveTo {
            target,
            speed_um_per_s: self.speed_um_per_s,
        })?;
        for _ in 0..MAX_MOVE_FRAMES {
            self.step()?;
            let status = self.arm.status()?;
            if let Some(fault) = status.fault {
                self.arm.send(Command::Stop)?;
                bail!("the manipulator reported a fault ({fault:?}); motion stopped");
            }
            if !status.moving {
                return Ok(());
            }
        }
        self.arm.send(Command::Stop)?;
        bail!("the move to {target:?} did not finish in {MAX_MOVE_FRAMES} frames; motion stopped")
    }

    /// Moves the tool around a small square until the detector has found the tip.
    pub(crate) fn seek(&mut self, centre: Point3<Um>, side_um: f64) -> Result<()> {
        let h = side_um / 2.0;
        let corners = [(-h, -h), (h, -h), (h, h), (-h, h), (0.0, 0.0)];
        // Slow enough for the motion cue's consensus, a few px per frame.
        let travel_speed = std::mem::replace(&mut self.speed_um_per_s, side_um / SEEK_SECONDS_PER_SIDE);
        for _ in 0..MAX_SEEK_SQUARES {
            for (dx, dy) in corners {
                self.move_to(Point3::new(centre.x + dx, centre.y + dy, centre.z))?;
                if self.follower.is_tracking() {
                    self.speed_um_per_s = travel_speed;
                    return self.move_to(centre);
                }
            }
        }
        bail!(
            "the {} detector did not find the tip while the tool moved around a {side_um:.1} µm \
             square {MAX_SEEK_SQUARES} times",
            self.follower.detector_name()
        )
    }

    /// Visits each target, lets it settle and measures the tip; points where the tracker lost
    /// the tip are counted and left out.
    pub(crate) fn visit(
        &mut self,
        targets: &[Point3<Um>],
        settle_frames: u32,
        average_frames: u32,
    ) -> Result<Visit> {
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
            let (mut n, mut filtered, mut lost) = (0u32, None, false);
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
                let t = self.truth.last_frame_tip().map(|t| t.tip_px).unwrap_or_default();
                truth_sum = (truth_sum.0 + t.x, truth_sum.1 + t.y);
            }
            match (lost, filtered) {
                (false, Some(filtered)) if n > 0 => {
                    let robot = self.arm.status()?.position;
                    let (k, a) = (f64::from(n), f64::from(average_frames));
                    visit.points.push(Settled {
                        robot,
                        measured: Point2::new(measured_sum.0 / k, measured_sum.1 / k),
                        filtered,
                        truth: Point2::new(truth_sum.0 / a, truth_sum.1 / a),
                    });
                }
                _ => visit.lost_points += 1,
            }
        }
        Ok(visit)
    }
}

#[derive(Debug, Default)]
pub(crate) struct Visit {
    pub(crate) points: Vec<Settled>,
    pub(crate) lost_points: usize,
}

impl Visit {
    pub(crate) fn observations(&self, filtered: bool) -> Vec<TipObservation> {
        self.points
            .iter()
            .map(|p| TipObservation {
                robot: p.robot.xy(),
                tip: if filtered { p.filtered } else { p.measured },
            })
            .collect()
    }
}

