//! The manipulator trait and the commands it takes.

use mm_core::{Point3, Um, Vector3};

use crate::error::{DeviceError, RigErrorKind};

/// An axis-aligned box of allowed tool positions in the robot frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Workspace {
    /// Lowest corner, µm.
    pub min: Point3<Um>,
    /// Highest corner, µm.
    pub max: Point3<Um>,
}

impl Workspace {
    /// True when `p` lies inside (boundaries included).
    pub fn contains(&self, p: Point3<Um>) -> bool {
        (self.min.x..=self.max.x).contains(&p.x)
            && (self.min.y..=self.max.y).contains(&p.y)
            && (self.min.z..=self.max.z).contains(&p.z)
    }

    /// The nearest point inside.
    pub fn clamp(&self, p: Point3<Um>) -> Point3<Um> {
        Point3::new(
            p.x.clamp(self.min.x, self.max.x),
            p.y.clamp(self.min.y, self.max.y),
            p.z.clamp(self.min.z, self.max.z),
        )
    }

    /// The farthest point reachable from `from` (inside) along `direction`: where a velocity
    /// command must stop (`from` itself for a zero direction).
    pub fn exit_point(&self, from: Point3<Um>, direction: Vector3<Um>) -> Point3<Um> {
        let mut t_max = f64::INFINITY;
        let axes = [
            (from.x, direction.x, self.min.x, self.max.x),
            (from.y, direction.y, self.min.y, self.max.y),
            (from.z, direction.z, self.min.z, self.max.z),
        ];
        for (p, d, lo, hi) in axes {
            if d > 0.0 {
                t_max = t_max.min((hi - p) / d);
            } else if d < 0.0 {
                t_max = t_max.min((lo - p) / d);
            }
        }
        let t = if t_max.is_finite() { t_max.max(0.0) } else { 0.0 };
        self.clamp(from + direction * t)
    }

    /// The overlap of two workspaces, or `None` when they are disjoint.
    pub fn intersect(&self, other: &Workspace) -> Option<Workspace> {
        let min = Point3::new(
            self.min.x.max(other.min.x),
            self.min.y.max(other.min.y),
            self.min.z.max(other.min.z),
        );
        let max = Point3::new(
            self.max.x.min(other.max.x),
            self.max.y.min(other.max.y),
            self.max.z.min(other.max.z),
        );
        (min.x <= max.x && min.y <= max.y && min.z <= max.z).then_some(Workspace { min, max })
    }
}

/// Where the tool may go and how fast.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionLimits {
    /// Allowed positions.
    pub workspace: Workspace,
    /// Largest speed along the path, µm/s.
    pub max_speed_um_per_s: f64,
}

/// One command as sent to a manipulator (also what recording fakes log).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "command", rename_all = "snake_case")]
pub enum Command {
    /// Go to an absolute position at a path speed.
    MoveTo {
        /// Target, µm.
        target: Point3<Um>,
        /// Path speed, µm/s.
        speed_um_per_s: f64,
    },
    /// Move at a constant velocity until told otherwise.
    Velocity {
        /// Velocity, µm/s per axis.
        velocity_um_per_s: Vector3<Um>,
    },
    /// Stop all motion now.
    Stop,
}

/// What the manipulator is doing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ManipulatorStatus {
    /// Last known position, µm.
    pub position: Point3<Um>,
    /// True while any axis moves.
    pub moving: bool,
    /// A latched fault, if any.
    pub fault: Option<RigErrorKind>,
}

/// A motorised 3-axis micromanipulator holding the tool. Moves return once the command is
/// accepted; motion goes on in the background and [`Manipulator::status`] reports it.
pub trait Manipulator {
    /// The driver's error.
    type Error: DeviceError;

    /// Current tool position in the robot frame, µm.
    fn position(&mut self) -> Result<Point3<Um>, Self::Error>;

    /// Starts a straight move to `target` at `speed_um_per_s`.
    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), Self::Error>;

    /// Starts a straight move by `delta` from the current position.
    fn move_by(&mut self, delta: Vector3<Um>, speed_um_per_s: f64) -> Result<(), Self::Error> {
        let here = self.position()?;
        self.move_to(here + delta, speed_um_per_s)
    }

    /// Moves at a constant velocity until the next command.
    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), Self::Error>;

    /// Stops all axes as fast as the device allows.
    fn stop(&mut self) -> Result<(), Self::Error>;

    /// The device's own travel range and top speed.
    fn limits(&self) -> MotionLimits;

    /// Position, motion and fault state.
    fn status(&mut self) -> Result<ManipulatorStatus, Self::Error>;
}
