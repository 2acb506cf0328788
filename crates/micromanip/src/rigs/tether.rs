//! The simulator's camera and specimen with a real driver's manipulator.
//!
//! A workflow over a real driver needs a camera that sees the tool where the *driver's device*
//! has put it. [`TetheredCamera`] renders the simulator's world (specimen, optics, sensor,
//! cutting) with the tool placed, every frame, where the manipulator is:
//!
//! - **In-process fake** (`fake = true` in the rig file; tests and demos): the protocol fake
//!   (`mm_drivers::fake`) runs inside micromanip on [`VirtualTime`], in lockstep with the
//!   simulator's clock: each grab lets the fake's axes (mm-sim's own `Mechanics`, inside the
//!   fake) run to the frame's mid-exposure, reads their true position, places the world's tool
//!   there, renders, and runs the fake on to the frame's end. The driver talks to the fake over
//!   the real wire protocol (loopback UDP, a pty), so every byte of a workflow goes through
//!   the driver; the fake's mechanics are the tool's mechanics.
//! - **Any device** (a fake in another process, `micromanip devices fake`, or hardware): each
//!   grab waits for the frame's time on the wall clock, asks the driver where it is (what the
//!   device reports, so a Sutter mid-move shows where its move started), and renders there.
//!
//! The world's own manipulator is made an ideal follower for this (no latency, backlash or
//! vibration, 1 nm steps, very fast), so the rendered tool is the device's, sampled once per
//! frame; grooves are drawn along straight lines between those samples. The device's
//! coordinates map to the world's robot frame by a fixed offset (the fake starts where the
//! simulator's tool starts), so the scene and the unknown camera↔robot mounting are those of
//! `--sim` on the same seed.

use std::sync::Arc;
use std::time::Duration;

use mm_core::{Clock, Frame, Point3, RealClock, Timestamp, Um, Vector3};
use mm_drivers::fake::scientifica::{ScientificaFake, ScientificaFakeConfig};
use mm_drivers::fake::sensapex::{SensapexFake, SensapexFakeConfig, UdpFaults};
use mm_drivers::fake::sutter::{SutterFake, SutterFakeConfig};
use mm_drivers::fake::SerialFaults;
use mm_drivers::scientifica::{Scientifica, ScientificaConfig};
use mm_drivers::sensapex::{Sensapex, SensapexConfig};
use mm_drivers::sutter::{Sutter, SutterConfig};
use mm_drivers::time::{DriverClock, FakeTime, VirtualTime};
use mm_rig::{Camera, CameraFormat, Focus, Manipulator, RigError};
use mm_sim::{SimCamera, SimConfig, SimFocus, SimManipulator, Simulator};
use mm_workflow::sim::{Scheduled, SimAction};
use mm_workflow::{Disturbance, Pace, Phase};

use super::devices::{DriverArm, SharedDriver};
use super::file::ManipulatorKind;

/// Speed at which the world's tool follows the device, µm/s (the simulator's top speed: it
/// arrives within a few 0.5 ms substeps, before any exposure's middle).
const FOLLOW_SPEED_UM_PER_S: f64 = 1e5;

/// Makes the simulator's manipulator an ideal follower of another device (module docs).
pub fn make_follower(config: &mut SimConfig) {
    let m = &mut config.manipulator;
    m.latency_ms = 0.0;
    m.backlash_um = 0.0;
    m.position_noise_um = 0.0;
    m.resolution_um = 0.001;
    m.max_speed_um_per_s = FOLLOW_SPEED_UM_PER_S;
    m.max_acceleration_um_per_s2 = 1e7;
}

/// Where the simulator's tool starts, in its robot frame (the middle of the travel).
pub fn sim_home_um(config: &SimConfig) -> [f64; 3] {
    [config.manipulator.travel_um / 2.0; 3]
}

/// A protocol fake running inside micromanip.
#[derive(Debug)]
pub enum RunningFake {
    /// Sensapex on loopback UDP.
    Sensapex(SensapexFake),
    /// Scientifica on a pty.
    Scientifica(ScientificaFake),
    /// Sutter on a pty, the driver on `drive`.
    Sutter(SutterFake, u8),
}

impl RunningFake {
    /// The true position of the axes, in the device's coordinates, µm.
    pub fn true_position_um(&self) -> [f64; 3] {
        match self {
            RunningFake::Sensapex(f) => {
                let p = f.true_position_um();
                [p[0], p[1], p[2]]
            }
            RunningFake::Scientifica(f) => f.true_position_um(),
            RunningFake::Sutter(f, drive) => f.true_position_um(*drive),
        }
    }

    /// Makes the device stop answering (`true`) or answer again.
    pub fn set_silent(&self, silent: bool) {
        match self {
            RunningFake::Sensapex(f) => f.set_faults(UdpFaults { silent, ..f.faults() }),
            RunningFake::Scientifica(f) => f.set_faults(SerialFaults {
                silent,
                ..SerialFaults::default()
            }),
            RunningFake::Sutter(f, _) => f.set_faults(SerialFaults {
                silent,
                ..SerialFaults::default()
            }),
        }
    }
}

/// The fake started for `kind` on `time`, whose axes start at `home_um` (clamped into its
/// travel), the driver opened on it, and the offset from the device's coordinates to the
/// simulator's robot frame.
pub fn start_fake(
    kind: ManipulatorKind,
    drive: u8,
    home_um: [f64; 3],
    time: &VirtualTime,
) -> anyhow::Result<(RunningFake, DriverArm, Vector3<Um>)> {
    use anyhow::Context;
    let clock: Arc<dyn DriverClock> = Arc::new(time.clone());
    let follower = || FakeTime::Virtual(time.follower());
    let offset = |start: [f64; 3]| {
        Vector3::new(
            home_um[0] - start[0],
            home_um[1] - start[1],
            home_um[2] - start[2],
        )
    };
    match kind {
        ManipulatorKind::Sensapex => {
            let mut config = SensapexFakeConfig::default();
            let travel = config.axes.travel_um;
            for (start, home) in config.start_um.iter_mut().zip(home_um) {
                *start = home.clamp(0.0, travel);
            }
            let fake = SensapexFake::start(config, follower()).context("cannot start the Sensapex fake")?;
            let driver = Sensapex::open(SensapexConfig::new(fake.local_addr(), 1), clock)
                .context("the Sensapex driver cannot open the fake")?;
            let start = fake.true_position_um();
            Ok((
                RunningFake::Sensapex(fake),
                DriverArm::Sensapex(driver),
                offset([start[0], start[1], start[2]]),
            ))
        }
        ManipulatorKind::Scientifica => {
            let config = ScientificaFakeConfig::default();
            let (fake, link) = ScientificaFake::start_pty(config, follower())
                .context("cannot start the Scientifica fake")?;
            let driver = Scientifica::open(link, ScientificaConfig::default(), clock)
                .context("the Scientifica driver cannot open the fake")?;
            let start = fake.true_position_um();
            Ok((
                RunningFake::Scientifica(fake),
                DriverArm::Scientifica(driver),
                offset(start),
            ))
        }
        ManipulatorKind::Sutter => {
            let mut config = SutterFakeConfig::default();
            let travel = config.axes.travel_um;
            config.start_um = home_um.map(|h| h.clamp(0.0, travel));
            config.drives = config.drives.max(drive);
            let (fake, link) =
                SutterFake::start_pty(config, follower()).context("cannot start the Sutter fake")?;
            let sutter = SutterConfig {
                drive,
                ..SutterConfig::default()
            };
            let driver = Sutter::open(link, sutter, clock.clone())
                .context("the Sutter driver cannot open the fake")?;
            let start = fake.true_position_um(drive);
            Ok((
                RunningFake::Sutter(fake, drive),
                DriverArm::Sutter(super::slow::SlowSutter::new(driver, clock)),
                offset(start),
            ))
        }
        ManipulatorKind::Sim | ManipulatorKind::None => {
            anyhow::bail!("manipulator.kind = {:?} has no protocol fake", kind.name())
        }
    }
}

/// Where the tool's position comes from.
#[derive(Debug)]
enum Source {
    /// An in-process fake on virtual time.
    Fake {
        fake: Arc<RunningFake>,
        time: VirtualTime,
    },
    /// A driver on the wall clock.
    Driver {
        arm: SharedDriver,
        real: RealClock,
        next_due: Option<Timestamp>,
        last: Option<Point3<Um>>,
    },
}

/// The simulator's camera with the tool where a driver's device is (module docs).
#[derive(Debug)]
pub struct TetheredCamera {
    camera: SimCamera,
    follower: SimManipulator,
    sim: Simulator,
    source: Source,
    offset: Vector3<Um>,
    interval: Duration,
    mid: Duration,
}

impl TetheredCamera {
    fn new(sim: &Simulator, source: Source, offset: Vector3<Um>) -> Self {
        let config = sim.config();
        let interval_ns = (1e9 / config.camera.fps).round() as u64;
        let mid_ns = ((config.camera.exposure_ms * 0.5e6).round() as u64).min(interval_ns);
        Self {
            camera: sim.camera(),
            follower: sim.manipulator(),
            sim: sim.clone(),
            source,
            offset,
            interval: Duration::from_nanos(interval_ns),
            mid: Duration::from_nanos(mid_ns),
        }
    }

    /// Renders the world whose tool follows the in-process `fake` on `time`.
    pub fn on_fake(sim: &Simulator, fake: Arc<RunningFake>, time: VirtualTime, offset: Vector3<Um>) -> Self {
        Self::new(sim, Source::Fake { fake, time }, offset)
    }

    /// Renders the world whose tool follows `arm`'s reported position, paced by the wall clock.
    pub fn on_driver(sim: &Simulator, arm: SharedDriver, offset: Vector3<Um>) -> Self {
        let source = Source::Driver {
            arm,
            real: RealClock::new(),
            next_due: None,
            last: None,
        };
        Self::new(sim, source, offset)
    }
}

impl Camera for TetheredCamera {
    type Error = RigError;

    fn format(&self) -> CameraFormat {
        self.camera.format()
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), RigError> {
        let (interval, mid) = (self.interval, self.mid);
        match &mut self.source {
            Source::Fake { fake, time } => {
                // The driver's waits move the device's time on without frames: the world
                // catches up before the frame starts.
                let world = self.sim.clock().now();
                let device = time.now();
                if device > world {
                    self.sim.advance(device.saturating_since(world));
                }
                time.sleep(mid);
                let p = fake.true_position_um();
                place_tool(&mut self.follower, Point3::new(p[0], p[1], p[2]) + self.offset);
                self.camera.grab(frame)?;
                time.sleep(interval.saturating_sub(mid));
            }
            Source::Driver {
                arm,
                real,
                next_due,
                last,
            } => {
                let now = real.now();
                let due = next_due.unwrap_or(now);
                if due > now {
                    std::thread::sleep(due.saturating_since(now));
                }
                // Late frames do not pile up: the next one is due an interval from now.
                *next_due = Some(due.max(real.now()).after(interval));
                // A device that does not answer keeps the tool where it was last seen; the
                // workflow hears of the fault from the manipulator itself.
                if let Ok(status) = arm.lock().status() {
                    *last = Some(status.position);
                }
                if let Some(p) = *last {
                    place_tool(&mut self.follower, p + self.offset);
                }
                self.camera.grab(frame)?;
            }
        }
        Ok(())
    }
}

/// Moves the world's tool to `world_um` (its robot frame). Outside the world's travel the tool
/// stays put; the driver reports its own faults through the manipulator, not here.
fn place_tool(follower: &mut SimManipulator, world_um: Point3<Um>) {
    let _ = follower.move_to(world_um, FOLLOW_SPEED_UM_PER_S);
}

/// Time passing while a run waits without frames, on a rig whose fake runs on virtual time:
/// the fake's axes move on (the world catches up at the next frame).
#[derive(Debug)]
pub struct FakePace {
    /// The fake's time.
    pub time: VirtualTime,
}

impl Pace for FakePace {
    fn wait(&mut self, duration: Duration) {
        self.time.sleep(duration);
    }

    fn is_simulated(&self) -> bool {
        true
    }
}

/// `--sim-fault` and `--sim-defocus-um` on a rig with an in-process fake: a fault makes the
/// fake stop answering (the driver then times out, as with a cable pulled mid-move); a
/// defocus moves the simulator's focal plane.
#[derive(Debug)]
pub struct FakeDisturbance {
    /// The fake.
    pub fake: Arc<RunningFake>,
    /// The simulator's focus drive.
    pub focus: SimFocus,
    /// What happens when.
    pub schedule: Vec<Scheduled>,
}

impl Disturbance for FakeDisturbance {
    fn before_frame(&mut self, phase: Phase, frames_in_phase: u64) {
        for s in self
            .schedule
            .iter()
            .filter(|s| s.phase == phase && s.frame == frames_in_phase)
        {
            match s.action {
                SimAction::Fault(_) => self.fake.set_silent(true),
                SimAction::Defocus(dz) => {
                    if let Ok(z) = self.focus.z_um() {
                        let _ = self.focus.move_z_to(z + dz);
                    }
                }
            }
        }
    }
}
