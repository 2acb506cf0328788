//! Scripted tool motions: `line`, `square`, `circle`, `still`, `steps`, for recordings and for
//! tracking a tool that moves by a plan (on the simulator or on a rig).
//!
//! A script is driven once per frame with the manipulator's status and answers with the next
//! command, if any. Paths are laid out in the robot frame around the start position, so in the
//! image they appear rotated and scaled by the (unknown) mounting, as on a real rig.

use crate::manipulator::{Command, ManipulatorStatus};
use mm_core::{Point3, Um};

/// The kinds of motion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionKind {
    /// Back and forth along the robot's x axis.
    Line,
    /// Around a square, corner to corner.
    Square,
    /// Around a circle at constant speed.
    Circle,
    /// No motion.
    Still,
    /// Settled moves to the points of a grid, holding still at each.
    Steps,
}

impl MotionKind {
    /// All kinds, for help texts.
    pub const ALL: [MotionKind; 5] = [
        MotionKind::Line,
        MotionKind::Square,
        MotionKind::Circle,
        MotionKind::Still,
        MotionKind::Steps,
    ];

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            MotionKind::Line => "line",
            MotionKind::Square => "square",
            MotionKind::Circle => "circle",
            MotionKind::Still => "still",
            MotionKind::Steps => "steps",
        }
    }

    /// Parses a name.
    pub fn from_name(name: &str) -> Option<MotionKind> {
        MotionKind::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// Parameters of a motion.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MotionPlan {
    /// Which motion.
    pub kind: MotionKind,
    /// Length of the line, side of the square or grid, diameter of the circle, µm.
    pub size_um: f64,
    /// Path speed, µm/s.
    pub speed_um_per_s: f64,
    /// Points per side of the `steps` grid.
    pub grid_points: u32,
    /// Frames to hold still at each `steps` point once settled.
    pub settle_frames: u32,
}

/// A motion in progress.
#[derive(Clone, Debug)]
pub struct MotionScript {
    plan: MotionPlan,
    origin: Point3<Um>,
    next_waypoint: usize,
    hold_frames_left: u32,
    circle_started_at_frame: Option<u64>,
}

/// Frames of look-ahead when steering around the circle (keeps the motion from stopping at
/// every retarget).
const CIRCLE_LOOKAHEAD_FRAMES: f64 = 3.0;

impl MotionScript {
    /// Starts a motion around `origin` (the tool's position when it begins).
    pub fn new(plan: MotionPlan, origin: Point3<Um>) -> Self {
        Self {
            plan,
            origin,
            next_waypoint: 0,
            hold_frames_left: 0,
            circle_started_at_frame: None,
        }
    }

    fn at(&self, dx: f64, dy: f64) -> Point3<Um> {
        Point3::new(self.origin.x + dx, self.origin.y + dy, self.origin.z)
    }

    fn waypoints(&self) -> Vec<Point3<Um>> {
        let h = 0.5 * self.plan.size_um;
        match self.plan.kind {
            MotionKind::Line => vec![self.at(-h, 0.0), self.at(h, 0.0)],
            MotionKind::Square => vec![self.at(-h, -h), self.at(h, -h), self.at(h, h), self.at(-h, h)],
            MotionKind::Steps => {
                let n = self.plan.grid_points.max(2);
                let step = self.plan.size_um / (n - 1) as f64;
                let mut points = Vec::new();
                for row in 0..n {
                    for col in 0..n {
                        // Serpentine order keeps moves short.
                        let c = if row % 2 == 0 { col } else { n - 1 - col };
                        points.push(self.at(-h + c as f64 * step, -h + row as f64 * step));
                    }
                }
                points
            }
            MotionKind::Circle => vec![self.at(h, 0.0)],
            MotionKind::Still => Vec::new(),
        }
    }

    /// The command for this frame, if any.
    pub fn next(&mut self, frame_index: u64, fps: f64, status: &ManipulatorStatus) -> Option<Command> {
        let speed = self.plan.speed_um_per_s;
        match self.plan.kind {
            MotionKind::Still => None,
            MotionKind::Circle => {
                let Some(start) = self.circle_started_at_frame else {
                    if self.next_waypoint == 0 {
                        self.next_waypoint = 1;
                        return Some(Command::MoveTo {
                            target: self.at(0.5 * self.plan.size_um, 0.0),
                            speed_um_per_s: speed,
                        });
                    }
                    if !status.moving {
                        self.circle_started_at_frame = Some(frame_index);
                    }
                    return None;
                };
                let r = 0.5 * self.plan.size_um;
                let t = (frame_index - start) as f64 / fps + CIRCLE_LOOKAHEAD_FRAMES / fps;
                let theta = speed * t / r.max(1e-9);
                Some(Command::MoveTo {
                    target: self.at(r * theta.cos(), r * theta.sin()),
                    speed_um_per_s: speed * 1.2,
                })
            }
            MotionKind::Line | MotionKind::Square | MotionKind::Steps => {
                if status.moving {
                    return None;
                }
                if self.plan.kind == MotionKind::Steps && self.next_waypoint > 0 && self.hold_frames_left > 0
                {
                    self.hold_frames_left -= 1;
                    return None;
                }
                let points = self.waypoints();
                if points.is_empty() {
                    return None;
                }
                let target = points[self.next_waypoint % points.len()];
                self.next_waypoint += 1;
                self.hold_frames_left = self.plan.settle_frames;
                Some(Command::MoveTo {
                    target,
                    speed_um_per_s: speed,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_visits_corners_in_order() {
        let plan = MotionPlan {
            kind: MotionKind::Square,
            size_um: 20.0,
            speed_um_per_s: 10.0,
            grid_points: 3,
            settle_frames: 0,
        };
        let mut s = MotionScript::new(plan, Point3::new(100.0, 100.0, 50.0));
        let idle = ManipulatorStatus {
            position: Point3::new(100.0, 100.0, 50.0),
            moving: false,
            fault: None,
        };
        let targets: Vec<_> = (0..5)
            .filter_map(|i| match s.next(i, 30.0, &idle) {
                Some(Command::MoveTo { target, .. }) => Some((target.x, target.y)),
                _ => None,
            })
            .collect();
        assert_eq!(
            targets,
            vec![
                (90.0, 90.0),
                (110.0, 90.0),
                (110.0, 110.0),
                (90.0, 110.0),
                (90.0, 90.0)
            ]
        );
    }

    #[test]
    fn steps_hold_between_moves() {
        let plan = MotionPlan {
            kind: MotionKind::Steps,
            size_um: 10.0,
            speed_um_per_s: 10.0,
            grid_points: 2,
            settle_frames: 2,
        };
        let mut s = MotionScript::new(plan, Point3::new(0.0, 0.0, 0.0));
        let idle = ManipulatorStatus {
            position: Point3::new(0.0, 0.0, 0.0),
            moving: false,
            fault: None,
        };
        let sent: Vec<bool> = (0..7).map(|i| s.next(i, 30.0, &idle).is_some()).collect();
        assert_eq!(sent, vec![true, false, false, true, false, false, true]);
    }
}
