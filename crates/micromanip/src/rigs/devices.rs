//! The closed sets of devices a rig is made of (STYLE: devices are chosen at start-up from a
//! closed enum, not by discovery): [`AnyCamera`], [`AnyManipulator`], [`AnyFocus`], each
//! implementing its `mm-rig` trait with [`AnyError`], which keeps every driver's
//! [`RigErrorKind`]. So every command runs `Rig<AnyCamera, AnyManipulator, AnyFocus>`,
//! simulated or real.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use mm_core::{Frame, Point3, Um, Vector3};
use mm_drivers::scientifica::{Scientifica, ScientificaError};
use mm_drivers::sensapex::{Sensapex, SensapexError};
use mm_drivers::sutter::SutterError;
use mm_drivers::transport::SerialTransport;
use mm_rig::{
    Camera, CameraFormat, DeviceError, Focus, FolderCamera, Manipulator, ManipulatorStatus, MotionLimits,
    ReplayCamera, RigError, RigErrorKind,
};
use mm_sim::{SimCamera, SimFocus, SimManipulator};
use mm_workflow::{NoFocus, NoManipulator};

use super::slow::SlowSutter;
use super::tether::TetheredCamera;

/// The GenICam pixel formats micromanip reads (mono 8/12/16 bit; Bayer 8-bit, demosaiced to
/// RGB).
pub const GENICAM_PIXEL_FORMATS: [&str; 7] = [
    "Mono8", "Mono12", "Mono16", "BayerRG8", "BayerGR8", "BayerGB8", "BayerBG8",
];

/// A device fault from any of micromanip's devices, with the driver's own error kept.
#[derive(Debug, thiserror::Error)]
pub enum AnyError {
    /// The simulator, a recording, a followed folder, or an absent device.
    #[error(transparent)]
    Rig(#[from] RigError),
    /// A Sensapex unit.
    #[error(transparent)]
    Sensapex(#[from] SensapexError),
    /// A Scientifica card.
    #[error(transparent)]
    Scientifica(#[from] ScientificaError),
    /// A Sutter controller.
    #[error(transparent)]
    Sutter(#[from] SutterError),
    /// A GenICam camera.
    #[cfg(feature = "genicam")]
    #[error(transparent)]
    Genicam(#[from] mm_drivers::genicam::GenicamError),
}

impl DeviceError for AnyError {
    fn kind(&self) -> RigErrorKind {
        match self {
            AnyError::Rig(e) => e.kind(),
            AnyError::Sensapex(e) => e.kind(),
            AnyError::Scientifica(e) => e.kind(),
            AnyError::Sutter(e) => e.kind(),
            #[cfg(feature = "genicam")]
            AnyError::Genicam(e) => e.kind(),
        }
    }
}

/// The camera of a rig.
#[derive(Debug)]
pub enum AnyCamera {
    /// The simulator's camera, its tool moved by the simulator's manipulator.
    Sim(SimCamera),
    /// The simulator's camera, its tool following a real driver's manipulator.
    Tethered(Box<TetheredCamera>),
    /// A recorded folder.
    Replay(ReplayCamera),
    /// A folder being written by another program.
    Folder(FolderCamera),
    /// A GigE Vision / USB3 Vision camera.
    #[cfg(feature = "genicam")]
    Genicam(Box<mm_drivers::genicam::GenicamCamera>),
}

impl From<SimCamera> for AnyCamera {
    fn from(camera: SimCamera) -> Self {
        AnyCamera::Sim(camera)
    }
}

impl Camera for AnyCamera {
    type Error = AnyError;

    fn format(&self) -> CameraFormat {
        match self {
            AnyCamera::Sim(c) => c.format(),
            AnyCamera::Tethered(c) => c.format(),
            AnyCamera::Replay(c) => c.format(),
            AnyCamera::Folder(c) => c.format(),
            #[cfg(feature = "genicam")]
            AnyCamera::Genicam(c) => c.format(),
        }
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), AnyError> {
        match self {
            AnyCamera::Sim(c) => c.grab(frame).map_err(AnyError::from),
            AnyCamera::Tethered(c) => c.grab(frame).map_err(AnyError::from),
            AnyCamera::Replay(c) => c.grab(frame).map_err(AnyError::from),
            AnyCamera::Folder(c) => c.grab(frame).map_err(AnyError::from),
            #[cfg(feature = "genicam")]
            AnyCamera::Genicam(c) => c.grab(frame).map_err(AnyError::from),
        }
    }
}

/// A real manipulator driver (talking to a device, or to a protocol fake).
#[derive(Debug)]
pub enum DriverArm {
    /// Sensapex uMp over UDP.
    Sensapex(Sensapex),
    /// Scientifica over serial.
    Scientifica(Scientifica<SerialTransport>),
    /// Sutter over serial (slow moves in hops).
    Sutter(SlowSutter),
}

macro_rules! each_driver {
    ($arm:expr, $d:ident => $body:expr) => {
        match $arm {
            DriverArm::Sensapex($d) => $body.map_err(AnyError::from),
            DriverArm::Scientifica($d) => $body.map_err(AnyError::from),
            DriverArm::Sutter($d) => $body.map_err(AnyError::from),
        }
    };
}

impl DriverArm {
    /// The driver's name for messages.
    pub fn name(&self) -> &'static str {
        match self {
            DriverArm::Sensapex(_) => "Sensapex uMp",
            DriverArm::Scientifica(_) => "Scientifica LinLab",
            DriverArm::Sutter(_) => "Sutter MPC",
        }
    }

    /// Waits until the move (and the driver's retries) has finished, at most `max_wait`.
    pub fn wait_until_idle(&mut self, max_wait: Duration) -> Result<ManipulatorStatus, AnyError> {
        each_driver!(self, d => d.wait_until_idle(max_wait))
    }

    /// What the device says about itself (model, firmware, axes), for `devices probe`.
    pub fn describe(&self) -> String {
        match self {
            DriverArm::Sensapex(d) => format!(
                "Sensapex uMp, device id {}, {} axes, at {}",
                d.config().dev_id,
                d.n_axes(),
                d.config().address
            ),
            DriverArm::Scientifica(d) => format!(
                "Scientifica LinLab card {:?}, answering at {} baud",
                d.version(),
                d.baud()
            ),
            DriverArm::Sutter(d) => match d.driver().firmware() {
                Some((major, minor)) => format!("Sutter MPC, firmware {major:x}.{minor:02x}"),
                None => "Sutter MPC (firmware older than 3: no version reply)".to_owned(),
            },
        }
    }
}

impl Manipulator for DriverArm {
    type Error = AnyError;

    fn position(&mut self) -> Result<Point3<Um>, AnyError> {
        each_driver!(self, d => d.position())
    }

    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), AnyError> {
        each_driver!(self, d => d.move_to(target, speed_um_per_s))
    }

    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), AnyError> {
        each_driver!(self, d => d.move_velocity(velocity_um_per_s))
    }

    fn stop(&mut self) -> Result<(), AnyError> {
        each_driver!(self, d => d.stop())
    }

    fn limits(&self) -> MotionLimits {
        match self {
            DriverArm::Sensapex(d) => d.limits(),
            DriverArm::Scientifica(d) => d.limits(),
            DriverArm::Sutter(d) => d.limits(),
        }
    }

    fn status(&mut self) -> Result<ManipulatorStatus, AnyError> {
        each_driver!(self, d => d.status())
    }
}

/// A driver shared between the rig's manipulator and a simulated camera that shows where it
/// is (the camera reads its position once a frame; one thread at a time, never concurrently
/// with a command).
#[derive(Clone, Debug)]
pub struct SharedDriver {
    arm: Arc<Mutex<DriverArm>>,
}

impl SharedDriver {
    /// Shares `arm`.
    pub fn new(arm: DriverArm) -> Self {
        Self {
            arm: Arc::new(Mutex::new(arm)),
        }
    }

    /// The driver, locked (a panic elsewhere leaves the driver usable: its state is the
    /// device's, re-read on the next call).
    pub fn lock(&self) -> MutexGuard<'_, DriverArm> {
        self.arm.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// The manipulator of a rig.
#[derive(Debug)]
pub enum AnyManipulator {
    /// The simulator's.
    Sim(SimManipulator),
    /// A real driver.
    Driver(SharedDriver),
    /// None.
    None(NoManipulator),
}

impl From<SimManipulator> for AnyManipulator {
    fn from(arm: SimManipulator) -> Self {
        AnyManipulator::Sim(arm)
    }
}

macro_rules! each_arm {
    ($arm:expr, $d:ident => $body:expr) => {
        match $arm {
            AnyManipulator::Sim($d) => $body.map_err(AnyError::from),
            AnyManipulator::Driver(shared) => {
                let mut guard = shared.lock();
                let $d = &mut *guard;
                $body
            }
            AnyManipulator::None($d) => $body.map_err(AnyError::from),
        }
    };
}

impl Manipulator for AnyManipulator {
    type Error = AnyError;

    fn position(&mut self) -> Result<Point3<Um>, AnyError> {
        each_arm!(self, d => d.position())
    }

    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), AnyError> {
        each_arm!(self, d => d.move_to(target, speed_um_per_s))
    }

    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), AnyError> {
        each_arm!(self, d => d.move_velocity(velocity_um_per_s))
    }

    fn stop(&mut self) -> Result<(), AnyError> {
        each_arm!(self, d => d.stop())
    }

    fn limits(&self) -> MotionLimits {
        match self {
            AnyManipulator::Sim(d) => d.limits(),
            AnyManipulator::Driver(shared) => shared.lock().limits(),
            AnyManipulator::None(d) => d.limits(),
        }
    }

    fn status(&mut self) -> Result<ManipulatorStatus, AnyError> {
        each_arm!(self, d => d.status())
    }
}

/// The focus drive of a rig.
#[derive(Debug)]
pub enum AnyFocus {
    /// The simulator's.
    Sim(SimFocus),
    /// None.
    None(NoFocus),
}

impl From<SimFocus> for AnyFocus {
    fn from(focus: SimFocus) -> Self {
        AnyFocus::Sim(focus)
    }
}

impl Focus for AnyFocus {
    type Error = AnyError;

    fn z_um(&mut self) -> Result<f64, AnyError> {
        match self {
            AnyFocus::Sim(f) => Ok(f.z_um()?),
            AnyFocus::None(f) => Ok(f.z_um()?),
        }
    }

    fn move_z_to(&mut self, z_um: f64) -> Result<(), AnyError> {
        match self {
            AnyFocus::Sim(f) => Ok(f.move_z_to(z_um)?),
            AnyFocus::None(f) => Ok(f.move_z_to(z_um)?),
        }
    }

    fn z_range_um(&self) -> (f64, f64) {
        match self {
            AnyFocus::Sim(f) => f.z_range_um(),
            AnyFocus::None(f) => f.z_range_um(),
        }
    }
}
