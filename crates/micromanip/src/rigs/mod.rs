//! Choosing and opening the rig every workflow command runs on: the simulator (`--sim`) or
//! the devices a rig file names (`--rig rig.toml`), as one type,
//! `Rig<AnyCamera, AnyManipulator, AnyFocus>` ([`AnyRig`]).
//!
//! - [`file`]: the rig file's keys and their checks.
//! - [`devices`]: the closed device enums and their error type.
//! - [`tether`]: the simulator's camera and specimen with a real driver's manipulator (an
//!   in-process protocol fake on simulated time, or any device on the wall clock).
//!
//! A command loads its choice ([`RigSetup::load`]), adjusts the simulator's config where it
//! has one ([`RigSetup::sim_config_mut`]: the tip's start, the focal plane), then opens the
//! devices ([`RigSetup::open`]). Faults are the drivers' (timeouts and silent devices map to
//! `RigErrorKind`), handled by the run's one safe exit; nothing here reconnects on its own.

pub mod devices;
pub mod file;
pub mod slow;
pub mod tether;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use mm_core::{Point3, RealClock, Vector3};
use mm_drivers::scientifica::{proto::CardVersion, Scientifica, ScientificaConfig};
use mm_drivers::sensapex::{Sensapex, SensapexConfig};
use mm_drivers::sutter::{Sutter, SutterConfig};
use mm_drivers::time::{DriverClock, RealTime as DriverRealTime, VirtualTime};
use mm_drivers::transport::SerialTransport;
use mm_rig::{FolderCamera, FolderConfig, Manipulator, MotionLimits, ReplayCamera, Workspace};
use mm_sim::{Scene, SimConfig, Simulator};
use mm_workflow::follow::ToolKind;
use mm_workflow::sim::{sim_rig_as, sim_rig_with, Scheduled, SimDevices};
use mm_workflow::{NoManipulator, RealTime, Rig, RigInfo};

use self::devices::{AnyCamera, AnyFocus, AnyManipulator, DriverArm, SharedDriver};
use self::file::{CameraKind, FocusKind, ManipulatorKind, RigFile, ToolName};
use self::tether::{FakeDisturbance, FakePace, TetheredCamera};
use crate::cli::{SceneArg, SceneArgs};
use crate::sim_cmd::load_config;

/// Every command's rig type.
pub type AnyRig = Rig<AnyCamera, AnyManipulator, AnyFocus>;

/// `--sim SCENE` (with `--seed`, `--config`) or `--rig FILE`.
#[derive(Clone, Debug)]
pub enum RigChoice {
    /// The built-in simulator.
    Sim(SceneArgs),
    /// A rig file.
    File(PathBuf),
}

impl RigChoice {
    /// From a command's flags: `--rig` wins (clap makes the two exclusive), else the scene.
    pub fn from_flags(
        rig: Option<&Path>,
        scene: Option<SceneArg>,
        seed: u64,
        config: Option<&Path>,
    ) -> Result<Self> {
        match (rig, scene) {
            (Some(path), _) => {
                if config.is_some() {
                    bail!("--config is for --sim; a rig file names its simulator config as camera.config");
                }
                Ok(RigChoice::File(path.to_path_buf()))
            }
            (None, Some(scene)) => Ok(RigChoice::Sim(SceneArgs {
                scene,
                seed,
                config: config.map(Path::to_path_buf),
            })),
            (None, None) => bail!("give --sim SCENE (the built-in simulator) or --rig FILE (a rig file)"),
        }
    }
}

/// A choice loaded and checked, before any device is opened.
#[derive(Debug)]
pub struct RigSetup {
    file: Option<(PathBuf, RigFile)>,
    scene: Option<Scene>,
    sim_config: Option<SimConfig>,
    seed: u64,
}

impl RigSetup {
    /// Loads the simulator's config or the rig file (and the simulator config it names).
    pub fn load(choice: &RigChoice) -> Result<Self> {
        match choice {
            RigChoice::Sim(scene) => {
                let (s, config) = load_config(scene)?;
                Ok(Self {
                    file: None,
                    scene: Some(s),
                    sim_config: Some(config),
                    seed: scene.seed,
                })
            }
            RigChoice::File(path) => {
                let rig = RigFile::load(path)?;
                let (scene, sim_config, seed) = if rig.camera.kind == CameraKind::Sim {
                    let args = SceneArgs {
                        scene: match &rig.camera.scene {
                            Some(name) => Scene::from_name(name)
                                .with_context(|| format!("camera.scene: {}", path.display()))?
                                .into(),
                            None => SceneArg::Tissue,
                        },
                        seed: rig.camera.seed.unwrap_or(7),
                        config: rig.camera.config.clone(),
                    };
                    let (s, config) = load_config(&args)
                        .with_context(|| format!("camera.scene or camera.config: {}", path.display()))?;
                    (Some(s), Some(config), args.seed)
                } else {
                    (None, None, 0)
                };
                Ok(Self {
                    file: Some((path.clone(), rig)),
                    scene,
                    sim_config,
                    seed,
                })
            }
        }
    }

    /// The simulator's config, when the camera is the simulator's.
    pub fn sim_config(&self) -> Option<&SimConfig> {
        self.sim_config.as_ref()
    }

    /// The simulator's config to adjust before opening (the tip's start, the focal plane).
    pub fn sim_config_mut(&mut self) -> Option<&mut SimConfig> {
        self.sim_config.as_mut()
    }

    /// The simulator's scene, when there is one.
    pub fn scene(&self) -> Option<Scene> {
        self.scene
    }

    /// The seed of the simulator.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The rig file, when the choice was one.
    pub fn rig_file(&self) -> Option<&RigFile> {
        self.file.as_ref().map(|(_, f)| f)
    }

    /// The files this rig was made from, for the run folder's record of its inputs.
    pub fn inputs(&self) -> Vec<PathBuf> {
        let mut out = Vec::new();
        if let Some((path, rig)) = &self.file {
            out.push(path.clone());
            out.extend(rig.camera.config.clone());
        }
        out
    }

    /// Opens the devices. `schedule`: simulator disturbances (`--sim-fault`,
    /// `--sim-defocus-um`), for the simulator or an in-process fake only.
    pub fn open(self, schedule: Vec<Scheduled>) -> Result<OpenedRig> {
        let Some((path, file)) = self.file else {
            let (Some(scene), Some(config)) = (self.scene, self.sim_config) else {
                bail!("no simulator configuration");
            };
            let (rig, sim) =
                sim_rig_as::<AnyCamera, AnyManipulator, AnyFocus>(config, self.seed, scene.name(), schedule)?;
            return Ok(OpenedRig {
                rig,
                description: format!("the simulator, scene {} seed {}", scene.name(), self.seed),
                sim: Some(sim),
            });
        };
        let limits = file.limits.as_ref().map(|l| MotionLimits {
            workspace: Workspace {
                min: Point3::new(l.min_um[0], l.min_um[1], l.min_um[2]),
                max: Point3::new(l.max_um[0], l.max_um[1], l.max_um[2]),
            },
            max_speed_um_per_s: l.max_speed_um_per_s,
        });
        let name = file.name.clone().unwrap_or_else(|| path.display().to_string());
        match (self.scene, self.sim_config) {
            (Some(scene), Some(config)) => {
                open_with_sim(&path, &file, scene, config, self.seed, schedule, limits, &name)
            }
            _ => {
                if !schedule.is_empty() {
                    bail!("--sim-fault and --sim-defocus-um need the simulator's camera (camera.kind = \"sim\"): {}", path.display());
                }
                open_real(&path, &file, limits, &name)
            }
        }
    }
}

/// An opened rig and what it is made of.
#[derive(Debug)]
pub struct OpenedRig {
    /// The rig.
    pub rig: AnyRig,
    /// One line saying what it is made of.
    pub description: String,
    /// The simulator behind it, if any.
    pub sim: Option<Simulator>,
}

/// The focus drive of a rig with the simulator's camera (its world's focal plane by default).
fn sim_focus(file: &RigFile, sim: &Simulator) -> Option<AnyFocus> {
    match file.focus.as_ref().map(|f| f.kind) {
        Some(FocusKind::Sim) | None => Some(AnyFocus::Sim(sim.focus())),
        Some(FocusKind::None) => None,
    }
}

#[allow(clippy::too_many_arguments)]
fn open_with_sim(
    path: &Path,
    file: &RigFile,
    scene: Scene,
    mut config: SimConfig,
    seed: u64,
    schedule: Vec<Scheduled>,
    limits: Option<MotionLimits>,
    name: &str,
) -> Result<OpenedRig> {
    let m = &file.manipulator;
    let where_ = format!(
        "{name}: simulated camera and specimen (scene {} seed {seed})",
        scene.name()
    );
    match m.kind {
        ManipulatorKind::Sim => {
            let (rig, sim) = sim_rig_with(config, seed, scene.name(), schedule, limits, |sim| SimDevices {
                camera: AnyCamera::Sim(sim.camera()),
                manipulator: AnyManipulator::Sim(sim.manipulator()),
                focus: sim_focus(file, sim),
                pace: None,
            })
            .with_context(|| format!("limits: {}", path.display()))?;
            Ok(OpenedRig {
                rig,
                description: format!("{where_}, simulated manipulator"),
                sim: Some(sim),
            })
        }
        ManipulatorKind::None => bail!(
            "camera.kind = \"sim\" needs a manipulator to move its tool (manipulator.kind = \"sim\" or a driver): {}",
            path.display()
        ),
        kind if m.is_fake() => {
            tether::make_follower(&mut config);
            let home = tether::sim_home_um(&config);
            let time = VirtualTime::new();
            let (fake, driver, offset) = tether::start_fake(kind, m.drive.unwrap_or(1), home, &time)?;
            let described = driver.describe();
            let fake = Arc::new(fake);
            let shared = SharedDriver::new(driver);
            let (mut rig, sim) = sim_rig_with(config, seed, scene.name(), Vec::new(), limits, |sim| SimDevices {
                camera: AnyCamera::Tethered(Box::new(TetheredCamera::on_fake(sim, fake.clone(), time.clone(), offset))),
                manipulator: AnyManipulator::Driver(shared),
                focus: sim_focus(file, sim),
                pace: Some(Box::new(FakePace { time: time.clone() })),
            })
            .with_context(|| format!("limits: {}", path.display()))?;
            if !schedule.is_empty() {
                rig.set_disturbance(Some(Box::new(FakeDisturbance {
                    fake,
                    focus: sim.focus(),
                    schedule,
                })));
            }
            Ok(OpenedRig {
                rig,
                description: format!("{where_}, {described} (the protocol fake, in process, on simulated time)"),
                sim: Some(sim),
            })
        }
        _ => {
            tether::make_follower(&mut config);
            if !schedule.is_empty() {
                bail!(
                    "--sim-fault and --sim-defocus-um need the simulator's manipulator or an in-process fake (fake = true): {}",
                    path.display()
                );
            }
            let mut driver = open_driver(path, file)?;
            let described = driver.describe();
            let at = driver
                .position()
                .with_context(|| format!("{}: reading the position at opening", driver.name()))?;
            // The device's position at opening is where the simulator's tool starts.
            let home = tether::sim_home_um(&config);
            let offset = Vector3::new(home[0] - at.x, home[1] - at.y, home[2] - at.z);
            let shared = SharedDriver::new(driver);
            let (rig, sim) = sim_rig_with(config, seed, scene.name(), Vec::new(), limits, |sim| SimDevices {
                camera: AnyCamera::Tethered(Box::new(TetheredCamera::on_driver(sim, shared.clone(), offset))),
                manipulator: AnyManipulator::Driver(shared.clone()),
                focus: sim_focus(file, sim),
                pace: Some(Box::new(RealTime)),
            })
            .with_context(|| format!("limits: {}", path.display()))?;
            Ok(OpenedRig {
                rig,
                description: format!("{where_}, {described} (wall-clock time)"),
                sim: Some(sim),
            })
        }
    }
}

/// Opens the driver a rig file names, on the wall clock (a device, or a fake in another
/// process).
pub fn open_driver(path: &Path, file: &RigFile) -> Result<DriverArm> {
    let m = &file.manipulator;
    let clock: Arc<dyn DriverClock> = Arc::new(DriverRealTime::new());
    match m.kind {
        ManipulatorKind::Sensapex => {
            let text = m.address.as_deref().unwrap_or_default();
            let address = file::sensapex_address(text)
                .with_context(|| format!("manipulator.address: {}", path.display()))?;
            let mut config = SensapexConfig::new(address, m.dev_id.unwrap_or(1));
            config.n_axes = m.n_axes;
            let driver = Sensapex::open(config, clock).with_context(|| {
                format!(
                    "no Sensapex unit {} answered at {address} (manipulator.address): {}",
                    m.dev_id.unwrap_or(1),
                    path.display()
                )
            })?;
            Ok(DriverArm::Sensapex(driver))
        }
        ManipulatorKind::Scientifica => {
            let port = m.port.as_deref().unwrap_or_default();
            let config = ScientificaConfig {
                version: m
                    .version
                    .map(|v| if v == 3 { CardVersion::V3 } else { CardVersion::V2 }),
                ..ScientificaConfig::default()
            };
            let first_baud = config.baud_rates.first().copied().unwrap_or(9600);
            let link = SerialTransport::open(port, ScientificaConfig::serial_settings(first_baud))
                .with_context(|| {
                    format!(
                        "cannot open the serial port {port} (manipulator.port): {}",
                        path.display()
                    )
                })?;
            let driver = Scientifica::open(link, config, clock)
                .with_context(|| format!("Scientifica on {port} (manipulator.port): {}", path.display()))?;
            Ok(DriverArm::Scientifica(driver))
        }
        ManipulatorKind::Sutter => {
            let port = m.port.as_deref().unwrap_or_default();
            let link = SerialTransport::open(port, SutterConfig::serial_settings()).with_context(|| {
                format!(
                    "cannot open the serial port {port} (manipulator.port): {}",
                    path.display()
                )
            })?;
            let config = SutterConfig {
                drive: m.drive.unwrap_or(1),
                ..SutterConfig::default()
            };
            let driver = Sutter::open(link, config, clock.clone())
                .with_context(|| format!("Sutter on {port} (manipulator.port): {}", path.display()))?;
            Ok(DriverArm::Sutter(slow::SlowSutter::new(driver, clock)))
        }
        ManipulatorKind::Sim | ManipulatorKind::None => {
            bail!(
                "manipulator.kind = {:?} is not a driver: {}",
                m.kind.name(),
                path.display()
            )
        }
    }
}

fn open_real(path: &Path, file: &RigFile, limits: Option<MotionLimits>, name: &str) -> Result<OpenedRig> {
    let c = &file.camera;
    let clock = Arc::new(RealClock::new());
    let pixel_size = file
        .pixel_size_um
        .map(|um_per_px| mm_core::PixelSize { um_per_px });
    let (camera, camera_text) = match c.kind {
        CameraKind::Replay => {
            let folder = c.path.clone().unwrap_or_default();
            let mut camera = ReplayCamera::open(&folder)
                .with_context(|| format!("camera.path: {}", path.display()))?
                .looping(c.looping.unwrap_or(false));
            if let Some(fps) = c.fps {
                camera = camera.with_fps(fps)?;
            }
            if let Some(p) = pixel_size {
                camera = camera.with_pixel_size(p);
            }
            (
                AnyCamera::Replay(camera),
                format!("frames replayed from {}", folder.display()),
            )
        }
        CameraKind::Folder => {
            let folder = c.path.clone().unwrap_or_default();
            let defaults = FolderConfig::default();
            let config = FolderConfig {
                settle: c.settle_ms.map_or(defaults.settle, Duration::from_millis),
                timeout: c
                    .timeout_s
                    .map_or(defaults.timeout, |s| Duration::from_micros((s * 1e6) as u64)),
                fps: c.fps.unwrap_or(defaults.fps),
                include_existing: c.include_existing.unwrap_or(defaults.include_existing),
                ..defaults
            };
            let mut camera = FolderCamera::open(&folder, config, clock.clone())
                .with_context(|| format!("camera.path: {}", path.display()))?;
            if let Some(p) = pixel_size {
                camera = camera.with_pixel_size(p);
            }
            (
                AnyCamera::Folder(camera),
                format!("frames followed as they are written into {}", folder.display()),
            )
        }
        CameraKind::Genicam => open_genicam(path, file)?,
        CameraKind::Sim => bail!("the simulator's camera is opened with the simulator"),
    };
    let (manipulator, arm_text) = match file.manipulator.kind {
        ManipulatorKind::None => (AnyManipulator::None(NoManipulator), "no manipulator".to_owned()),
        _ => {
            let driver = open_driver(path, file)?;
            let text = driver.describe();
            (AnyManipulator::Driver(SharedDriver::new(driver)), text)
        }
    };
    let has_manipulator = file.manipulator.kind != ManipulatorKind::None;
    let info = RigInfo {
        source: format!("rig {name}"),
        um_per_px: file.pixel_size_um,
        tool: match file.tool {
            Some(ToolName::Glass) => ToolKind::Glass,
            Some(ToolName::Steel) | None => ToolKind::Steel,
        },
        tool_elevation_deg: file.tool_elevation_deg,
        has_manipulator,
        depth_of_field_um: file.depth_of_field_um,
    };
    let rig = Rig::new(
        camera,
        manipulator,
        limits,
        None::<AnyFocus>,
        info,
        clock,
        Box::new(RealTime),
    )
    .with_context(|| format!("limits: {}", path.display()))?;
    Ok(OpenedRig {
        rig,
        description: format!("{name}: {camera_text}, {arm_text}"),
        sim: None,
    })
}

#[cfg(feature = "genicam")]
fn open_genicam(path: &Path, file: &RigFile) -> Result<(AnyCamera, String)> {
    use mm_drivers::genicam::{GenicamCamera, GenicamConfig};
    let c = &file.camera;
    let config = GenicamConfig {
        address: c.address.clone(),
        pixel_format: c.pixel_format.clone(),
        exposure_us: c.exposure_us,
        gain_db: c.gain_db,
        roi: c.roi,
        fps: c.fps,
        timeout: c.timeout_s.map_or(Duration::from_secs(2), |s| {
            Duration::from_micros((s * 1e6) as u64)
        }),
        um_per_px: file.pixel_size_um,
    };
    let camera = GenicamCamera::open(config, Arc::new(RealClock::new()))
        .with_context(|| format!("camera (GenICam): {}", path.display()))?;
    let text = camera.describe();
    Ok((AnyCamera::Genicam(Box::new(camera)), text))
}

#[cfg(not(feature = "genicam"))]
fn open_genicam(path: &Path, _file: &RigFile) -> Result<(AnyCamera, String)> {
    bail!(
        "camera.kind = \"genicam\" needs a micromanip built with GenICam support \
         (cargo build --release --features genicam, with Aravis 0.8 installed): {}",
        path.display()
    )
}
