//! Saving and restoring a simulation mid-run.
//!
//! The state holds only what evolves (time, mechanics, noise generators, grooves); the scene
//! itself is rebuilt from the config and seed, which is deterministic. A restored simulator
//! continues byte for byte as the original would have.

use serde::{Deserialize, Serialize};

use crate::cutting::Stroke;
use crate::motion::MotionState;
use crate::sensor::NoiseLanes;

/// Version of the saved-state layout.
pub const STATE_FORMAT: u32 = 1;

/// A snapshot of a running simulation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    /// Layout version ([`STATE_FORMAT`]).
    pub format: u32,
    /// The seed the scene was built from.
    pub seed: u64,
    /// Simulated time, ns.
    pub time_ns: u64,
    /// Index of the next frame.
    pub frame_index: u64,
    /// Focal plane height, µm.
    pub focal_z_um: f64,
    /// Manipulator mechanics.
    pub motion: MotionState,
    /// Camera noise generators.
    pub noise: NoiseLanes,
    /// Every groove stroke so far.
    pub strokes: Vec<Stroke>,
    /// End of the last stroke while cutting.
    pub last_stroke_px: Option<(f64, f64)>,
}
