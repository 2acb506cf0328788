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

mod layout;
mod stain;
mod tear;

use serde::{Deserialize, Serialize};

use self::layout::Layout;
use self::stain::Staining;
use self::tear::Tears;
use super::labels::{cell_truths, compact_labels, keep_largest_components};
use super::validate::{check_order, check_range};
use super::{ParamError, SpecimenImage};
use crate::rng::SimRng;

/// Haematoxylin optical density per unit stain, (R, G, B), Ruifrok & Johnston (2001); normalised
/// to unit length before use.
pub const HAEMATOXYLIN_OD_RGB: [f64; 3] = [0.650, 0.704, 0.286];
/// Eosin optical density per unit stain, (R, G, B), Ruifrok & Johnston (2001); normalised to unit
/// length before use.
pub const EOSIN_OD_RGB: [f64; 3] = [0.072, 0.990, 0.105];

/// Parameters of the tissue section.
///
/// Optical densities (`_od`) are natural-log absorbances along the unit stain vector: a pure
/// stain of density `d` transmits `exp(-d·v_c)` in channel `c`. Cell diameters follow a normal
/// distribution centred in their range with a standard deviation of a quarter of it, clamped to
/// the range.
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
    /// Fraction of cell borders split by a paraffin gap (0 to 1).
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
}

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
        }
    }
}

impl TissueParams {
    /// Checks every field against its documented range, naming the first offending key.
    pub fn validate(&self) -> Result<(), ParamError> {
        let ranges: [(&'static str, f64, f64, f64); 24] = [
            ("cell_diameter_min_um", self.cell_diameter_min_um, 5.0, 200.0),
            ("cell_diameter_max_um", self.cell_diameter_max_um, 5.0, 200.0),
            ("nucleus_fraction_min", self.nucleus_fraction_min, 0.05, 0.9),
            ("nucleus_fraction_max", self.nucleus_fraction_max, 0.05, 0.9),
            ("nucleus_aspect_max", self.nucleus_aspect_max, 1.0, 3.0),
            ("nucleus_offset_fraction", self.nucleus_offset_fraction, 0.0, 0.6),
            ("nucleus_irregularity", self.nucleus_irregularity, 0.0, 0.3),
            ("anucleate_fraction", self.anucleate_fraction, 0.0, 1.0),
            ("nucleolus_fraction", self.nucleolus_fraction, 0.0, 1.0),
            ("membrane_width_um", self.membrane_width_um, 0.0, 5.0),
            ("gap_fraction", self.gap_fraction, 0.0, 1.0),
            ("gap_width_um", self.gap_width_um, 0.0, 10.0),
            ("haematoxylin_nucleus_od", self.haematoxylin_nucleus_od, 0.0, 5.0),
            (
                "haematoxylin_cytoplasm_od",
                self.haematoxylin_cytoplasm_od,
                0.0,
                5.0,
            ),
            ("eosin_cytoplasm_od", self.eosin_cytoplasm_od, 0.0, 5.0),
            ("eosin_membrane_od", self.eosin_membrane_od, 0.0, 5.0),
            ("stain_variation", self.stain_variation, 0.0, 1.0),
            ("stain_unevenness", self.stain_unevenness, 0.0, 1.0),
            ("texture_strength", self.texture_strength, 0.0, 2.0),
            ("chromatin_strength", self.chromatin_strength, 0.0, 2.0),
            ("border_waviness_um", self.border_waviness_um, 0.0, 10.0),
            ("tissue_coverage", self.tissue_coverage, 0.0, 1.0),
            ("paraffin_od", self.paraffin_od, 0.0, 2.0),
            ("tissue_neutral_od", self.tissue_neutral_od, 0.0, 2.0),
        ];
        for (key, value, min, max) in ranges {
            check_range(key, value, min, max)?;
        }
        check_range("lloyd_iterations", f64::from(self.lloyd_iterations), 0.0, 50.0)?;
        check_order(
            ("cell_diameter_min_um", self.cell_diameter_min_um),
            ("cell_diameter_max_um", self.cell_diameter_max_um),
        )?;
        check_order(
            ("nucleus_fraction_min", self.nucleus_fraction_min),
            ("nucleus_fraction_max", self.nucleus_fraction_max),
        )
    }
}

/// Generates a `width × height` tissue section at `um_per_px`, consuming `rng` deterministically.
///
/// About 110 ms for 1280×1024 at 0.2 µm/px; the cost grows with the number of cells in view
/// (about 1.3 s for the 16 000 cells of the same view at 3.5 µm/px).
///
/// # Panics
/// If `um_per_px` is not finite and positive. `params` must pass [`TissueParams::validate`]: that
/// is checked only in debug builds (which panic otherwise); with invalid params a release build
/// may panic, never finish or give a meaningless scene.
pub fn generate_tissue(
    params: &TissueParams,
    width: usize,
    height: usize,
    um_per_px: f64,
    rng: &mut SimRng,
) -> SpecimenImage {
    render(params, width, height, um_per_px, rng).0
}

/// The image plus, for tests, which pixels are nucleus.
fn render(
    p: &TissueParams,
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
    // The order of the random draws below is part of the output: keep it.
    let layout = Layout::new(p, width, height, um_per_px, pad_px, rng);
    let (w, h) = (width as f64, height as f64);
    let extent = 2.0 * w.hypot(h) + 4.0 * pad_px;
    let part = layout.warped_partition(width, height, um_per_px, warp_px, extent, rng);
    let tears = Tears::random(p, width, height, um_per_px, extent, rng);
    let staining = Staining::random(p, &layout.extents, width, height, um_per_px, extent, rng);

    let section = tears.section(width, height, staining.mottle(), &part.owner, layout.cell_count());
    let canvas = staining.paint(p, &layout.extents, &part, &section, width, height);
    let transmittance_rgb = staining.transmittance(p, &canvas, width);

    let mut labels = canvas.labels;
    keep_largest_components(&mut labels, width, layout.cell_count());
    let count = compact_labels(&mut labels, layout.cell_count());
    let cells = cell_truths(&labels, width, height, count, um_per_px);
    (
        SpecimenImage {
            width,
            height,
            transmittance_rgb,
            labels,
            cells,
        },
        canvas.nucleus,
    )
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
    }

    #[test]
    fn same_seed_same_image_different_seed_different() {
        let p = TissueParams::default();
        let a = generate_tissue(&p, 320, 256, 0.2, &mut SimRng::new(5, 0));
        let b = generate_tissue(&p, 320, 256, 0.2, &mut SimRng::new(5, 0));
        let c = generate_tissue(&p, 320, 256, 0.2, &mut SimRng::new(6, 0));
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
        let empty = generate_tissue(&p, 64, 48, 0.2, &mut SimRng::new(1, 0));
        assert!(empty.cells.is_empty() && empty.labels.iter().all(|&l| l == 0));
        assert!(
            generate_tissue(&TissueParams::default(), 0, 10, 0.2, &mut SimRng::new(1, 0))
                .transmittance_rgb
                .is_empty()
        );
        assert!(
            !generate_tissue(&TissueParams::default(), 1, 1, 0.2, &mut SimRng::new(1, 0))
                .transmittance_rgb
                .is_empty()
        );
    }
}
