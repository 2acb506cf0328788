//! A fake manipulator that records every command, for tests of motion safety.

use mm_core::{Point3, Um, Vector3};

use crate::error::{RigError, RigErrorKind};
use crate::manipulator::{Command, Manipulator, ManipulatorStatus, MotionLimits};

/// A manipulator that moves instantly and logs every command it receives. It can be told to
/// fail from the n-th command on, to test that workflows stop safely on a device fault.
#[derive(Debug, Clone)]
pub struct RecordingManipulator {
    limits: MotionLimits,
    position: Point3<Um>,
    commands: Vec<Command>,
    fail_from: Option<(usize, RigErrorKind)>,
}

impl RecordingManipulator {
    /// A fake at the workspace's lowest corner.
    pub fn new(limits: MotionLimits) -> Self {
        Self {
            limits,
            position: limits.workspace.min,
            commands: Vec::new(),
            fail_from: None,
        }
    }

    /// Every command received, oldest first.
    pub fn commands(&self) -> &[Command] {
        &self.commands
    }

    /// From the `n`-th command (0-based) on, every call fails with `kind`.
    pub fn fail_from(&mut self, n: usize, kind: RigErrorKind) {
        self.fail_from = Some((n, kind));
    }

    fn check(&self) -> Result<(), RigError> {
        match self.fail_from {
            Some((n, kind)) if self.commands.len() >= n => Err(RigError::Device {
                device: "recording manipulator".into(),
                kind,
                message: format!("injected fault after {n} commands"),
            }),
            _ => Ok(()),
        }
    }

    fn record(&mut self, command: Command) -> Result<(), RigError> {
        self.check()?;
        self.commands.push(command);
        Ok(())
    }
}

impl Manipulator for RecordingManipulator {
    type Error = RigError;

    fn position(&mut self) -> Result<Point3<Um>, RigError> {
        self.check()?;
        Ok(self.position)
    }

    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), RigError> {
        self.record(Command::MoveTo {
            target,
            speed_um_per_s,
        })?;
        self.position = target;
        Ok(())
    }

    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), RigError> {
        self.record(Command::Velocity { velocity_um_per_s })
    }

    fn stop(&mut self) -> Result<(), RigError> {
        self.record(Command::Stop)
    }

    fn limits(&self) -> MotionLimits {
        self.limits
    }

    fn status(&mut self) -> Result<ManipulatorStatus, RigError> {
        self.check()?;
        Ok(ManipulatorStatus {
            position: self.position,
            moving: false,
            fault: None,
        })
    }
}
