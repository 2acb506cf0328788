//! Tears and the section edge: which pixels keep tissue, and which cells are lost with a torn-off
//! part.
//!
//! Elongated low-frequency noise along a random direction, plus sometimes a section edge (a
//! ramp), is thresholded at the quantile that leaves the requested `tissue_coverage`.

use super::layout::NO_CELL;
use super::TissueParams;
use crate::rng::SimRng;
use crate::specimen::noise::{CoarseField, Fbm, Tile};

/// A cell keeping less than this fraction of its in-view area after tearing is lost with the
/// torn-off part.
const MIN_TORN_FRACTION: f64 = 0.5;
/// Perturbation of the tear threshold by fine mottle, making torn edges ragged.
const TEAR_RAGGEDNESS: f32 = 0.004;
/// Scale of tears and section edges.
const TEAR_SCALE_UM: f64 = 70.0;
/// Tears are this many times longer than wide.
const TEAR_ELONGATION: f64 = 3.0;

/// The tear field of a scene and the level below which the section is torn.
pub(super) struct Tears {
    field: CoarseField,
    threshold: f32,
}

/// Where the section is intact.
pub(super) struct Section {
    /// Per pixel, 1 = tissue, 0 = bare (torn or beyond the section edge).
    pub(super) present: Vec<f32>,
    /// Per cell, whether it was lost with a torn-off part.
    pub(super) lost: Vec<bool>,
}

impl Tears {
    /// Tears over a `width × height` image at `um_per_px`; the noise does not repeat over
    /// `extent_px`.
    pub(super) fn random(
        p: &TissueParams,
        width: usize,
        height: usize,
        um_per_px: f64,
        extent_px: f64,
        rng: &mut SimRng,
    ) -> Self {
        let px = |um: f64| um / um_per_px;
        let (w, h) = (width as f64, height as f64);
        let tear_noise = Fbm::new(rng, extent_px * TEAR_ELONGATION, px(TEAR_SCALE_UM), 3);
        let (tear_cos, tear_sin) = {
            let a = rng.range(0.0, std::f64::consts::PI);
            (a.cos(), a.sin())
        };
        let edge_gain = rng.range(0.0, 1.0) / w.hypot(h);
        let field = CoarseField::new(w, h, (0.1 * px(TEAR_SCALE_UM)).max(1.0), |x, y| {
            let (u, v) = (x * tear_cos + y * tear_sin, -x * tear_sin + y * tear_cos);
            tear_noise.sample(u / TEAR_ELONGATION, v) + edge_gain * (u - 0.5 * w)
        });
        let threshold = field.quantile(1.0 - p.tissue_coverage) as f32;
        Self { field, threshold }
    }

    /// The intact section of a `width × height` image whose pixels belong to the cells `owner`
    /// (or [`NO_CELL`]) of `cell_count`; `mottle` makes torn edges ragged.
    pub(super) fn section(
        &self,
        width: usize,
        height: usize,
        mottle: &Tile,
        owner: &[u32],
        cell_count: usize,
    ) -> Section {
        let mut present = self.field.upsample(width, height);
        for (idx, t) in present.iter_mut().enumerate() {
            // Fine mottle makes torn edges ragged; 1 = tissue, 0 = bare.
            let ragged = TEAR_RAGGEDNESS * mottle.at((idx % width) as i64 + 101, (idx / width) as i64);
            *t = if *t + ragged >= self.threshold { 1.0 } else { 0.0 };
        }
        let mut area_in_view = vec![(0usize, 0usize); cell_count];
        for (idx, &o) in owner.iter().enumerate() {
            if o != NO_CELL {
                area_in_view[o as usize].0 += 1;
                area_in_view[o as usize].1 += usize::from(present[idx] > 0.0);
            }
        }
        let lost: Vec<bool> = area_in_view
            .iter()
            .map(|&(all, kept)| (kept as f64) < MIN_TORN_FRACTION * all as f64)
            .collect();
        Section { present, lost }
    }
}
