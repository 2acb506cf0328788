//! The evaluation API: ground truth that only evaluation code may read.
//!
//! Algorithm crates (`mm-vision`, `mm-calib`, `mm-plan`, `mm-control`) depend on `mm-core`
//! alone and cannot reach this; workflows hand it to their evaluation step, never to the
//! algorithm under test.

use std::sync::{Arc, Mutex, MutexGuard};

use mm_core::{Affine3, Point2, Point3, Px, Um};
use mm_rig::RigErrorKind;

use crate::cutting::CellCut;
use crate::specimen::{CellTruth, Matter};
use crate::world::{Stage, TipTruth, World};

/// A handle on the simulator's ground truth.
#[derive(Debug, Clone)]
pub struct GroundTruth {
    world: Arc<Mutex<World>>,
}

impl GroundTruth {
    pub(crate) fn new(world: Arc<Mutex<World>>) -> Self {
        Self { world }
    }

    fn lock(&self) -> MutexGuard<'_, World> {
        self.world.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// The tip at the last grabbed frame's mid-exposure (None before the first frame).
    pub fn last_frame_tip(&self) -> Option<TipTruth> {
        self.lock().last_truth
    }

    /// The true map from robot coordinates to the stage frame (rotation, per-axis scale, tilt,
    /// offset), drawn per seed.
    pub fn stage_from_robot(&self) -> Affine3<Stage, Um> {
        self.lock().stage_from_robot
    }

    /// Where a robot-frame point appears in the image.
    pub fn image_from_robot(&self, p: Point3<Um>) -> Point2<Px> {
        self.lock().image_from_robot(p)
    }

    /// Where the tool really is now, robot frame (backlash and vibration included).
    pub fn tip_robot_now(&self) -> Point3<Um> {
        self.lock().mech.true_position()
    }

    /// Micrometres per pixel.
    pub fn um_per_px(&self) -> f64 {
        self.lock().optics.um_per_px
    }

    /// Depth of field of the objective, µm.
    pub fn depth_of_field_um(&self) -> f64 {
        self.lock().optics.depth_of_field_um
    }

    /// Height of the focal plane above the slide, µm.
    pub fn focal_plane_z_um(&self) -> f64 {
        self.lock().focal_z_um
    }

    /// True cell labels (0 = no cell), row-major at camera resolution.
    pub fn labels(&self) -> Vec<u32> {
        self.lock().specimen.labels.clone()
    }

    /// True cells, in id order.
    pub fn cells(&self) -> Vec<CellTruth> {
        self.lock().specimen.cells.clone()
    }

    /// What each pixel holds (cell, red blood cell, other tissue, fold, clear), row-major at
    /// camera resolution; empty for specimens other than tissue sections.
    pub fn matter(&self) -> Vec<Matter> {
        self.lock().specimen.matter.clone()
    }

    /// Groove coverage per pixel in `[0, 1]`.
    pub fn groove_coverage(&self) -> Vec<f32> {
        self.lock().grooves.coverage().to_vec()
    }

    /// What the cuts so far did to every cell.
    pub fn cell_cuts(&self) -> Vec<CellCut> {
        let w = self.lock();
        let tolerance_px = w.config.cutting.damage_tolerance_um / w.optics.um_per_px;
        w.grooves
            .evaluate(&w.specimen.labels, w.specimen.cells.len(), tolerance_px)
    }

    /// Makes the manipulator fail from now on (fault-injection tests).
    pub fn inject_manipulator_fault(&self, kind: RigErrorKind) {
        self.lock().mech.inject_fault(kind);
    }
}
