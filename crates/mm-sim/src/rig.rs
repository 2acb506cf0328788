//! The simulator as devices: [`Simulator`] builds a scene and hands out a camera, a
//! manipulator and a focus drive that implement the `mm-rig` traits and share one world.
//!
//! Simulated time advances only when the camera grabs a frame (one frame interval) or through
//! [`Simulator::advance`], so a camera-paced control loop runs exactly as on a rig, and a run is
//! deterministic whatever the host machine's speed.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use mm_core::{Frame, Point3, SimClock, Um, Vector3};
use mm_rig::{
    Camera, CameraFormat, Command, Focus, Manipulator, ManipulatorStatus, MotionLimits, RigError,
    RigErrorKind, Workspace,
};

use crate::config::{ConfigError, SimConfig};
use crate::eval::GroundTruth;
use crate::state::{SimState, STATE_FORMAT};
use crate::world::World;

/// Errors of the simulator itself (device-level errors are [`RigError`]s).
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A saved state does not fit this simulator.
    #[error("saved state does not match: {reason}")]
    State {
        /// Why.
        reason: String,
    },
}

/// A simulated microscope rig.
#[derive(Debug, Clone)]
pub struct Simulator {
    world: Arc<Mutex<World>>,
    clock: SimClock,
}

fn lock(world: &Mutex<World>) -> MutexGuard<'_, World> {
    // A panic while holding the lock cannot leave the world half-updated in a way that matters
    // more than losing the run, so take the data regardless.
    world.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Simulator {
    /// Builds the scene of `config` for `seed` (validating the config first).
    pub fn new(config: SimConfig, seed: u64) -> Result<Self, SimError> {
        config.validate()?;
        let world = World::new(config, seed);
        let clock = world.clock.clone();
        Ok(Self {
            world: Arc::new(Mutex::new(world)),
            clock,
        })
    }

    /// Rebuilds the scene and continues from a saved state.
    pub fn restore(config: SimConfig, state: &SimState) -> Result<Self, SimError> {
        if state.format != STATE_FORMAT {
            return Err(SimError::State {
                reason: format!("format {} but this build reads {STATE_FORMAT}", state.format),
            });
        }
        let sim = Self::new(config, state.seed)?;
        lock(&sim.world).restore(state);
        Ok(sim)
    }

    /// A snapshot to continue from later.
    pub fn save_state(&self) -> SimState {
        lock(&self.world).save()
    }

    /// The camera.
    pub fn camera(&self) -> SimCamera {
        SimCamera {
            world: self.world.clone(),
        }
    }

    /// The manipulator (wrap it in [`mm_rig::Guarded`] to enforce configured limits).
    pub fn manipulator(&self) -> SimManipulator {
        SimManipulator {
            world: self.world.clone(),
        }
    }

    /// The focus drive.
    pub fn focus(&self) -> SimFocus {
        SimFocus {
            world: self.world.clone(),
        }
    }

    /// The simulated clock every timestamp comes from.
    pub fn clock(&self) -> SimClock {
        self.clock.clone()
    }

    /// The evaluation API: ground truth, for evaluation code only.
    pub fn ground_truth(&self) -> GroundTruth {
        GroundTruth::new(self.world.clone())
    }

    /// The configuration in force.
    pub fn config(&self) -> SimConfig {
        lock(&self.world).config.clone()
    }

    /// Micrometres per pixel.
    pub fn um_per_px(&self) -> f64 {
        lock(&self.world).optics.um_per_px
    }

    /// Lets simulated time pass without grabbing frames (e.g. waiting for a move to settle).
    pub fn advance(&self, duration: Duration) {
        let ns = u64::try_from(duration.as_nanos()).unwrap_or(u64::MAX);
        lock(&self.world).advance(ns);
    }
}

/// The simulated camera.
#[derive(Debug, Clone)]
pub struct SimCamera {
    world: Arc<Mutex<World>>,
}

impl Camera for SimCamera {
    type Error = RigError;

    fn format(&self) -> CameraFormat {
        let w = lock(&self.world);
        CameraFormat {
            width: w.width as u32,
            height: w.height as u32,
            pixel_format: w.pixel_format(),
            bit_depth: w.config.camera.bit_depth,
            fps: w.config.camera.fps,
        }
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), RigError> {
        lock(&self.world).grab(frame);
        Ok(())
    }
}

/// The simulated manipulator.
#[derive(Debug, Clone)]
pub struct SimManipulator {
    world: Arc<Mutex<World>>,
}

const DEVICE: &str = "simulated manipulator";

fn device_fault(kind: RigErrorKind) -> RigError {
    RigError::Device {
        device: DEVICE.into(),
        kind,
        message: "the device does not answer".into(),
    }
}

impl SimManipulator {
    fn check(world: &World) -> Result<(), RigError> {
        match world.fault() {
            Some(kind @ (RigErrorKind::Timeout | RigErrorKind::Disconnected | RigErrorKind::Other)) => {
                Err(device_fault(kind))
            }
            _ => Ok(()),
        }
    }

    fn send(&mut self, command: Command) -> Result<(), RigError> {
        let mut w = lock(&self.world);
        Self::check(&w)?;
        let limits = device_limits(&w);
        match command {
            Command::MoveTo {
                target,
                speed_um_per_s,
            } => {
                if !(target.is_finite() && speed_um_per_s.is_finite() && speed_um_per_s > 0.0) {
                    return Err(RigError::InvalidCommand {
                        command: format!("{command:?}"),
                        reason: "target and speed must be finite, speed positive".into(),
                    });
                }
                if !limits.workspace.contains(target) || speed_um_per_s > limits.max_speed_um_per_s {
                    return Err(RigError::Device {
                        device: DEVICE.into(),
                        kind: RigErrorKind::OutOfRange,
                        message: format!(
                            "{command:?} outside travel {:?}..{:?} or above {} µm/s",
                            limits.workspace.min, limits.workspace.max, limits.max_speed_um_per_s
                        ),
                    });
                }
            }
            Command::Velocity { velocity_um_per_s } => {
                if !velocity_um_per_s.to_point().is_finite() {
                    return Err(RigError::InvalidCommand {
                        command: format!("{command:?}"),
                        reason: "velocity must be finite".into(),
                    });
                }
            }
            Command::Stop => {}
        }
        w.command(command);
        Ok(())
    }
}

fn device_limits(w: &World) -> MotionLimits {
    let travel = w.config.manipulator.travel_um;
    MotionLimits {
        workspace: Workspace {
            min: Point3::new(0.0, 0.0, 0.0),
            max: Point3::new(travel, travel, travel),
        },
        max_speed_um_per_s: w.config.manipulator.max_speed_um_per_s,
    }
}

impl Manipulator for SimManipulator {
    type Error = RigError;

    fn position(&mut self) -> Result<Point3<Um>, RigError> {
        let w = lock(&self.world);
        Self::check(&w)?;
        Ok(w.mech.reported_position())
    }

    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), RigError> {
        self.send(Command::MoveTo {
            target,
            speed_um_per_s,
        })
    }

    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), RigError> {
        self.send(Command::Velocity { velocity_um_per_s })
    }

    fn stop(&mut self) -> Result<(), RigError> {
        self.send(Command::Stop)
    }

    fn limits(&self) -> MotionLimits {
        device_limits(&lock(&self.world))
    }

    fn status(&mut self) -> Result<ManipulatorStatus, RigError> {
        let w = lock(&self.world);
        Self::check(&w)?;
        Ok(ManipulatorStatus {
            position: w.mech.reported_position(),
            moving: w.mech.is_moving(),
            fault: w.fault(),
        })
    }
}

/// The simulated focus drive; moves are immediate.
#[derive(Debug, Clone)]
pub struct SimFocus {
    world: Arc<Mutex<World>>,
}

impl Focus for SimFocus {
    type Error = RigError;

    fn z_um(&mut self) -> Result<f64, RigError> {
        Ok(lock(&self.world).focal_z_um)
    }

    fn move_z_to(&mut self, z_um: f64) -> Result<(), RigError> {
        let mut w = lock(&self.world);
        let [lo, hi] = w.config.optics.focus_range_um;
        if !(z_um.is_finite() && (lo..=hi).contains(&z_um)) {
            return Err(RigError::Device {
                device: "simulated focus".into(),
                kind: RigErrorKind::OutOfRange,
                message: format!("focus z {z_um} µm outside [{lo}, {hi}]"),
            });
        }
        w.focal_z_um = z_um;
        Ok(())
    }

    fn z_range_um(&self) -> (f64, f64) {
        let [lo, hi] = lock(&self.world).config.optics.focus_range_um;
        (lo, hi)
    }
}
