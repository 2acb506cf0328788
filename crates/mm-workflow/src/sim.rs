//! The simulator adapter: the only module of this crate that names the simulator's types.
//!
//! It builds a [`Rig`] from a [`Simulator`] (its camera, manipulator and focus drive), plugs in
//! the ground truth as an [`Evaluator`] for the reports, lets simulated time pass while the run
//! waits ([`Pace`]), and turns scheduled faults and bumps into a [`Disturbance`] for the safety
//! tests. A workflow run on this rig is the same code as on a real one.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use mm_core::{Frame, LabelImage, PixelFormat};
use mm_rig::{Camera, CameraFormat, Focus, Manipulator, MotionLimits, RigError, RigErrorKind};
use mm_sim::embryo::{EmbryoConfig, EmbryoScene};
use mm_sim::{GroundTruth, Outcome, SimCamera, SimConfig, SimError, SimFocus, SimManipulator, Simulator};
use serde::{Deserialize, Serialize};

use crate::event::Phase;
use crate::follow::ToolKind;
use crate::hooks::{CellOutcome, DimpleTruth, Disturbance, Evaluator, Pace, TrueTip};
use crate::rig::{LimitsError, NoFocus, NoManipulator, Rig, RigInfo};

/// A rig made of the simulator's devices.
pub type SimRig = Rig<SimCamera, SimManipulator, SimFocus>;

/// The ground truth of a simulated run.
#[derive(Debug)]
struct SimEvaluator {
    truth: GroundTruth,
    source: String,
    specimen_top_um: f64,
    width: u32,
    height: u32,
}

impl Evaluator for SimEvaluator {
    fn source(&self) -> String {
        self.source.clone()
    }

    fn tip(&self, _frame_index: u64) -> Option<TrueTip> {
        self.truth.last_frame_tip().map(|t| TrueTip {
            image_px: t.tip_px,
            robot_um: Some(t.tip_robot_um),
            focus_offset_um: Some(t.focus_offset_um),
            above_specimen_um: Some(t.tip_stage_um.z - self.specimen_top_um),
            in_view: t.in_view,
        })
    }

    fn labels(&self) -> Option<LabelImage> {
        LabelImage::from_vec(self.width, self.height, self.truth.labels()).ok()
    }

    fn cell_outcome(&self, id: u32) -> Option<CellOutcome> {
        self.truth
            .cell_cuts()
            .iter()
            .find(|c| c.id == id)
            .map(|c| match c.outcome() {
                Outcome::Intact => CellOutcome::Intact,
                Outcome::Damaged => CellOutcome::Damaged,
                Outcome::NotFreed => CellOutcome::NotFreed,
            })
    }

    fn groove_coverage(&self) -> Option<Vec<f32>> {
        Some(self.truth.groove_coverage())
    }
}

/// Simulated time passes only through the simulator.
#[derive(Debug)]
struct SimPace {
    sim: Simulator,
}

impl Pace for SimPace {
    fn wait(&mut self, duration: Duration) {
        self.sim.advance(duration);
    }

    fn is_simulated(&self) -> bool {
        true
    }
}

/// What a scheduled disturbance does.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimAction {
    /// The manipulator fails from then on with this kind of fault (a limit switch latches a
    /// fault the status reports; a timeout or disconnection makes every call fail).
    Fault(RigErrorKind),
    /// The focal plane moves by this much, µm (a bumped focus knob).
    Defocus(f64),
}

/// A disturbance at a frame of a phase.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scheduled {
    /// The phase.
    pub phase: Phase,
    /// Frames grabbed in that phase before it (over every visit of the phase), from 0.
    pub frame: u64,
    /// What happens.
    pub action: SimAction,
}

struct SimDisturbance {
    truth: GroundTruth,
    focus: SimFocus,
    schedule: Vec<Scheduled>,
}

impl Disturbance for SimDisturbance {
    fn before_frame(&mut self, phase: Phase, frames_in_phase: u64) {
        for s in self
            .schedule
            .iter()
            .filter(|s| s.phase == phase && s.frame == frames_in_phase)
        {
            match s.action {
                SimAction::Fault(kind) => self.truth.inject_manipulator_fault(kind),
                SimAction::Defocus(dz) => {
                    // Outside the drive's range the bump is lost; the simulator says nothing.
                    if let Ok(z) = self.focus.z_um() {
                        let _ = self.focus.move_z_to(z + dz);
                    }
                }
            }
        }
    }
}

/// Builds the simulator for `config` and `seed` (`scene` names it in reports), and a rig of
/// its devices with the simulator's ground truth plugged in (evaluation only) and
/// `schedule`'s disturbances.
pub fn sim_rig(
    config: SimConfig,
    seed: u64,
    scene: &str,
    schedule: Vec<Scheduled>,
) -> Result<(SimRig, Simulator), SimRigError> {
    sim_rig_as(config, seed, scene, schedule)
}

/// As [`sim_rig`], with the simulator's devices converted into the caller's device types
/// (`From`), so a program that chooses its devices at start-up from a closed enum runs the
/// simulator through the same `Rig<C, M, F>` type as a real rig.
pub fn sim_rig_as<C, M, F>(
    config: SimConfig,
    seed: u64,
    scene: &str,
    schedule: Vec<Scheduled>,
) -> Result<(Rig<C, M, F>, Simulator), SimRigError>
where
    C: Camera + From<SimCamera>,
    M: Manipulator + From<SimManipulator>,
    F: Focus + From<SimFocus>,
{
    sim_rig_with(config, seed, scene, schedule, None, |sim| SimDevices {
        camera: C::from(sim.camera()),
        manipulator: M::from(sim.manipulator()),
        focus: Some(F::from(sim.focus())),
        pace: None,
    })
}

/// The devices of a rig built around a simulator by [`sim_rig_with`].
pub struct SimDevices<C, M, F> {
    /// The camera (the simulator's, or one that renders its world).
    pub camera: C,
    /// The manipulator (the simulator's, or a driver whose position the world follows).
    pub manipulator: M,
    /// The focus drive.
    pub focus: Option<F>,
    /// How time passes while the run waits without frames; `None`: the simulator's time.
    pub pace: Option<Box<dyn Pace>>,
}

impl<C, M, F> std::fmt::Debug for SimDevices<C, M, F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimDevices")
            .field("focus", &self.focus.is_some())
            .field("pace", &self.pace.is_some())
            .finish_non_exhaustive()
    }
}

/// The general form of [`sim_rig_as`]: builds the simulator, lets `devices` make the rig's
/// devices from it, and plugs in the simulator's ground truth (evaluation only),
/// `schedule`'s disturbances and `limits` (the soft workspace and speed; `None`: the
/// manipulator's own).
pub fn sim_rig_with<C: Camera, M: Manipulator, F: Focus>(
    config: SimConfig,
    seed: u64,
    scene: &str,
    schedule: Vec<Scheduled>,
    limits: Option<MotionLimits>,
    devices: impl FnOnce(&Simulator) -> SimDevices<C, M, F>,
) -> Result<(Rig<C, M, F>, Simulator), SimRigError> {
    let specimen_top_um = config.specimen.thickness_um;
    let (width, height) = (config.camera.width_px, config.camera.height_px);
    let tool = match config.needle.kind {
        mm_sim::config::NeedleKind::Glass => ToolKind::Glass,
        mm_sim::config::NeedleKind::Steel => ToolKind::Steel,
    };
    let elevation = config.needle.elevation_deg;
    let depth_of_field_um = config.depth_of_field_um();
    let sim = Simulator::new(config, seed)?;
    let source = format!("simulator scene {scene} seed {seed}");
    let info = RigInfo {
        source: source.clone(),
        um_per_px: Some(sim.um_per_px()),
        tool,
        tool_elevation_deg: Some(elevation),
        has_manipulator: true,
        depth_of_field_um: Some(depth_of_field_um),
    };
    let evaluator = SimEvaluator {
        truth: sim.ground_truth(),
        source,
        specimen_top_um,
        width,
        height,
    };
    let parts = devices(&sim);
    let pace = parts
        .pace
        .unwrap_or_else(|| Box::new(SimPace { sim: sim.clone() }));
    let mut rig = Rig::new(
        parts.camera,
        parts.manipulator,
        limits,
        parts.focus,
        info,
        Arc::new(sim.clock()),
        pace,
    )?
    .with_evaluator(Box::new(evaluator));
    if !schedule.is_empty() {
        rig = rig.with_disturbance(Box::new(SimDisturbance {
            truth: sim.ground_truth(),
            focus: sim.focus(),
            schedule,
        }));
    }
    Ok((rig, sim))
}

/// The simulated rig could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimRigError {
    /// The simulator refused its configuration.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The guard refused the limits.
    #[error(transparent)]
    Limits(#[from] LimitsError),
    /// The embryo scene refused its configuration.
    #[error(transparent)]
    Embryo(mm_sim::ConfigError),
}

/// The embryo-injection scene as a camera: grab `k` renders the embryo with the pipette at
/// `displacements_um[k]`; the truth of the last frame is kept for [`embryo_rig`]'s evaluator.
pub struct EmbryoCamera {
    scene: EmbryoScene,
    displacements_um: Vec<f64>,
    next: usize,
    truth: Arc<Mutex<Option<(u64, DimpleTruth)>>>,
    width: u32,
    height: u32,
}

impl std::fmt::Debug for EmbryoCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EmbryoCamera")
            .field("seed", &self.scene.seed())
            .field("next", &self.next)
            .field("frames", &self.displacements_um.len())
            .finish()
    }
}

impl Camera for EmbryoCamera {
    type Error = RigError;

    fn format(&self) -> CameraFormat {
        CameraFormat {
            width: self.width,
            height: self.height,
            pixel_format: PixelFormat::Gray8,
            bit_depth: 8,
            fps: EMBRYO_FPS,
        }
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), RigError> {
        let Some(&d) = self.displacements_um.get(self.next) else {
            return Err(RigError::EndOfStream {
                frames: self.displacements_um.len() as u64,
                path: std::path::PathBuf::from(format!("embryo scene seed {}", self.scene.seed())),
            });
        };
        let truth = self.scene.render(d, frame);
        frame.info.index = self.next as u64;
        *self.truth.lock().unwrap_or_else(|p| p.into_inner()) = Some((
            self.next as u64,
            DimpleTruth {
                alpha_deg: truth.alpha_deg,
                contour_px: truth.contour_px,
            },
        ));
        self.next += 1;
        Ok(())
    }
}

/// Frame rate the embryo scene is replayed at (frames are rendered per displacement, not in
/// time).
const EMBRYO_FPS: f64 = 30.0;

struct EmbryoEvaluator {
    source: String,
    truth: Arc<Mutex<Option<(u64, DimpleTruth)>>>,
}

impl Evaluator for EmbryoEvaluator {
    fn source(&self) -> String {
        self.source.clone()
    }

    fn tip(&self, _frame_index: u64) -> Option<TrueTip> {
        None
    }

    fn dimple(&self, frame_index: u64) -> Option<DimpleTruth> {
        self.truth
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .as_ref()
            .filter(|(frame, _)| *frame == frame_index)
            .map(|(_, t)| t.clone())
    }
}

/// A rig of one simulated embryo (`seed`) under injection: its camera renders a frame per
/// displacement; no manipulator moves (the displacements are the scene's).
pub fn embryo_rig(
    config: EmbryoConfig,
    seed: u64,
    displacements_um: Vec<f64>,
) -> Result<(Rig<EmbryoCamera, NoManipulator, NoFocus>, EmbryoTruthSummary), SimRigError> {
    let scene = EmbryoScene::new(config.clone(), seed).map_err(SimRigError::Embryo)?;
    let summary = EmbryoTruthSummary {
        seed,
        law: scene.law(),
        radius_um: scene.radius_um(),
    };
    let truth = Arc::new(Mutex::new(None));
    let source = format!("simulator scene embryo seed {seed}");
    let camera = EmbryoCamera {
        scene,
        displacements_um,
        next: 0,
        truth: truth.clone(),
        width: config.camera.width_px,
        height: config.camera.height_px,
    };
    let info = RigInfo {
        source: source.clone(),
        um_per_px: Some(config.um_per_px()),
        tool: ToolKind::Glass,
        tool_elevation_deg: None,
        has_manipulator: false,
        depth_of_field_um: None,
    };
    let rig = Rig::new(
        camera,
        NoManipulator,
        None,
        None,
        info,
        Arc::new(mm_core::SimClock::new()),
        Box::new(crate::hooks::RealTime),
    )?
    .with_evaluator(Box::new(EmbryoEvaluator { source, truth }));
    Ok((rig, summary))
}

/// A simulated embryo's true law and radius (evaluation only).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmbryoTruthSummary {
    /// Its seed.
    pub seed: u64,
    /// Its dimple-angle law (eq. 2's coefficients).
    pub law: mm_sim::embryo::AlphaLaw,
    /// Its radius, µm.
    pub radius_um: f64,
}
