//! `deform`: embryo deformation during microinjection (Karimirad et al.): per frame the
//! pipette, the membrane contour and the dimple angle α; then the regression of ln α on d and
//! d² (eq. 2) and with the embryo radius r (eq. 3), as the paper's Table 2.
//!
//! A run measures one embryo: the camera's frames, each at a known pipette displacement. The
//! radius r of eq. 3 is measured: the equivalent radius `√(A/π)` of the contour found at the
//! smallest displacement, µm. With ground truth (the simulator's embryo scene) each frame is
//! compared with the true angle and membrane (evaluation only).

use mm_core::{Frame, ImageView};
use mm_deform::contour::mean_distance_to_polygon;
use mm_deform::dimple::DimpleModel;
use mm_deform::regress::{fit_eq2, fit_eq3, Regression};
use mm_deform::{DeformTracker, FrameResult, TrackerConfig};
use mm_rig::{Camera, Focus, Manipulator};
use serde::{Deserialize, Serialize};

use crate::config::{positive, ConfigError};
use crate::event::{Ending, Phase, ProgressUnit};
use crate::run::{Abort, Run};

/// Embryo radii searched, µm (zebrafish, with chorion).
const RADIUS_RANGE_UM: [f64; 2] = [180.0, 480.0];
/// The paper's quadratic fits the membrane this far from each edge, px: its best window on the
/// simulator (`mm-deform/tests/accuracy_on_sim.rs`).
const QUADRATIC_FIT_LENGTH_PX: f64 = 25.0;
/// Frames between progress events.
const PROGRESS_EVERY: usize = 20;

/// The curve fitted to the membrane at each pipette edge for the dimple angle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DimpleFit {
    /// A circle over 4–50 px.
    Circle,
    /// The paper's quadratic over 4–25 px.
    Quadratic,
}

/// `deform`'s configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DeformConfig {
    /// Outer diameter of the injection pipette, µm (100).
    pub pipette_outer_diameter_um: f64,
    /// The dimple fit (circle).
    pub dimple_fit: DimpleFit,
    /// Keep every this many frames (and the last) for overlays (10).
    pub overlay_every: u32,
}

impl Default for DeformConfig {
    fn default() -> Self {
        Self {
            pipette_outer_diameter_um: 100.0,
            dimple_fit: DimpleFit::Circle,
            overlay_every: 10,
        }
    }
}

impl DeformConfig {
    /// The tracker's configuration at `um_per_px`, checked.
    pub fn tracker(&self, um_per_px: f64) -> Result<TrackerConfig, ConfigError> {
        positive("pipette_outer_diameter_um", self.pipette_outer_diameter_um)?;
        if self.overlay_every == 0 {
            return Err(ConfigError::new("overlay_every", "must be at least 1"));
        }
        let mut tracker =
            TrackerConfig::for_optics(um_per_px, self.pipette_outer_diameter_um, RADIUS_RANGE_UM);
        if self.dimple_fit == DimpleFit::Quadratic {
            tracker.dimple.model = DimpleModel::Quadratic;
            tracker.dimple.fit_length_px = QUADRATIC_FIT_LENGTH_PX;
        }
        tracker
            .validate()
            .map_err(|e| ConfigError::new("deformation tracker", e.to_string()))?;
        Ok(tracker)
    }
}

/// One processed frame.
#[derive(Clone, Debug)]
pub struct DeformRow {
    /// Which embryo (run) it belongs to.
    pub embryo: u32,
    /// Its place in the run, from 0.
    pub frame: usize,
    /// What the tracker found.
    pub result: FrameResult,
    /// The true angle (ground truth), degrees.
    pub true_alpha: Option<f64>,
    /// The contour's mean distance to the true membrane (ground truth), px.
    pub contour_error_px: Option<f64>,
}

/// What a frame's result says, in a word.
pub fn status(result: &FrameResult) -> &'static str {
    if result.contour_px.is_empty() {
        "lost"
    } else if !result.failures.is_empty() {
        "partial"
    } else if result.dimple.is_some() {
        "measured"
    } else {
        "no_contact"
    }
}

/// One embryo's run.
#[derive(Debug)]
pub struct DeformRun {
    /// Every frame.
    pub rows: Vec<DeformRow>,
    /// The embryo's radius from its earliest contour, µm.
    pub radius_um: Option<f64>,
    /// Frames kept for overlays: (index, frame).
    pub overlays: Vec<(usize, Frame)>,
    /// How the run ended.
    pub ending: Ending,
}

/// Measures one embryo: a frame per displacement in `displacements_um` from the rig's camera.
pub fn run_deform<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &DeformConfig,
    embryo: u32,
    displacements_um: &[f64],
) -> Result<DeformRun, ConfigError> {
    let Some(um_per_px) = run.rig().info().um_per_px else {
        return Err(ConfigError::new(
            "um_per_px",
            "the deformation tracker needs the pixel size",
        ));
    };
    let tracker_config = config.tracker(um_per_px)?;
    let mut out = DeformRun {
        rows: Vec::new(),
        radius_um: None,
        overlays: Vec::new(),
        ending: Ending::Completed,
    };
    let result = body(
        run,
        config,
        tracker_config,
        um_per_px,
        embryo,
        displacements_um,
        &mut out,
    );
    out.ending = run.finish(result);
    Ok(out)
}

fn body<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &DeformConfig,
    tracker_config: TrackerConfig,
    um_per_px: f64,
    embryo: u32,
    displacements_um: &[f64],
    out: &mut DeformRun,
) -> Result<(), Abort> {
    run.set_phase(Phase::Measure);
    let mut tracker = DeformTracker::new(tracker_config)?;
    let mut luma = Vec::new();
    let mut radius: Option<(f64, f64)> = None; // (d, r µm) of the earliest contour
    let total = displacements_um.len();
    for (index, &d) in displacements_um.iter().enumerate() {
        run.grab()?;
        let truth = run.evaluator().and_then(|e| e.dimple(run.frame.info.index));
        run.frame.luma8_into(&mut luma);
        let view = ImageView::from_slice(&luma, run.frame.width(), run.frame.height(), 1)?;
        let result = tracker.process(view, d);
        if !result.contour_px.is_empty() && radius.is_none_or(|(d0, _)| d < d0) {
            radius = Some((d, um_per_px * (result.area_px / std::f64::consts::PI).sqrt()));
        }
        let (true_alpha, contour_error_px) = match &truth {
            Some(t) => (
                t.alpha_deg,
                (!result.contour_px.is_empty())
                    .then(|| mean_distance_to_polygon(&result.contour_px, &t.contour_px)),
            ),
            None => (None, None),
        };
        if index % config.overlay_every as usize == 0 || index + 1 == total {
            out.overlays.push((index, run.frame.clone()));
        }
        if index % PROGRESS_EVERY == 0 {
            run.progress(index as u64, total as u64, ProgressUnit::Frames);
        }
        out.rows.push(DeformRow {
            embryo,
            frame: index,
            result,
            true_alpha,
            contour_error_px,
        });
    }
    out.radius_um = radius.map(|r| r.1);
    Ok(())
}

/// Regressions over every measured frame in contact (d ≥ 0) of every embryo: eq. 2 always,
/// eq. 3 (with the embryo's measured radius) when there is more than one embryo and every
/// one has a radius.
pub fn regressions(rows: &[DeformRow], radii_um: &[Option<f64>]) -> (Option<Regression>, Option<Regression>) {
    let measured: Vec<&DeformRow> = rows
        .iter()
        .filter(|r| r.result.d_um >= 0.0 && r.result.alpha_deg().is_some())
        .collect();
    let d: Vec<f64> = measured.iter().map(|r| r.result.d_um).collect();
    let alpha: Vec<f64> = measured.iter().filter_map(|r| r.result.alpha_deg()).collect();
    let eq2 = fit_eq2(&d, &alpha).ok();
    let r_per_row: Option<Vec<f64>> = measured
        .iter()
        .map(|r| radii_um.get(r.embryo as usize).copied().flatten())
        .collect();
    let eq3 = match (&r_per_row, radii_um.len() > 1) {
        (Some(r), true) => fit_eq3(&d, r, &alpha).ok(),
        _ => None,
    };
    (eq2, eq3)
}
