//! An H&E-stained paraffin tissue section in bright field (40x), the single-cell dissection scene.
//!
//! # Model
//! * **Layout.** Cells are the power diagram (weighted Voronoi) of seeds placed by dart throwing
//!   with per-cell target radii, then relaxed by capacity-constrained Lloyd iterations, so each
//!   cell reaches its target area and shapes become polygonal-but-rounded like epithelium. A
//!   smooth domain warp makes borders wavy; a soft minimum of the distances to the two nearest
//!   borders rounds the corners. Elongated low-frequency noise, thresholded at the requested
//!   coverage, tears the section; cells losing more than half their area to a tear are lost.
//! * **Colour.** Bright-field transmittance by Beer–Lambert with the Ruifrok & Johnston (2001)
//!   stain vectors: `T_c = exp(-(h·H_c + e·E_c + p))`, with `h`, `e` the per-pixel haematoxylin
//!   and eosin optical densities, `H`, `E` the unit OD vectors ([`HAEMATOXYLIN_OD_RGB`],
//!   [`EOSIN_OD_RGB`]) and `p` a small neutral density (paraffin and glass everywhere, plus the
//!   unstained absorption and scattering of tissue). Colour deconvolution with these vectors
//!   recovers `h` and `e`; the neutral `p` goes mostly to the residual channel.
//! * **Ground truth.** A cell's label is what a cutting robot would cut: cytoplasm, nucleus and
//!   its half of the membrane, without paraffin gaps and bare areas. Each label is 4-connected:
//!   fragments a tear cuts off a cell stay stained but unlabelled.
//!
//! # Code
//! [`generate_tissue`] runs the steps in order, each drawing from the same random stream: `layout`
//! (seeds, relaxation, warped partition), `tear` (tears and lost cells), `stain` (looks, stain
//! densities, transmittance); the shared label cleanup and ground truth live in
//! `specimen::labels`.

mod bodies;
mod fold;
mod layout;
mod loose;
mod stain;
mod stroma;
mod tear;
#[cfg(test)]
mod variety_tests;

use serde::{Deserialize, Serialize};

use self::layout::Layout;
use self::stain::{Canvas, Staining};
use self::tear::Tears;
use super::labels::{cell_truths, compact_labels, keep_largest_components};
use super::validate::{check_order, check_range};
use super::{Matter, ParamError, SpecimenImage};
use crate::config::KeyDoc;
use crate::rng::SimRng;

/// Haematoxylin optical density per unit stain, (R, G, B), Ruifrok & Johnston (2001); normalised
/// to unit length before use.
pub const HAEMATOXYLIN_OD_RGB: [f64; 3] = [0.650, 0.704, 0.286];
/// Eosin optical density per unit stain, (R, G, B), Ruifrok & Johnston (2001); normalised to unit
/// length before use.
pub const EOSIN_OD_RGB: [f64; 3] = [0.072, 0.990, 0.105];

/// How the section's cells are arranged: each architecture is its own layout and look.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Architecture {
    /// Packed polygonal cells with round nuclei, sharing membranes (a power diagram).
    #[default]
    Epithelium,
    /// Spindle cells aligned in wavy bundles, elongated nuclei along the cell axis, eosin-rich
    /// fibres between them.
    Stroma,
    /// Sparse cells in pale fibres with wide clear spaces, lumina lined by flat cells, red
    /// blood cells (not targets) mostly inside the lumina.
    Loose,
}

/// Haemoglobin optical density per unit pigment, (R, G, B): the Soret band (415 nm) and the Q
/// bands (540–580 nm) absorb blue and green and pass red, so that red blood cells look
/// orange-red beside eosin's pink; normalised to unit length before use.
pub const HAEMOGLOBIN_OD_RGB: [f64; 3] = [0.12, 0.55, 0.83];

/// Parameters of the tissue section.
///
/// Optical densities (`_od`) are natural-log absorbances along the unit stain vector: a pure
/// stain of density `d` transmits `exp(-d·v_c)` in channel `c`. They are given for a section
/// [`REFERENCE_THICKNESS_UM`] thick and scale with the section's thickness. Cell diameters are
/// equivalent diameters `2·sqrt(area/π)`; they follow a normal distribution centred in their
/// range with a standard deviation of a quarter of it, clamped to the range. Keys named for one
/// architecture (`spindle_*`, `bundle_*`, `stroma_*` for stroma; `loose_*`, `lumen_*`,
/// `red_cell_*` for loose) are ignored by the others. Ranges: [`TissueParams::KEYS`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TissueParams {
    /// Smallest cell diameter, µm (5 to 200).
    pub cell_diameter_min_um: f64,
    /// Largest cell diameter, µm (5 to 200, at least the minimum).
    pub cell_diameter_max_um: f64,
    /// Smallest nucleus diameter as a fraction of its cell's diameter (0.05 to 0.9).
    pub nucleus_fraction_min: f64,
    /// Largest nucleus diameter as a fraction of its cell's diameter (0.05 to 0.9).
    pub nucleus_fraction_max: f64,
    /// Largest nucleus elongation, major over minor axis (1 to 3).
    pub nucleus_aspect_max: f64,
    /// Largest offset of a nucleus from its cell's centroid, fraction of the cell radius (0 to 0.6).
    pub nucleus_offset_fraction: f64,
    /// Outline irregularity of nuclei, relative radius amplitude (0 to 0.3).
    pub nucleus_irregularity: f64,
    /// Fraction of cells whose nucleus lies outside the section plane (0 to 1).
    pub anucleate_fraction: f64,
    /// Fraction of nuclei showing a nucleolus (0 to 1).
    pub nucleolus_fraction: f64,
    /// Membrane width, µm (0 to 5).
    pub membrane_width_um: f64,
    /// Fraction of cell borders split by a paraffin gap (0 to 1); stroma and loose: fraction of
    /// cells with a retraction cleft around them.
    pub gap_fraction: f64,
    /// Width of a paraffin gap, µm (0 to 10).
    pub gap_width_um: f64,
    /// Mean haematoxylin optical density of nuclei (0 to 5).
    pub haematoxylin_nucleus_od: f64,
    /// Mean haematoxylin optical density of cytoplasm (0 to 5).
    pub haematoxylin_cytoplasm_od: f64,
    /// Mean eosin optical density of cytoplasm (0 to 5).
    pub eosin_cytoplasm_od: f64,
    /// Mean eosin optical density at the centre of a membrane (0 to 5).
    pub eosin_membrane_od: f64,
    /// Per-cell stain variation, standard deviation of the log stain factor (0 to 1).
    pub stain_variation: f64,
    /// Low-frequency unevenness of section thickness and staining, relative amplitude (0 to 1).
    pub stain_unevenness: f64,
    /// Strength of the fibrous/granular cytoplasm texture, relative (0 to 2).
    pub texture_strength: f64,
    /// Strength of the chromatin granularity in nuclei, relative (0 to 2).
    pub chromatin_strength: f64,
    /// Amplitude of the waviness of cell borders, µm (0 to 10).
    pub border_waviness_um: f64,
    /// Fraction of the field covered by tissue; the rest is torn or beyond the section edge
    /// (0 to 1; approximate, cells mostly torn away add to the bare area).
    pub tissue_coverage: f64,
    /// Neutral optical density of the paraffin and glass (0 to 2).
    pub paraffin_od: f64,
    /// Extra neutral optical density of tissue: unstained absorption and scattering (0 to 2).
    pub tissue_neutral_od: f64,
    /// Capacity-constrained Lloyd iterations of the layout (0 to 50; 0 leaves dart-thrown seeds).
    pub lloyd_iterations: u32,
    /// The tissue architecture (epithelium, stroma or loose).
    pub architecture: Architecture,
    /// Factor on both stains' optical densities: under- or over-staining (0.5 to 1.5).
    pub stain_strength: f64,
    /// Balance of the two stains (−1 to 1): haematoxylin densities × (1 + h/2), eosin × (1 − h/2);
    /// −1 is pale-nuclear and pink, +1 dark-nuclear and purple-blue.
    pub stain_hue: f64,
    /// Stroma: smallest length-to-width ratio of a spindle cell (1.5 to 10).
    pub spindle_aspect_min: f64,
    /// Stroma: largest length-to-width ratio of a spindle cell (1.5 to 10, at least the minimum).
    pub spindle_aspect_max: f64,
    /// Stroma: wavelength of the bundles' waves, µm (20 to 2000).
    pub bundle_wavelength_um: f64,
    /// Stroma: waviness of the bundles, 0 = straight, 1 = about ±35° (0 to 1.5).
    pub bundle_waviness: f64,
    /// Stroma: fraction of the tissue that cells cover; fibres fill the rest (0.05 to 0.8).
    pub stroma_cell_fraction: f64,
    /// Stroma and loose: eosin optical density of the extracellular fibres (0 to 5).
    pub matrix_eosin_od: f64,
    /// Loose: fraction of the tissue outside lumina that cells cover (0.02 to 0.6).
    pub loose_cell_fraction: f64,
    /// Loose: fraction of the field taken by lumina (0 to 0.6).
    pub lumen_fraction: f64,
    /// Loose: smallest lumen diameter, µm (10 to 300).
    pub lumen_diameter_min_um: f64,
    /// Loose: largest lumen diameter, µm (10 to 300, at least the minimum).
    pub lumen_diameter_max_um: f64,
    /// Loose: fraction of a lumen's area that red blood cells cover (0 to 0.8).
    pub red_cell_fill: f64,
    /// Loose: red blood cell diameter, µm (5 to 10).
    pub red_cell_diameter_um: f64,
    /// Loose: eosin optical density at a red blood cell's rim (0 to 5).
    pub red_cell_eosin_od: f64,
    /// Number of folds, bands where the section lies doubled (0 to 5).
    pub fold_count: u32,
    /// Width of a fold's doubled band, µm (2 to 200).
    pub fold_width_um: f64,
}

/// The section thickness the optical densities of [`TissueParams`] are given for, µm; a section
/// of thickness `t` absorbs `t / REFERENCE_THICKNESS_UM` times as much (Beer–Lambert).
pub const REFERENCE_THICKNESS_UM: f64 = 5.0;

impl Default for TissueParams {
    /// A 40x bright-field H&E paraffin section of epithelium-like tissue.
    fn default() -> Self {
        Self {
            cell_diameter_min_um: 20.0,
            cell_diameter_max_um: 50.0,
            nucleus_fraction_min: 0.25,
            nucleus_fraction_max: 0.45,
            nucleus_aspect_max: 1.6,
            nucleus_offset_fraction: 0.25,
            nucleus_irregularity: 0.06,
            anucleate_fraction: 0.08,
            nucleolus_fraction: 0.35,
            membrane_width_um: 1.0,
            gap_fraction: 0.25,
            gap_width_um: 1.2,
            haematoxylin_nucleus_od: 1.25,
            haematoxylin_cytoplasm_od: 0.03,
            eosin_cytoplasm_od: 0.5,
            eosin_membrane_od: 0.9,
            stain_variation: 0.15,
            stain_unevenness: 0.1,
            texture_strength: 0.3,
            chromatin_strength: 0.5,
            border_waviness_um: 0.8,
            tissue_coverage: 0.9,
            paraffin_od: 0.05,
            tissue_neutral_od: 0.1,
            lloyd_iterations: 6,
            architecture: Architecture::Epithelium,
            stain_strength: 1.0,
            stain_hue: 0.0,
            spindle_aspect_min: 3.0,
            spindle_aspect_max: 6.0,
            bundle_wavelength_um: 150.0,
            bundle_waviness: 0.6,
            stroma_cell_fraction: 0.4,
            matrix_eosin_od: 0.45,
            loose_cell_fraction: 0.12,
            lumen_fraction: 0.2,
            lumen_diameter_min_um: 25.0,
            lumen_diameter_max_um: 70.0,
            red_cell_fill: 0.3,
            red_cell_diameter_um: 7.0,
            red_cell_eosin_od: 1.1,
            fold_count: 0,
            fold_width_um: 30.0,
        }
    }
}

const fn key(key: &'static str, min: f64, max: f64, doc: &'static str) -> KeyDoc {
    KeyDoc { key, min, max, doc }
}

impl TissueParams {
    /// Every key of the section `[specimen.tissue]` with its range and meaning, in the order of
    /// the fields; `architecture` (a choice) has NaN bounds. Validation and the comments of
    /// `micromanip sim config` both read it.
    pub const KEYS: &'static [KeyDoc] = &[
        key("cell_diameter_min_um", 5.0, 200.0, "smallest equivalent cell diameter, µm"),
        key("cell_diameter_max_um", 5.0, 200.0, "largest equivalent cell diameter, µm"),
        key("nucleus_fraction_min", 0.05, 0.9, "smallest nucleus diameter / cell diameter"),
        key("nucleus_fraction_max", 0.05, 0.9, "largest nucleus diameter / cell diameter"),
        key("nucleus_aspect_max", 1.0, 3.0, "largest nucleus elongation (epithelium, loose)"),
        key("nucleus_offset_fraction", 0.0, 0.6, "largest nucleus offset / cell radius"),
        key("nucleus_irregularity", 0.0, 0.3, "outline irregularity of nuclei"),
        key("anucleate_fraction", 0.0, 1.0, "cells whose nucleus is outside the section"),
        key("nucleolus_fraction", 0.0, 1.0, "nuclei showing a nucleolus"),
        key("membrane_width_um", 0.0, 5.0, "membrane width, µm"),
        key(
            "gap_fraction",
            0.0,
            1.0,
            "borders split by a paraffin gap (stroma, loose: cells with a retraction cleft)",
        ),
        key("gap_width_um", 0.0, 10.0, "paraffin gap width, µm"),
        key("haematoxylin_nucleus_od", 0.0, 5.0, "haematoxylin OD of nuclei"),
        key("haematoxylin_cytoplasm_od", 0.0, 5.0, "haematoxylin OD of cytoplasm"),
        key("eosin_cytoplasm_od", 0.0, 5.0, "eosin OD of cytoplasm"),
        key("eosin_membrane_od", 0.0, 5.0, "eosin OD at a membrane's centre"),
        key("stain_variation", 0.0, 1.0, "per-cell stain variation, sd of the log factor"),
        key("stain_unevenness", 0.0, 1.0, "large-scale unevenness of thickness and stain"),
        key("texture_strength", 0.0, 2.0, "cytoplasm texture strength"),
        key("chromatin_strength", 0.0, 2.0, "chromatin granularity"),
        key("border_waviness_um", 0.0, 10.0, "waviness of epithelial cell borders, µm"),
        key("tissue_coverage", 0.0, 1.0, "share of the field with tissue; the rest is torn"),
        key("paraffin_od", 0.0, 2.0, "neutral OD of paraffin and glass"),
        key("tissue_neutral_od", 0.0, 2.0, "neutral OD of tissue (absorption, scattering)"),
        key("lloyd_iterations", 0.0, 50.0, "epithelium: relaxation steps of the layout"),
        key(
            "architecture",
            f64::NAN,
            f64::NAN,
            "\"epithelium\" (packed cells), \"stroma\" (spindle cells in wavy bundles) or \"loose\" (sparse cells, lumina, red blood cells)",
        ),
        key("stain_strength", 0.5, 1.5, "factor on both stains' ODs (under/over-staining)"),
        key(
            "stain_hue",
            -1.0,
            1.0,
            "stain balance: haematoxylin × (1 + h/2), eosin × (1 − h/2); − pink, + purple-blue",
        ),
        key("spindle_aspect_min", 1.5, 10.0, "stroma: smallest cell length / width"),
        key("spindle_aspect_max", 1.5, 10.0, "stroma: largest cell length / width"),
        key("bundle_wavelength_um", 20.0, 2000.0, "stroma: wavelength of the bundles' waves, µm"),
        key("bundle_waviness", 0.0, 1.5, "stroma: waviness of the bundles (1 ≈ ±35°)"),
        key("stroma_cell_fraction", 0.05, 0.8, "stroma: share of the tissue covered by cells"),
        key("matrix_eosin_od", 0.0, 5.0, "stroma, loose: eosin OD of extracellular fibres"),
        key(
            "loose_cell_fraction",
            0.02,
            0.6,
            "loose: share of the tissue outside lumina covered by cells",
        ),
        key("lumen_fraction", 0.0, 0.6, "loose: share of the field in lumina"),
        key("lumen_diameter_min_um", 10.0, 300.0, "loose: smallest lumen diameter, µm"),
        key("lumen_diameter_max_um", 10.0, 300.0, "loose: largest lumen diameter, µm"),
        key("red_cell_fill", 0.0, 0.8, "loose: share of a lumen covered by red blood cells"),
        key("red_cell_diameter_um", 5.0, 10.0, "loose: red blood cell diameter, µm"),
        key("red_cell_eosin_od", 0.0, 5.0, "loose: eosin OD at a red blood cell's rim"),
        key("fold_count", 0.0, 5.0, "folds: bands where the section lies doubled"),
        key("fold_width_um", 2.0, 200.0, "width of a fold's doubled band, µm"),
    ];

    /// The value of every key of [`TissueParams::KEYS`], in its order (NaN for the choice).
    fn numbers(&self) -> [f64; Self::KEYS.len()] {
        [
            self.cell_diameter_min_um,
            self.cell_diameter_max_um,
            self.nucleus_fraction_min,
            self.nucleus_fraction_max,
            self.nucleus_aspect_max,
            self.nucleus_offset_fraction,
            self.nucleus_irregularity,
            self.anucleate_fraction,
            self.nucleolus_fraction,
            self.membrane_width_um,
            self.gap_fraction,
            self.gap_width_um,
            self.haematoxylin_nucleus_od,
            self.haematoxylin_cytoplasm_od,
            self.eosin_cytoplasm_od,
            self.eosin_membrane_od,
            self.stain_variation,
            self.stain_unevenness,
            self.texture_strength,
            self.chromatin_strength,
            self.border_waviness_um,
            self.tissue_coverage,
            self.paraffin_od,
            self.tissue_neutral_od,
            f64::from(self.lloyd_iterations),
            f64::NAN,
            self.stain_strength,
            self.stain_hue,
            self.spindle_aspect_min,
            self.spindle_aspect_max,
            self.bundle_wavelength_um,
            self.bundle_waviness,
            self.stroma_cell_fraction,
            self.matrix_eosin_od,
            self.loose_cell_fraction,
            self.lumen_fraction,
            self.lumen_diameter_min_um,
            self.lumen_diameter_max_um,
            self.red_cell_fill,
            self.red_cell_diameter_um,
            self.red_cell_eosin_od,
            f64::from(self.fold_count),
            self.fold_width_um,
        ]
    }

    /// Checks every field against its documented range, naming the first offending key.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (doc, value) in Self::KEYS.iter().zip(self.numbers()) {
            if !doc.min.is_nan() {
                check_range(doc.key, value, doc.min, doc.max)?;
            }
        }
        let pairs = [
            ("cell_diameter_min_um", self.cell_diameter_min_um),
            ("cell_diameter_max_um", self.cell_diameter_max_um),
            ("nucleus_fraction_min", self.nucleus_fraction_min),
            ("nucleus_fraction_max", self.nucleus_fraction_max),
            ("spindle_aspect_min", self.spindle_aspect_min),
            ("spindle_aspect_max", self.spindle_aspect_max),
            ("lumen_diameter_min_um", self.lumen_diameter_min_um),
            ("lumen_diameter_max_um", self.lumen_diameter_max_um),
        ];
        for pair in pairs.chunks_exact(2) {
            check_order(pair[0], pair[1])?;
        }
        Ok(())
    }

    /// Factors on the haematoxylin and eosin densities and on the tissue's own neutral density
    /// for a section `thickness_um` thick: strength, balance and thickness (Beer–Lambert).
    fn density_factors(&self, thickness_um: f64) -> DensityFactors {
        let thickness = thickness_um / REFERENCE_THICKNESS_UM;
        DensityFactors {
            haematoxylin: (self.stain_strength * (1.0 + 0.5 * self.stain_hue) * thickness) as f32,
            eosin: (self.stain_strength * (1.0 - 0.5 * self.stain_hue) * thickness) as f32,
            tissue: thickness as f32,
        }
    }
}

/// Multipliers of the optical densities: stain strength and balance, section thickness.
#[derive(Clone, Copy, Debug, PartialEq)]
struct DensityFactors {
    haematoxylin: f32,
    eosin: f32,
    /// On the tissue's neutral density (thickness only; paraffin and glass do not change).
    tissue: f32,
}

/// Generates a `width × height` tissue section `thickness_um` thick at `um_per_px`, consuming
/// `rng` deterministically.
///
/// Epithelium: about 110 ms for 1280×1024 at 0.2 µm/px; the cost grows with the number of cells
/// in view (about 1.3 s for the 16 000 cells of the same view at 3.5 µm/px).
///
/// # Panics
/// If `um_per_px` is not finite and positive. `params` must pass [`TissueParams::validate`]: that
/// is checked only in debug builds (which panic otherwise); with invalid params a release build
/// may panic, never finish or give a meaningless scene.
pub fn generate_tissue(
    params: &TissueParams,
    thickness_um: f64,
    width: usize,
    height: usize,
    um_per_px: f64,
    rng: &mut SimRng,
) -> SpecimenImage {
    render(params, thickness_um, width, height, um_per_px, rng).0
}

/// The image plus, for tests, which pixels are nucleus.
fn render(
    p: &TissueParams,
    thickness_um: f64,
    width: usize,
    height: usize,
    um_per_px: f64,
    rng: &mut SimRng,
) -> (SpecimenImage, Vec<bool>) {
    assert!(
        um_per_px.is_finite() && um_per_px > 0.0,
        "um_per_px must be positive, got {um_per_px}"
    );
    debug_assert_eq!(p.validate(), Ok(()));
    let n = width * height;
    if n == 0 {
        return (super::blank(width, height, 1.0), Vec::new());
    }
    let px = |um: f64| um / um_per_px;
    let (membrane_px, half_gap_px, warp_px) = (
        px(p.membrane_width_um),
        0.5 * px(p.gap_width_um),
        px(p.border_waviness_um),
    );
    // Border distances are needed as far as a membrane inside the widest gap (twice the mean).
    let pad_px = warp_px + membrane_px + 4.0 * half_gap_px + 1.0;
    let (w, h) = (width as f64, height as f64);
    let extent = 2.0 * w.hypot(h) + 4.0 * pad_px;
    // The order of the random draws below is part of the output: keep it.
    let (mut canvas, cell_count, staining) = match p.architecture {
        Architecture::Epithelium => {
            let layout = Layout::new(p, width, height, um_per_px, pad_px, rng);
            let part = layout.warped_partition(width, height, um_per_px, warp_px, extent, rng);
            let tears = Tears::random(p, width, height, um_per_px, extent, rng);
            let staining = Staining::random(p, &layout.extents, width, height, um_per_px, extent, rng);
            let section = tears.section(width, height, staining.mottle(), &part.owner, layout.cell_count());
            let canvas = staining.paint(p, &layout.extents, &part, &section, width, height);
            (canvas, layout.cell_count(), staining)
        }
        Architecture::Stroma | Architecture::Loose => {
            let tears = Tears::random(p, width, height, um_per_px, extent, rng);
            let staining = Staining::random(p, &[], width, height, um_per_px, extent, rng);
            let (canvas, count) = if p.architecture == Architecture::Stroma {
                stroma::paint(p, width, height, um_per_px, extent, &staining, &tears, rng)
            } else {
                loose::paint(p, width, height, um_per_px, &staining, &tears, rng)
            };
            (canvas, count, staining)
        }
    };
    if p.fold_count > 0 {
        fold::fold(p, &mut canvas, width, height, um_per_px, rng);
    }
    let transmittance_rgb = staining.transmittance(p, &canvas, width, p.density_factors(thickness_um));

    let mut labels = std::mem::take(&mut canvas.labels);
    keep_largest_components(&mut labels, width, cell_count);
    let count = compact_labels(&mut labels, cell_count);
    let cells = cell_truths(&labels, width, height, count, um_per_px);
    let matter = matter(&labels, &canvas);
    (
        SpecimenImage {
            width,
            height,
            transmittance_rgb,
            labels,
            cells,
            matter,
        },
        canvas.nucleus,
    )
}

/// Below this many layers of tissue (or coverage by red cells) a pixel counts as clear.
const MATTER_THRESHOLD: f32 = 0.5;

/// What every pixel holds, from the final `labels` and the painted `canvas`.
fn matter(labels: &[u32], canvas: &Canvas) -> Vec<Matter> {
    labels
        .iter()
        .enumerate()
        .map(|(idx, &label)| {
            if label != 0 {
                Matter::Cell
            } else if canvas.fold[idx] && canvas.tissue[idx] > 0.0 {
                Matter::Fold
            } else if canvas.red_cell[idx] >= MATTER_THRESHOLD {
                Matter::RedCell
            } else if canvas.tissue[idx] >= MATTER_THRESHOLD {
                Matter::Tissue
            } else {
                Matter::Clear
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default 40x scene: 1280×1024 at 0.2 µm/px.
    pub(super) fn scene(seed: u64, um_per_px: f64) -> (SpecimenImage, Vec<bool>) {
        let (w, h) = (
            (1280.0 * 0.2 / um_per_px) as usize,
            (1024.0 * 0.2 / um_per_px) as usize,
        );
        render(
            &TissueParams::default(),
            REFERENCE_THICKNESS_UM,
            w,
            h,
            um_per_px,
            &mut SimRng::new(seed, 0),
        )
    }

    #[test]
    #[ignore = "writes /tmp/tissue_preview.ppm for viewing"]
    fn preview() {
        use crate::specimen::preview::write_ppm;
        write_ppm("/tmp/tissue_preview.ppm", &scene(1, 0.2).0);
        write_ppm("/tmp/tissue_preview_05.ppm", &scene(2, 0.5).0);
        // The survey presets, and the default with two folds.
        let presets = concat!(env!("CARGO_MANIFEST_DIR"), "/../micromanip/tests/data/varieties");
        for name in ["stroma", "loose", "thick-pale", "folded"] {
            let path = std::path::PathBuf::from(format!("{presets}/{name}.toml"));
            let scene = crate::Scene::Tissue;
            let config = if path.exists() {
                crate::SimConfig::load(scene, &path).unwrap()
            } else {
                crate::SimConfig::from_toml_str(scene, "[specimen.tissue]\nfold_count = 2").unwrap()
            };
            let s = &config.specimen;
            let upp = config.um_per_px();
            let image = generate_tissue(&s.tissue, s.thickness_um, 1280, 1024, upp, &mut SimRng::new(3, 1));
            crate::specimen::preview::write_png(&format!("/tmp/tissue_preview_{name}.png"), &image);
        }
    }

    #[test]
    fn same_seed_same_image_different_seed_different() {
        let p = TissueParams::default();
        let a = generate_tissue(&p, REFERENCE_THICKNESS_UM, 320, 256, 0.2, &mut SimRng::new(5, 0));
        let b = generate_tissue(&p, REFERENCE_THICKNESS_UM, 320, 256, 0.2, &mut SimRng::new(5, 0));
        let c = generate_tissue(&p, REFERENCE_THICKNESS_UM, 320, 256, 0.2, &mut SimRng::new(6, 0));
        assert_eq!(a.transmittance_rgb, b.transmittance_rgb);
        assert_eq!(a.labels, b.labels);
        assert_eq!(a.cells, b.cells);
        assert_ne!(a.transmittance_rgb, c.transmittance_rgb);
    }

    #[test]
    fn labels_are_contiguous_connected_and_match_truth() {
        for (seed, um_per_px) in [(1, 0.2), (2, 0.5), (3, 3.5)] {
            let (image, _) = scene(seed, um_per_px);
            let (w, h) = (image.width, image.height);
            assert!(!image.cells.is_empty());
            let n = image.cells.len();
            assert!(image.labels.iter().all(|&l| l as usize <= n));
            for (k, cell) in image.cells.iter().enumerate() {
                assert_eq!(cell.id as usize, k + 1);
                let first = image.labels.iter().position(|&l| l == cell.id).unwrap();
                // Flood fill from the first pixel must reach the whole mask.
                let mut seen = vec![false; w * h];
                let (mut stack, mut reached) = (vec![first], 0);
                seen[first] = true;
                while let Some(i) = stack.pop() {
                    reached += 1;
                    let (x, y) = (i % w, i / w);
                    for (ok, j) in [
                        (x > 0, i.wrapping_sub(1)),
                        (x + 1 < w, i + 1),
                        (y > 0, i.wrapping_sub(w)),
                        (y + 1 < h, i + w),
                    ] {
                        if ok && !seen[j] && image.labels[j] == cell.id {
                            seen[j] = true;
                            stack.push(j);
                        }
                    }
                }
                assert_eq!(
                    reached, cell.area_px,
                    "cell {} at {um_per_px} µm/px is not 4-connected",
                    cell.id
                );
            }
        }
    }

    #[test]
    fn validate_names_the_bad_key() {
        assert_eq!(TissueParams::default().validate(), Ok(()));
        let bad = |edit: fn(&mut TissueParams)| {
            let mut p = TissueParams::default();
            edit(&mut p);
            p.validate().unwrap_err().key
        };
        assert_eq!(bad(|p| p.cell_diameter_min_um = 60.0), "cell_diameter_min_um");
        assert_eq!(bad(|p| p.cell_diameter_max_um = 500.0), "cell_diameter_max_um");
        assert_eq!(bad(|p| p.membrane_width_um = -1.0), "membrane_width_um");
        assert_eq!(bad(|p| p.gap_fraction = 1.5), "gap_fraction");
        assert_eq!(bad(|p| p.eosin_cytoplasm_od = f64::NAN), "eosin_cytoplasm_od");
        assert_eq!(bad(|p| p.nucleus_fraction_min = 0.5), "nucleus_fraction_min");
        let e = TissueParams {
            cell_diameter_min_um: 60.0,
            ..TissueParams::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            (e.value.as_str(), e.allowed.as_str()),
            ("60", "at most cell_diameter_max_um (50)")
        );
    }

    #[test]
    fn params_deserialise_with_defaults_and_reject_unknown_keys() {
        let p: TissueParams = serde_json::from_str(r#"{"membrane_width_um": 2.0}"#).unwrap();
        assert_eq!(
            p,
            TissueParams {
                membrane_width_um: 2.0,
                ..TissueParams::default()
            }
        );
        assert!(serde_json::from_str::<TissueParams>(r#"{"membrane_width": 2.0}"#).is_err());
    }

    #[test]
    fn degenerate_sizes_do_not_panic() {
        let p = TissueParams {
            tissue_coverage: 0.0,
            ..TissueParams::default()
        };
        let empty = generate_tissue(&p, REFERENCE_THICKNESS_UM, 64, 48, 0.2, &mut SimRng::new(1, 0));
        assert!(empty.cells.is_empty() && empty.labels.iter().all(|&l| l == 0));
        assert!(generate_tissue(
            &TissueParams::default(),
            REFERENCE_THICKNESS_UM,
            0,
            10,
            0.2,
            &mut SimRng::new(1, 0)
        )
        .transmittance_rgb
        .is_empty());
        assert!(!generate_tissue(
            &TissueParams::default(),
            REFERENCE_THICKNESS_UM,
            1,
            1,
            0.2,
            &mut SimRng::new(1, 0)
        )
        .transmittance_rgb
        .is_empty());
    }
}
