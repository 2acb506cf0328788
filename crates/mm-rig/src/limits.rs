//! Enforcing workspace and speed limits on every command before it reaches a device.

use mm_core::{Point3, Um, Vector3};

use crate::error::{DeviceError, RigErrorKind};
use crate::manipulator::{Command, Manipulator, ManipulatorStatus, MotionLimits};

/// What the guard changed in a command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Adjustment {
    /// The target lay outside the workspace and was moved to its nearest point inside.
    TargetClamped {
        /// What was asked.
        requested: Point3<Um>,
        /// What was sent.
        sent: Point3<Um>,
    },
    /// The speed exceeded the limit and was reduced.
    SpeedClamped {
        /// What was asked, µm/s.
        requested_um_per_s: f64,
        /// What was sent, µm/s.
        sent_um_per_s: f64,
    },
    /// A velocity move was turned into a move that ends on the workspace boundary, so the
    /// tool cannot run out of the workspace whatever happens to later commands.
    VelocityBounded {
        /// Where the move now ends.
        stop_at: Point3<Um>,
    },
}

/// Errors of a guarded manipulator: either the guard refused the command or the device failed.
#[derive(Debug, thiserror::Error)]
pub enum GuardError<E: DeviceError> {
    /// The command was refused before reaching the device.
    #[error("command refused: {reason}")]
    Refused {
        /// Why.
        reason: String,
    },
    /// The device reported a fault.
    #[error(transparent)]
    Device(E),
}

impl<E: DeviceError> DeviceError for GuardError<E> {
    fn kind(&self) -> RigErrorKind {
        match self {
            GuardError::Refused { .. } => RigErrorKind::InvalidCommand,
            GuardError::Device(e) => e.kind(),
        }
    }
}

/// A manipulator wrapped so that every command is checked against configured limits: targets
/// are clamped into the workspace, speeds to the top speed, velocity moves bounded by the
/// workspace, and non-finite numbers refused. The effective limits are the intersection of the
/// configured ones and the device's own.
#[derive(Debug)]
pub struct Guarded<M: Manipulator> {
    inner: M,
    /// The configured limits, intersected with the device's own.
    configured: MotionLimits,
    /// The limits in force: `configured`, or tighter for a while ([`Guarded::restrict`]).
    limits: MotionLimits,
    adjustments: Vec<Adjustment>,
}

impl<M: Manipulator> Guarded<M> {
    /// Wraps `inner` with `configured` limits. Fails when they do not overlap the device's
    /// own travel or the speed is not positive.
    pub fn new(inner: M, configured: MotionLimits) -> Result<Self, GuardError<M::Error>> {
        let device = inner.limits();
        let workspace =
            configured
                .workspace
                .intersect(&device.workspace)
                .ok_or_else(|| GuardError::Refused {
                    reason: format!(
                        "configured workspace {:?}..{:?} does not overlap the device's travel {:?}..{:?}",
                        configured.workspace.min,
                        configured.workspace.max,
                        device.workspace.min,
                        device.workspace.max
                    ),
                })?;
        let speed = configured.max_speed_um_per_s.min(device.max_speed_um_per_s);
        if !(speed.is_finite() && speed > 0.0) {
            return Err(GuardError::Refused {
                reason: format!("max_speed_um_per_s must be a positive number, got {speed}"),
            });
        }
        let limits = MotionLimits {
            workspace,
            max_speed_um_per_s: speed,
        };
        Ok(Self {
            inner,
            configured: limits,
            limits,
            adjustments: Vec::new(),
        })
    }

    /// Tightens the limits for a while (a workflow's phase that needs a smaller box or a lower
    /// speed): the new limits are the intersection of `tighter` with the configured ones, so
    /// they can never grow past them. Fails, changing nothing, when the two do not overlap.
    pub fn restrict(&mut self, tighter: MotionLimits) -> Result<MotionLimits, GuardError<M::Error>> {
        let workspace = self
            .configured
            .workspace
            .intersect(&tighter.workspace)
            .ok_or_else(|| GuardError::Refused {
                reason: format!(
                    "the box {:?}..{:?} does not overlap the configured workspace {:?}..{:?}",
                    tighter.workspace.min,
                    tighter.workspace.max,
                    self.configured.workspace.min,
                    self.configured.workspace.max
                ),
            })?;
        let speed = tighter.max_speed_um_per_s.min(self.configured.max_speed_um_per_s);
        if !(speed.is_finite() && speed > 0.0) {
            return Err(GuardError::Refused {
                reason: format!("max_speed_um_per_s must be a positive number, got {speed}"),
            });
        }
        self.limits = MotionLimits {
            workspace,
            max_speed_um_per_s: speed,
        };
        Ok(self.limits)
    }

    /// Back to the configured limits.
    pub fn relax(&mut self) {
        self.limits = self.configured;
    }

    /// The limits in force.
    pub fn effective_limits(&self) -> MotionLimits {
        self.limits
    }

    /// Adjustments made since the last call, oldest first (for logs and run reports).
    pub fn take_adjustments(&mut self) -> Vec<Adjustment> {
        std::mem::take(&mut self.adjustments)
    }

    /// The wrapped device.
    pub fn inner(&self) -> &M {
        &self.inner
    }

    /// The wrapped device, writable (bypasses the guard: for tests and shutdown only).
    pub fn inner_mut(&mut self) -> &mut M {
        &mut self.inner
    }

    /// Unwraps the device.
    pub fn into_inner(self) -> M {
        self.inner
    }

    fn clamp_speed(&mut self, requested: f64) -> Result<f64, GuardError<M::Error>> {
        if !(requested.is_finite() && requested > 0.0) {
            return Err(GuardError::Refused {
                reason: format!("speed must be a positive number of µm/s, got {requested}"),
            });
        }
        let sent = requested.min(self.limits.max_speed_um_per_s);
        if sent < requested {
            self.adjustments.push(Adjustment::SpeedClamped {
                requested_um_per_s: requested,
                sent_um_per_s: sent,
            });
        }
        Ok(sent)
    }

    /// Sends a [`Command`] through the guard.
    pub fn send(&mut self, command: Command) -> Result<(), GuardError<M::Error>> {
        match command {
            Command::MoveTo {
                target,
                speed_um_per_s,
            } => self.move_to(target, speed_um_per_s),
            Command::Velocity { velocity_um_per_s } => self.move_velocity(velocity_um_per_s),
            Command::Stop => self.stop(),
        }
    }
}

impl<M: Manipulator> Manipulator for Guarded<M> {
    type Error = GuardError<M::Error>;

    fn position(&mut self) -> Result<Point3<Um>, Self::Error> {
        self.inner.position().map_err(GuardError::Device)
    }

    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), Self::Error> {
        if !target.is_finite() {
            return Err(GuardError::Refused {
                reason: format!("target {target:?} is not finite"),
            });
        }
        let speed = self.clamp_speed(speed_um_per_s)?;
        let sent = self.limits.workspace.clamp(target);
        if sent != target {
            self.adjustments.push(Adjustment::TargetClamped {
                requested: target,
                sent,
            });
        }
        self.inner.move_to(sent, speed).map_err(GuardError::Device)
    }

    fn move_by(&mut self, delta: Vector3<Um>, speed_um_per_s: f64) -> Result<(), Self::Error> {
        if !delta.to_point().is_finite() {
            return Err(GuardError::Refused {
                reason: format!("relative move {delta:?} is not finite"),
            });
        }
        let here = self.position()?;
        self.move_to(here + delta, speed_um_per_s)
    }

    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), Self::Error> {
        if !velocity_um_per_s.to_point().is_finite() {
            return Err(GuardError::Refused {
                reason: format!("velocity {velocity_um_per_s:?} is not finite"),
            });
        }
        let speed = velocity_um_per_s.norm();
        if speed == 0.0 {
            return self.stop();
        }
        let sent_speed = self.clamp_speed(speed)?;
        let position = self.position()?;
        let here = self.limits.workspace.clamp(position);
        let stop_at = self.limits.workspace.exit_point(here, velocity_um_per_s);
        self.adjustments.push(Adjustment::VelocityBounded { stop_at });
        if stop_at.distance(&here) == 0.0 {
            return self.inner.stop().map_err(GuardError::Device);
        }
        self.inner
            .move_to(stop_at, sent_speed)
            .map_err(GuardError::Device)
    }

    fn stop(&mut self) -> Result<(), Self::Error> {
        self.inner.stop().map_err(GuardError::Device)
    }

    fn limits(&self) -> MotionLimits {
        self.limits
    }

    fn status(&mut self) -> Result<ManipulatorStatus, Self::Error> {
        self.inner.status().map_err(GuardError::Device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manipulator::Workspace;
    use crate::recording::RecordingManipulator;

    fn limits() -> MotionLimits {
        MotionLimits {
            workspace: Workspace {
                min: Point3::new(0.0, 0.0, 0.0),
                max: Point3::new(100.0, 100.0, 50.0),
            },
            max_speed_um_per_s: 200.0,
        }
    }

    #[test]
    fn targets_and_speeds_are_clamped_before_reaching_the_device() {
        let mut m = Guarded::new(RecordingManipulator::new(limits()), limits()).unwrap();
        m.move_to(Point3::new(150.0, -10.0, 20.0), 1000.0).unwrap();
        let log = m.inner().commands();
        assert_eq!(
            log,
            &[Command::MoveTo {
                target: Point3::new(100.0, 0.0, 20.0),
                speed_um_per_s: 200.0
            }]
        );
        let adj = m.take_adjustments();
        assert_eq!(adj.len(), 2);
    }

    #[test]
    fn velocity_moves_end_on_the_workspace_boundary() {
        let mut m = Guarded::new(RecordingManipulator::new(limits()), limits()).unwrap();
        m.move_to(Point3::new(50.0, 50.0, 10.0), 100.0).unwrap();
        m.move_velocity(Vector3::new(10.0, 0.0, -10.0)).unwrap();
        // From (50, 50, 10) along (1, 0, -1): z hits 0 first, at x = 60.
        let last = *m.inner().commands().last().unwrap();
        assert_eq!(
            last,
            Command::MoveTo {
                target: Point3::new(60.0, 50.0, 0.0),
                speed_um_per_s: 10.0 * 2f64.sqrt()
            }
        );
    }

    #[test]
    fn non_finite_and_bad_speeds_are_refused() {
        let mut m = Guarded::new(RecordingManipulator::new(limits()), limits()).unwrap();
        assert!(matches!(
            m.move_to(Point3::new(f64::NAN, 0.0, 0.0), 10.0),
            Err(GuardError::Refused { .. })
        ));
        assert!(m.move_to(Point3::new(1.0, 0.0, 0.0), -1.0).is_err());
        assert!(m.move_to(Point3::new(1.0, 0.0, 0.0), f64::INFINITY).is_err());
        assert!(m.move_velocity(Vector3::new(f64::NAN, 0.0, 0.0)).is_err());
        assert!(m.inner().commands().is_empty());
    }

    #[test]
    fn restricted_limits_never_grow_past_the_configured_ones() {
        let mut m = Guarded::new(RecordingManipulator::new(limits()), limits()).unwrap();
        let mut wide = limits();
        wide.workspace.min = Point3::new(50.0, -1000.0, 0.0);
        wide.workspace.max = Point3::new(1000.0, 1000.0, 1000.0);
        wide.max_speed_um_per_s = 1e6;
        let now = m.restrict(wide).unwrap();
        assert_eq!(now.workspace.min, Point3::new(50.0, 0.0, 0.0));
        assert_eq!(now.workspace.max, Point3::new(100.0, 100.0, 50.0));
        assert_eq!(now.max_speed_um_per_s, 200.0);
        m.move_to(Point3::new(0.0, 0.0, 0.0), 10.0).unwrap();
        assert_eq!(
            *m.inner().commands().last().unwrap(),
            Command::MoveTo {
                target: Point3::new(50.0, 0.0, 0.0),
                speed_um_per_s: 10.0
            }
        );
        let mut outside = limits();
        outside.workspace.min = Point3::new(500.0, 0.0, 0.0);
        outside.workspace.max = Point3::new(600.0, 10.0, 10.0);
        assert!(m.restrict(outside).is_err());
        assert_eq!(m.effective_limits(), now, "a refused restriction changes nothing");
        m.relax();
        assert_eq!(m.effective_limits(), limits());
    }

    #[test]
    fn configured_limits_are_intersected_with_the_device() {
        let mut configured = limits();
        configured.workspace.max = Point3::new(1000.0, 40.0, 1000.0);
        configured.max_speed_um_per_s = 1e6;
        let m = Guarded::new(RecordingManipulator::new(limits()), configured).unwrap();
        let eff = m.effective_limits();
        assert_eq!(eff.workspace.max, Point3::new(100.0, 40.0, 50.0));
        assert_eq!(eff.max_speed_um_per_s, 200.0);
        configured.workspace.min = Point3::new(500.0, 0.0, 0.0);
        assert!(Guarded::new(RecordingManipulator::new(limits()), configured).is_err());
    }
}
