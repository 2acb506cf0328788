//! # mm-control: controllers
//!
//! ## Overview
//! Controllers that turn measurements into moves, without touching a device: the DFTS
//! workflow's self-focusing (§III-C) and score-based depth compensation (§III-D); to come, MPC
//! path following. Each is *ask/tell*: the caller measures (a focus score of the ROI around the
//! tip, the tracker's NCC score), tells it, and gets the next move back, so the same code runs
//! on the simulator, on a replayed z-stack and on hardware. Depends on `mm-core` only; the
//! binary connects the controllers to `mm-vision`'s focus measures and to the rig.
//!
//! ## Entry points
//! - [`BracketFitSearch`]: self-focus in few moves — coarse bracket, log-parabola fit, fine
//!   fit; for a glass pipette ([`ToolOptics::Phase`]) the dip between the two halo peaks.
//!   [`BracketFitParams::for_depth_of_field`] scales it to the objective.
//! - [`DftsSearch`]: the DFTS Table I variance-maximising search, as published (the baseline).
//! - [`FocusSearch`]: the protocol both follow — [`FocusSearch::tell`] a score, get a
//!   [`FocusStep`] (`MoveTo` an absolute z, or `Done`); [`MotionCost`] counts moves and travel
//!   and prices them at an actuation speed.
//! - [`choose_plane`]: the in-focus plane of a z-stack from its planes' scores (peak, or dip for
//!   glass); [`curve::find_dip`], [`curve::parabola_vertex`]: the curve analysis underneath.
//! - [`DepthCompensator`]: while the tip moves in the plane, nudges z to keep the tracked
//!   template's NCC score at its maximum.
//! - [`Mpc`]: eq. 14 path following — [`Mpc::step`] from the measured tip and the next N
//!   reference points to the velocity to apply ([`MpcParams`], [`PServo`] the baseline,
//!   [`sample_closed_path`] the reference from a closed path).
//!
//! ## Conventions
//! Heights are µm along the axis the caller moves the tool on (the robot's z, up positive, away
//! from the slide). Searches answer with *absolute* targets in that frame (move to `z_um`,
//! clamped to the search range); the depth compensator answers with *relative* nudges
//! (add `dz` µm to the z being commanded, + raises the tool). Scores are whatever the measure
//! returns: larger is sharper for an opaque tool; only their order and ratios matter, except
//! DFTS's `tol` and the compensator's `deadband`, which are in score units.
//!
//! ## Example
//! ```
//! use mm_control::{BracketFitParams, BracketFitSearch, FocusSearch, FocusStep, ToolOptics};
//!
//! // A focus curve peaking 375 µm below the start, as on the DFTS 5x rig (DOF 67 µm).
//! let focus_z_um = 12_125.0;
//! let score = |z: f64| 20.0 + 1000.0 / (1.0 + ((z - focus_z_um) / 60.0).powi(2));
//! let start_z_um = 12_500.0;
//! let params =
//!     BracketFitParams::for_depth_of_field(67.0, start_z_um - 800.0, start_z_um + 800.0, ToolOptics::Opaque)
//!         .unwrap();
//! let mut search = BracketFitSearch::new(params, start_z_um).unwrap();
//! let mut z = start_z_um;
//! let outcome = loop {
//!     // On a rig: move to z, let it settle, grab a frame, score the ROI around the tip.
//!     match search.tell(score(z)).unwrap() {
//!         FocusStep::MoveTo { z_um } => z = z_um,
//!         FocusStep::Done(outcome) => break outcome,
//!     }
//! };
//! assert!((outcome.z_um - focus_z_um).abs() < 67.0 / 2.0);
//! assert!(outcome.cost.moves <= 8);
//! let secs = outcome.cost.time_secs(125.0, 0.0).unwrap(); // at the paper's 125 µm/s
//! assert!(secs < 10.0);
//! ```
#![deny(missing_docs)]

pub mod bracket;
pub mod curve;
pub mod depth;
pub mod dfts;
pub mod error;
pub mod mpc;
pub mod search;

pub use bracket::{BracketFitParams, BracketFitSearch, Direction};
pub use curve::{choose_plane, CurveShape, PlaneChoice, ToolOptics};
pub use depth::{DepthCompensationParams, DepthCompensator, DepthMethod, DepthState};
pub use dfts::{DftsLoop, DftsParams, DftsSearch};
pub use error::ControlError;
pub use mpc::{sample_closed_path, ClosedReference, Mpc, MpcParams, MpcStep, PServo, ReferenceParams};
pub use search::{
    FocusOutcome, FocusSample, FocusSearch, FocusStep, MotionCost, StopReason, MIN_PEAK_PROMINENCE,
};
