//! # mm-sim: the simulated bright-field microscope rig
//!
//! ## Overview
//! An inverted bright-field microscope with a camera and a 3-axis micromanipulator holding a
//! tapered microneedle (or a glass pipette), over a specimen: an H&E paraffin tissue section
//! (epithelium, stroma or loose tissue; stain strength and balance, thickness, folds and tears
//! configurable: [`specimen::tissue`]), a cluttered dish, or clear medium. It implements the `mm-rig` traits, so every workflow runs on
//! it without hardware, and it keeps the ground truth (true tip, true transform, true cell
//! masks and what lies between them, true focus) behind an evaluation API ([`GroundTruth`]) that algorithm crates cannot
//! reach. It models what makes the real problem hard:
//! - optics: µm per pixel from magnification and pixel pitch; defocus blur growing with the
//!   distance from the focal plane, per point along the tilted needle; a glass pipette that is
//!   a phase object, faint in focus ([`needle`], [`optics`]);
//! - camera: shot and read noise, black level, vignetting, 8- or 12-bit, a Bayer mosaic for
//!   colour ([`sensor`], [`bayer`]);
//! - manipulator: latency, speed and acceleration limits, step resolution, backlash, vibration,
//!   and an unknown rotation/scale/tilt against the camera drawn per seed ([`motion`]);
//! - cutting: grooves that free a cell only when they close around it ([`cutting`]).
//!
//! Every run is deterministic for a seed and config, and can be saved and restored mid-run.
//!
//! ## Entry points
//! - [`SimConfig::for_scene`] / [`SimConfig::load`]: the scene defaults, or a TOML file over them.
//! - [`Simulator::new`]: builds the scene; [`Simulator::camera`], [`Simulator::manipulator`],
//!   [`Simulator::focus`] hand out devices; [`Simulator::ground_truth`] the evaluation API.
//! - [`Simulator::save_state`] / [`Simulator::restore`]: continue a run later, identically.
//! - [`motions::MotionScript`]: scripted motions for recordings.
//! - [`embryo::EmbryoScene`]: zebrafish embryo microinjection frames at a pipette displacement,
//!   with the true membrane contour and dimple angle ([`embryo::measure_alpha_deg`]).
//!
//! ## Conventions
//! Image frame in pixels (x right, y down, origin at the top-left pixel's centre); robot frame
//! in µm along the manipulator's axes; the stage frame ([`Stage`]) in µm, image-aligned, z up
//! from the slide. Ground truth tip positions are the needle's apex.
//!
//! ## Example
//! ```
//! use mm_core::{Frame, PixelFormat};
//! use mm_rig::{Camera, Manipulator};
//! use mm_sim::{Scene, SimConfig, Simulator};
//!
//! let mut config = SimConfig::for_scene(Scene::Dfts);
//! config.camera.width_px = 320;
//! config.camera.height_px = 256;
//! let sim = Simulator::new(config, 7).unwrap();
//! let mut camera = sim.camera();
//! let mut arm = sim.manipulator();
//! let start = arm.position().unwrap();
//! arm.move_by(mm_core::Vector3::new(50.0, 0.0, 0.0), 500.0).unwrap();
//! let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
//! for _ in 0..30 {
//!     camera.grab(&mut frame).unwrap();
//! }
//! let truth = sim.ground_truth().last_frame_tip().unwrap();
//! assert!(truth.in_view);
//! assert!((arm.position().unwrap().x - start.x - 50.0).abs() < 1.25);
//! ```
#![deny(missing_docs)]

pub mod bayer;
pub mod config;
pub mod cutting;
pub mod embryo;
pub mod eval;
pub mod motion;
/// Scripted motions (they live in `mm-rig`, which every rig shares).
pub use mm_rig::script as motions;
pub mod needle;
pub mod optics;
pub mod rig;
pub mod rng;
pub mod sensor;
pub mod specimen;
pub mod state;
mod world;

pub use config::{ConfigError, Scene, SimConfig};
pub use cutting::{CellCut, Outcome};
pub use eval::GroundTruth;
pub use rig::{SimCamera, SimError, SimFocus, SimManipulator, Simulator};
pub use state::SimState;
pub use world::{Stage, TipTruth};
