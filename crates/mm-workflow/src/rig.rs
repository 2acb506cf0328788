//! A rig: the devices a run drives, behind the workspace and speed guard, with what the
//! simulator (or a test) plugs in from outside.
//!
//! The manipulator is always wrapped twice: [`Logged`] records what reached the device, and
//! `mm_rig::Guarded` outside it clamps every command to the configured workspace and speed
//! limits first. A workflow cannot reach the device any other way.

use std::sync::{Arc, Mutex};

use mm_core::{Clock, Point3, Um, Vector3};
use mm_rig::{
    Camera, Command, Focus, GuardError, Guarded, Manipulator, ManipulatorStatus, MotionLimits, RigError,
    RigErrorKind, Workspace,
};

use crate::follow::ToolKind;
use crate::hooks::{Disturbance, Evaluator, Pace};
use crate::latch::StopLatch;

/// What a run needs to know about the rig besides its devices.
#[derive(Clone, Debug, PartialEq)]
pub struct RigInfo {
    /// Where the frames come from, for reports ("simulator scene tissue seed 7", a rig file).
    pub source: String,
    /// Nominal pixel size on the specimen, µm (objective and camera), when known.
    pub um_per_px: Option<f64>,
    /// The tool held by the manipulator.
    pub tool: ToolKind,
    /// The tool's angle to the slide, degrees (the needle holder's mounting), when known.
    pub tool_elevation_deg: Option<f64>,
    /// Whether there is a manipulator that moves (a replayed recording has none).
    pub has_manipulator: bool,
    /// The objective's depth of field, µm, when known.
    pub depth_of_field_um: Option<f64>,
}

/// A command as it reached the device, with whether it was accepted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeviceCommand {
    /// The command after the guard.
    pub command: Command,
    /// Whether the device accepted it.
    pub accepted: bool,
}

/// A manipulator that records every command it passes on (inside the guard: what the device
/// got), so the run can tell its observers.
#[derive(Debug)]
pub struct Logged<M: Manipulator> {
    inner: M,
    log: Arc<Mutex<Vec<DeviceCommand>>>,
}

impl<M: Manipulator> Logged<M> {
    fn record<T>(&self, command: Command, result: Result<T, M::Error>) -> Result<T, M::Error> {
        self.log
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .push(DeviceCommand {
                command,
                accepted: result.is_ok(),
            });
        result
    }

    /// The device.
    pub fn inner(&self) -> &M {
        &self.inner
    }
}

impl<M: Manipulator> Manipulator for Logged<M> {
    type Error = M::Error;

    fn position(&mut self) -> Result<Point3<Um>, Self::Error> {
        self.inner.position()
    }

    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), Self::Error> {
        let result = self.inner.move_to(target, speed_um_per_s);
        self.record(
            Command::MoveTo {
                target,
                speed_um_per_s,
            },
            result,
        )
    }

    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), Self::Error> {
        let result = self.inner.move_velocity(velocity_um_per_s);
        self.record(Command::Velocity { velocity_um_per_s }, result)
    }

    fn stop(&mut self) -> Result<(), Self::Error> {
        let result = self.inner.stop();
        self.record(Command::Stop, result)
    }

    fn limits(&self) -> MotionLimits {
        self.inner.limits()
    }

    fn status(&mut self) -> Result<ManipulatorStatus, Self::Error> {
        self.inner.status()
    }
}

/// The rig's devices and hooks. Long-lived: a live UI runs many workflows on one rig.
pub struct Rig<C: Camera, M: Manipulator, F: Focus> {
    pub(crate) camera: C,
    pub(crate) arm: Guarded<Logged<M>>,
    pub(crate) focus: Option<F>,
    pub(crate) info: RigInfo,
    pub(crate) evaluator: Option<Box<dyn Evaluator>>,
    pub(crate) disturbance: Option<Box<dyn Disturbance>>,
    pub(crate) pace: Box<dyn Pace>,
    pub(crate) clock: Arc<dyn Clock>,
    pub(crate) log: Arc<Mutex<Vec<DeviceCommand>>>,
    pub(crate) latch: StopLatch,
}

impl<C: Camera, M: Manipulator, F: Focus> std::fmt::Debug for Rig<C, M, F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rig")
            .field("info", &self.info)
            .field("limits", &self.arm.effective_limits())
            .field("focus", &self.focus.is_some())
            .field("evaluator", &self.evaluator.is_some())
            .field("disturbance", &self.disturbance.is_some())
            .finish()
    }
}

/// A manual move was refused or failed.
#[derive(Debug, thiserror::Error)]
pub enum JogError<E: std::error::Error> {
    /// The stop latch is tripped: nothing moves until it is reset.
    #[error("the software stop is latched ({reason}); reset it before moving")]
    Latched {
        /// Why it was tripped.
        reason: String,
    },
    /// The rig has no such device.
    #[error("this rig has no focus drive")]
    NoDevice,
    /// The device refused or failed.
    #[error(transparent)]
    Device(E),
}

/// The guard would not take the configured limits.
#[derive(Debug, thiserror::Error)]
#[error("the rig's motion limits: {reason}")]
pub struct LimitsError {
    reason: String,
}

impl<C: Camera, M: Manipulator, F: Focus> Rig<C, M, F> {
    /// A rig from its devices. `limits`: the soft workspace and speed (intersected with the
    /// device's own; `None` takes the device's). `clock` stamps commands; `pace` lets time pass
    /// while waiting without frames.
    pub fn new(
        camera: C,
        manipulator: M,
        limits: Option<MotionLimits>,
        focus: Option<F>,
        info: RigInfo,
        clock: Arc<dyn Clock>,
        pace: Box<dyn Pace>,
    ) -> Result<Self, LimitsError> {
        let log = Arc::new(Mutex::new(Vec::new()));
        let limits = limits.unwrap_or_else(|| manipulator.limits());
        let logged = Logged {
            inner: manipulator,
            log: log.clone(),
        };
        let arm = Guarded::new(logged, limits).map_err(|e| LimitsError {
            reason: e.to_string(),
        })?;
        Ok(Self {
            camera,
            arm,
            focus,
            info,
            evaluator: None,
            disturbance: None,
            pace,
            clock,
            log,
            latch: StopLatch::new(),
        })
    }

    /// Adds ground truth for the reports (evaluation only).
    pub fn with_evaluator(mut self, evaluator: Box<dyn Evaluator>) -> Self {
        self.evaluator = Some(evaluator);
        self
    }

    /// Adds a disturbance (fault injection for the safety tests).
    pub fn with_disturbance(mut self, disturbance: Box<dyn Disturbance>) -> Self {
        self.disturbance = Some(disturbance);
        self
    }

    /// Replaces the disturbance (a new run on the same rig).
    pub fn set_disturbance(&mut self, disturbance: Option<Box<dyn Disturbance>>) {
        self.disturbance = disturbance;
    }

    /// What the run knows about the rig.
    pub fn info(&self) -> &RigInfo {
        &self.info
    }

    /// The limits every command is clamped to.
    pub fn limits(&self) -> MotionLimits {
        self.arm.effective_limits()
    }

    /// The camera (to read its format).
    pub fn camera(&self) -> &C {
        &self.camera
    }

    /// The manipulator behind the guard (read-only; commands go through a run).
    pub fn manipulator(&self) -> &M {
        self.arm.inner().inner()
    }

    /// Whether there is a focus drive.
    pub fn has_focus(&self) -> bool {
        self.focus.is_some()
    }

    /// The ground truth, if the rig has one (evaluation only).
    pub fn evaluator(&self) -> Option<&dyn Evaluator> {
        self.evaluator.as_deref()
    }

    /// The software stop's latch (clone it for a stop button).
    pub fn stop_latch(&self) -> StopLatch {
        self.latch.clone()
    }

    /// Stops all motion now (always allowed, latched or not).
    pub fn stop_now(&mut self) -> Result<(), GuardError<M::Error>> {
        self.arm.stop()
    }

    /// A manual move by `delta` at `speed_um_per_s` through the guard (jogging, outside a
    /// workflow); refused while the stop latch is tripped.
    pub fn jog(
        &mut self,
        delta: Vector3<Um>,
        speed_um_per_s: f64,
    ) -> Result<(), JogError<GuardError<M::Error>>> {
        if self.latch.is_tripped() {
            return Err(JogError::Latched {
                reason: self.latch.reason().unwrap_or_default(),
            });
        }
        self.arm.move_by(delta, speed_um_per_s).map_err(JogError::Device)
    }

    /// The manipulator's position and motion (through the guard).
    pub fn status(&mut self) -> Result<ManipulatorStatus, GuardError<M::Error>> {
        self.arm.status()
    }

    /// The focus drive's height, µm, when there is one.
    pub fn focus_z(&mut self) -> Option<Result<f64, F::Error>> {
        self.focus.as_mut().map(|f| f.z_um())
    }

    /// Moves the focal plane (manual focus, outside a workflow); refused while latched.
    pub fn move_focus(&mut self, z_um: f64) -> Result<(), JogError<F::Error>> {
        if self.latch.is_tripped() {
            return Err(JogError::Latched {
                reason: self.latch.reason().unwrap_or_default(),
            });
        }
        match self.focus.as_mut() {
            Some(f) => f.move_z_to(z_um).map_err(JogError::Device),
            None => Err(JogError::NoDevice),
        }
    }

    /// Grabs a frame outside a workflow (a live view while idle).
    pub fn grab(&mut self, frame: &mut mm_core::Frame) -> Result<(), C::Error> {
        self.camera.grab(frame)
    }
}

/// The error of a stand-in device that does not exist on this rig.
fn absent(device: &str) -> RigError {
    RigError::Device {
        device: device.to_owned(),
        kind: RigErrorKind::Other,
        message: format!("this rig has no {device}"),
    }
}

/// The manipulator of a rig that has none (a replayed recording): it stays at the origin and
/// refuses every move.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoManipulator;

impl Manipulator for NoManipulator {
    type Error = RigError;

    fn position(&mut self) -> Result<Point3<Um>, RigError> {
        Ok(Point3::zero())
    }

    fn move_to(&mut self, _target: Point3<Um>, _speed_um_per_s: f64) -> Result<(), RigError> {
        Err(absent("manipulator"))
    }

    fn move_velocity(&mut self, _velocity_um_per_s: Vector3<Um>) -> Result<(), RigError> {
        Err(absent("manipulator"))
    }

    fn stop(&mut self) -> Result<(), RigError> {
        Ok(())
    }

    fn limits(&self) -> MotionLimits {
        MotionLimits {
            workspace: Workspace {
                min: Point3::zero(),
                max: Point3::zero(),
            },
            max_speed_um_per_s: 1.0,
        }
    }

    fn status(&mut self) -> Result<ManipulatorStatus, RigError> {
        Ok(ManipulatorStatus {
            position: Point3::zero(),
            moving: false,
            fault: None,
        })
    }
}

/// The focus drive of a rig that has none.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoFocus;

impl Focus for NoFocus {
    type Error = RigError;

    fn z_um(&mut self) -> Result<f64, RigError> {
        Err(absent("focus drive"))
    }

    fn move_z_to(&mut self, _z_um: f64) -> Result<(), RigError> {
        Err(absent("focus drive"))
    }

    fn z_range_um(&self) -> (f64, f64) {
        (0.0, 0.0)
    }
}
