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

use serde::{Deserialize, Serialize};

use super::{CellTruth, ParamError, SpecimenImage};
use crate::rng::SimRng;

/// Haematoxylin optical density per unit stain, (R, G, B), Ruifrok & Johnston (2001); normalised
/// to unit length before use.
pub const HAEMATOXYLIN_OD_RGB: [f64; 3] = [0.650, 0.704, 0.286];
/// Eosin optical density per unit stain, (R, G, B), Ruifrok & Johnston (2001); normalised to unit
/// length before use.
pub const EOSIN_OD_RGB: [f64; 3] = [0.072, 0.990, 0.105];

/// Target radii are drawn this fraction of the diameter range inside it, so that the few per cent
/// area-matching error keeps cells within the requested range.
const RANGE_INSET: f64 = 0.06;
/// Dart throwing accepts a seed when every neighbour is at least this fraction of the sum of
/// the two target radii away (1 = disks just touch).
const PACKING: f64 = 0.85;
const PLACEMENT_TRIES: usize = 40;
/// Fraction of the way a Lloyd step moves a seed to its cell's centroid; below 1 keeps some of
/// the irregularity of real tissue.
const LLOYD_RELAX: f64 = 0.7;
/// Gain of the power-weight update; raising a weight by `Δ` grows a cell by about `πΔ/2`.
const AREA_GAIN: f64 = 0.8;
/// Coarse raster step of the layout, as a fraction of the smallest cell radius.
const LAYOUT_STEP_FRACTION: f64 = 0.2;
/// A cell keeping less than this fraction of its in-view area after tearing is lost with the
/// torn-off part.
const MIN_TORN_FRACTION: f64 = 0.5;
const TILE_SIZE: usize = 512;
const TILE_MASK: usize = TILE_SIZE - 1;
/// Grain of cytoplasm texture (eosinophilic fibrils and granules).
const CYTOPLASM_GRAIN_UM: f64 = 1.6;
/// Grain of chromatin (heterochromatin clumps).
const CHROMATIN_GRAIN_UM: f64 = 0.8;
/// Grain of the blotchy variation of cytoplasm, membranes and gaps.
const MOTTLE_GRAIN_UM: f64 = 5.0;
/// Weights of fibrils and blotches in the cytoplasm texture.
const FIBRE_WEIGHT: f64 = 0.7;
const MOTTLE_WEIGHT: f64 = 0.6;
/// Optical densities are capped here (T ≥ 4.5e-5, far below what a camera resolves) so that
/// extreme stains never underflow to T = 0.
const MAX_OD: f32 = 10.0;
/// Beyond this many rounding radii from a corner the soft minimum is skipped.
const SOFTMIN_CUTOFF: f64 = 8.0;
/// Relative variation of membrane staining along a border.
const MEMBRANE_VARIATION: f64 = 0.4;
/// Perturbation of the tear threshold by fine mottle, making torn edges ragged.
const TEAR_RAGGEDNESS: f32 = 0.004;
/// Relative variation of the paraffin's density (faint crystalline texture).
const PARAFFIN_TEXTURE: f32 = 0.15;
/// Wavelength of the border warp.
const WARP_WAVELENGTH_UM: f64 = 9.0;
/// Scale of tears and section edges.
const TEAR_SCALE_UM: f64 = 70.0;
/// Tears are this many times longer than wide.
const TEAR_ELONGATION: f64 = 3.0;
/// Scale of section-thickness and staining unevenness.
const STAIN_SCALE_UM: f64 = 90.0;
/// Haematoxylin in the membrane relative to the cytoplasm (membranes stain slightly purple).
const MEMBRANE_HAEMATOXYLIN_GAIN: f64 = 3.0;
/// Eosin in the nucleus relative to the cytoplasm of its cell (real H&E nuclei deconvolve to
/// about as much eosin as haematoxylin: they are purple, not blue).
const NUCLEUS_EOSIN_FRACTION: f64 = 1.3;
/// Darkening of the chromatin rim under the nuclear envelope.
const NUCLEAR_RIM_GAIN: f64 = 0.4;
const NUCLEOLUS_DIAMETER_UM: (f64, f64) = (1.5, 3.0);
/// Extra haematoxylin of a nucleolus relative to its nucleus.
const NUCLEOLUS_GAIN: f64 = 0.8;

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

/// `Err` naming `key` unless `min ≤ value ≤ max` (NaN is out of range).
pub(super) fn check_range(key: &'static str, value: f64, min: f64, max: f64) -> Result<(), ParamError> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(ParamError {
            key,
            value: value.to_string(),
            allowed: format!("{min} to {max}"),
        })
    }
}

/// `Err` naming the lower key unless `lower ≤ upper`.
pub(super) fn check_order(lower: (&'static str, f64), upper: (&'static str, f64)) -> Result<(), ParamError> {
    if lower.1 <= upper.1 {
        Ok(())
    } else {
        Err(ParamError {
            key: lower.0,
            value: lower.1.to_string(),
            allowed: format!("at most {} ({})", upper.0, upper.1),
        })
    }
}

/// Generates a `width × height` tissue section at `um_per_px`, consuming `rng` deterministically.
///
/// About 110 ms for 1280×1024 at 0.2 µm/px; the cost grows with the number of cells in view
/// (about 1.3 s for the 16 000 cells of the same view at 3.5 µm/px).
///
/// # Panics
/// If `um_per_px` is not finite and positive, or `params` fails [`TissueParams::validate`]
/// (checked in debug builds; release builds may panic or give a meaningless scene).
pub fn generate_tissue(
    params: &TissueParams,
    width: usize,
    height: usize,
    um_per_px: f64,
    rng: &mut SimRng,
) -> SpecimenImage {
    render(params, width, height, um_per_px, rng).0
}

/// A seed of the power diagram: cell `i` owns the points minimising `|x - s_i|² - weight_i`.
#[derive(Clone, Copy, Debug)]
struct Seed {
    x: f64,
    y: f64,
    weight: f64,
    target_area_px: f64,
}

/// Seeds bucketed on a square grid for neighbour queries.
struct SeedGrid {
    x0: f64,
    y0: f64,
    bucket_px: f64,
    nx: usize,
    ny: usize,
    buckets: Vec<Vec<u32>>,
}

impl SeedGrid {
    fn new(x0: f64, y0: f64, width_px: f64, height_px: f64, bucket_px: f64) -> Self {
        let nx = (width_px / bucket_px).ceil().max(1.0) as usize;
        let ny = (height_px / bucket_px).ceil().max(1.0) as usize;
        Self {
            x0,
            y0,
            bucket_px,
            nx,
            ny,
            buckets: vec![Vec::new(); nx * ny],
        }
    }

    fn bucket_of(&self, x: f64, y: f64) -> (usize, usize) {
        let bx = ((x - self.x0) / self.bucket_px)
            .floor()
            .clamp(0.0, (self.nx - 1) as f64);
        let by = ((y - self.y0) / self.bucket_px)
            .floor()
            .clamp(0.0, (self.ny - 1) as f64);
        (bx as usize, by as usize)
    }

    fn insert(&mut self, index: u32, x: f64, y: f64) {
        let (bx, by) = self.bucket_of(x, y);
        self.buckets[by * self.nx + bx].push(index);
    }

    /// Calls `f` with every seed in the 3×3 buckets around `(x, y)`.
    fn for_each_near(&self, x: f64, y: f64, mut f: impl FnMut(u32)) {
        let (bx, by) = self.bucket_of(x, y);
        for ny in by.saturating_sub(1)..=(by + 1).min(self.ny - 1) {
            for nx in bx.saturating_sub(1)..=(bx + 1).min(self.nx - 1) {
                self.buckets[ny * self.nx + nx].iter().for_each(|&i| f(i));
            }
        }
    }

    /// The seed with the least power distance to `(x, y)` among the nearby ones.
    fn owner(&self, seeds: &[Seed], x: f64, y: f64) -> Option<u32> {
        let mut best = (f64::INFINITY, None);
        self.for_each_near(x, y, |i| {
            let s = &seeds[i as usize];
            let power = (x - s.x).powi(2) + (y - s.y).powi(2) - s.weight;
            if power < best.0 {
                best = (power, Some(i));
            }
        });
        best.1
    }
}

/// A cell's extent from the layout raster: centroid, area and pixel bounding box (inclusive,
/// clipped to the image; empty when `x_max < x_min`).
#[derive(Clone, Copy, Debug)]
struct CellExtent {
    centroid: (f64, f64),
    area_px: f64,
    x_min: usize,
    x_max: usize,
    y_min: usize,
    y_max: usize,
}

/// The power-diagram layout of the cells over the image plus a margin.
struct Layout {
    seeds: Vec<Seed>,
    extents: Vec<CellExtent>,
    grid: SeedGrid,
}

impl Layout {
    /// Places and relaxes seeds; `pad_px` widens each bounding box (warp, membrane, gap).
    fn new(
        p: &TissueParams,
        width: usize,
        height: usize,
        um_per_px: f64,
        pad_px: f64,
        rng: &mut SimRng,
    ) -> Self {
        let r_min = 0.5 * p.cell_diameter_min_um / um_per_px;
        let r_max = 0.5 * p.cell_diameter_max_um / um_per_px;
        let margin = 2.0 * r_max + pad_px;
        let (x0, y0) = (-margin, -margin);
        let (dw, dh) = (width as f64 + 2.0 * margin, height as f64 + 2.0 * margin);

        // Target radii from a normal around the middle of the range, clamped to it, drawn until
        // they tile the domain, then scaled (by slightly less than 1) to tile it exactly.
        let inset = RANGE_INSET * (r_max - r_min);
        let (lo, hi) = (r_min + inset, r_max - inset);
        let mut radii = Vec::new();
        let mut total_area = 0.0;
        while total_area < dw * dh {
            let r = rng.gaussian(0.5 * (lo + hi), 0.25 * (hi - lo)).clamp(lo, hi);
            total_area += std::f64::consts::PI * r * r;
            radii.push(r);
        }
        let scale = (dw * dh / total_area).sqrt();
        // Largest first packs best.
        radii.sort_by(|a, b| b.total_cmp(a));

        let bucket = 2.0 * r_max.max(1.0);
        let mut grid = SeedGrid::new(x0, y0, dw, dh, bucket);
        let mut seeds: Vec<Seed> = Vec::with_capacity(radii.len());
        for r in radii {
            let r = r * scale;
            let mut best = (f64::NEG_INFINITY, 0.0, 0.0);
            for _ in 0..PLACEMENT_TRIES {
                let (x, y) = (rng.range(x0, x0 + dw), rng.range(y0, y0 + dh));
                let mut clearance = f64::INFINITY;
                grid.for_each_near(x, y, |j| {
                    let s = &seeds[j as usize];
                    let gap = ((x - s.x).powi(2) + (y - s.y).powi(2)).sqrt() / (r + s.weight.sqrt());
                    clearance = clearance.min(gap);
                });
                if clearance > best.0 {
                    best = (clearance, x, y);
                }
                if clearance >= PACKING {
                    break;
                }
            }
            grid.insert(seeds.len() as u32, best.1, best.2);
            let target_area_px = std::f64::consts::PI * r * r;
            seeds.push(Seed {
                x: best.1,
                y: best.2,
                weight: r * r,
                target_area_px,
            });
        }

        let step = (LAYOUT_STEP_FRACTION * r_min).max(1.0);
        let raster = Raster {
            x0,
            y0,
            nx: (dw / step).ceil() as usize,
            ny: (dh / step).ceil() as usize,
            step,
        };
        for _ in 0..p.lloyd_iterations {
            let stats = raster.cell_stats(&grid, &seeds);
            for (seed, st) in seeds.iter_mut().zip(&stats) {
                if st.area > 0.0 {
                    seed.x += LLOYD_RELAX * (st.sum_x / st.area - seed.x);
                    seed.y += LLOYD_RELAX * (st.sum_y / st.area - seed.y);
                }
                seed.weight += AREA_GAIN * 2.0 * (seed.target_area_px - st.area) / std::f64::consts::PI;
            }
            grid = SeedGrid::new(x0, y0, dw, dh, bucket);
            for (i, s) in seeds.iter().enumerate() {
                grid.insert(i as u32, s.x, s.y);
            }
        }

        let stats = raster.cell_stats(&grid, &seeds);
        let clip = |v: f64, n: usize| v.clamp(0.0, n as f64 - 1.0) as usize;
        let extents = stats
            .iter()
            .map(|st| {
                let area = st.area.max(f64::MIN_POSITIVE);
                let pad = step + pad_px;
                let (ax, bx) = (st.x_min - pad, st.x_max + pad);
                let (ay, by) = (st.y_min - pad, st.y_max + pad);
                let visible =
                    st.area > 0.0 && bx >= 0.0 && by >= 0.0 && ax < width as f64 && ay < height as f64;
                CellExtent {
                    centroid: (st.sum_x / area, st.sum_y / area),
                    area_px: st.area,
                    x_min: if visible { clip(ax, width) } else { 1 },
                    x_max: if visible { clip(bx, width) } else { 0 },
                    y_min: clip(ay, height),
                    y_max: clip(by, height),
                }
            })
            .collect();
        Self { seeds, extents, grid }
    }
}

/// Area, first moments and extent of one cell on the layout raster.
#[derive(Clone, Copy)]
struct CellStats {
    area: f64,
    sum_x: f64,
    sum_y: f64,
    x_min: f64,
    x_max: f64,
    y_min: f64,
    y_max: f64,
}

/// The coarse sampling grid of the layout.
struct Raster {
    x0: f64,
    y0: f64,
    nx: usize,
    ny: usize,
    step: f64,
}

impl Raster {
    fn cell_stats(&self, grid: &SeedGrid, seeds: &[Seed]) -> Vec<CellStats> {
        let empty = CellStats {
            area: 0.0,
            sum_x: 0.0,
            sum_y: 0.0,
            x_min: f64::INFINITY,
            x_max: f64::NEG_INFINITY,
            y_min: f64::INFINITY,
            y_max: f64::NEG_INFINITY,
        };
        let mut stats = vec![empty; seeds.len()];
        let cell_area = self.step * self.step;
        for gy in 0..self.ny {
            let y = self.y0 + (gy as f64 + 0.5) * self.step;
            for gx in 0..self.nx {
                let x = self.x0 + (gx as f64 + 0.5) * self.step;
                if let Some(i) = grid.owner(seeds, x, y) {
                    let st = &mut stats[i as usize];
                    st.area += cell_area;
                    st.sum_x += cell_area * x;
                    st.sum_y += cell_area * y;
                    st.x_min = st.x_min.min(x);
                    st.x_max = st.x_max.max(x);
                    st.y_min = st.y_min.min(y);
                    st.y_max = st.y_max.max(y);
                }
            }
        }
        stats
    }
}

/// Per-pixel power-diagram partition: owner and distances to the two nearest borders.
struct Partition {
    owner: Vec<u32>,
    /// Distance to the nearest border (in warped coordinates), px; infinite if none nearby.
    d1: Vec<f32>,
    /// Distance to the second-nearest border, px.
    d2: Vec<f32>,
    /// The neighbours across those borders.
    j1: Vec<u32>,
    j2: Vec<u32>,
}

const NO_CELL: u32 = u32::MAX;

// One index addresses seven parallel per-pixel buffers; zipped iterators would obscure that.
#[allow(clippy::needless_range_loop)]
fn partition(
    layout: &Layout,
    width: usize,
    height: usize,
    warp: &(CoarseField, CoarseField),
    amp_px: f64,
) -> Partition {
    let n = width * height;
    let amp = amp_px as f32;
    let mut qx = warp.0.upsample(width, height);
    let mut qy = warp.1.upsample(width, height);
    for (idx, (wx, wy)) in qx.iter_mut().zip(qy.iter_mut()).enumerate() {
        *wx = (idx % width) as f32 + amp * (2.0 * *wx - 1.0);
        *wy = (idx / width) as f32 + amp * (2.0 * *wy - 1.0);
    }
    let power = |i: u32, idx: usize| {
        let s = &layout.seeds[i as usize];
        let (dx, dy) = (qx[idx] - s.x as f32, qy[idx] - s.y as f32);
        dx * dx + dy * dy - s.weight as f32
    };
    let mut best = vec![f32::INFINITY; n];
    let mut owner = vec![NO_CELL; n];
    for (i, e) in layout.extents.iter().enumerate() {
        for y in e.y_min..=e.y_max {
            for idx in y * width + e.x_min..=y * width + e.x_max {
                let pd = power(i as u32, idx);
                if pd < best[idx] {
                    best[idx] = pd;
                    owner[idx] = i as u32;
                }
            }
        }
    }
    // Pixels that no bounding box covered (rare: a sliver the coarse raster missed).
    for idx in 0..n {
        if owner[idx] == NO_CELL {
            if let Some(i) = layout
                .grid
                .owner(&layout.seeds, f64::from(qx[idx]), f64::from(qy[idx]))
            {
                owner[idx] = i;
                best[idx] = power(i, idx);
            }
        }
    }
    let mut part = Partition {
        owner,
        d1: vec![f32::INFINITY; n],
        d2: vec![f32::INFINITY; n],
        j1: vec![NO_CELL; n],
        j2: vec![NO_CELL; n],
    };
    for (j, e) in layout.extents.iter().enumerate() {
        let sj = &layout.seeds[j];
        // Neighbouring pixels mostly share an owner: cache the seed separation.
        let mut cached = (NO_CELL, 1.0f32);
        for y in e.y_min..=e.y_max {
            for idx in y * width + e.x_min..=y * width + e.x_max {
                let o = part.owner[idx];
                if o == j as u32 || o == NO_CELL {
                    continue;
                }
                if cached.0 != o {
                    let so = &layout.seeds[o as usize];
                    cached = (o, ((sj.x - so.x).hypot(sj.y - so.y) as f32).max(1e-3));
                }
                let sep = cached.1;
                // Distance to the power bisector: (pd_j - pd_o) / (2 |s_j - s_o|).
                let d = (power(j as u32, idx) - best[idx]) / (2.0 * sep);
                if d < part.d1[idx] {
                    part.d2[idx] = part.d1[idx];
                    part.j2[idx] = part.j1[idx];
                    part.d1[idx] = d;
                    part.j1[idx] = j as u32;
                } else if d < part.d2[idx] {
                    part.d2[idx] = d;
                    part.j2[idx] = j as u32;
                }
            }
        }
    }
    part
}

/// One cell's stains and texture.
struct CellLook {
    eosin_od: f64,
    haematoxylin_od: f64,
    membrane_eosin_od: f64,
    /// Direction and elongation of the fibrous texture, and where in the tile it starts.
    texture_cos: f64,
    texture_sin: f64,
    texture_stretch: f64,
    texture_offset: (i64, i64),
    nucleus: Option<Nucleus>,
}

/// An irregular elliptical nucleus, optionally with a nucleolus.
struct Nucleus {
    centre: (f64, f64),
    cos_angle: f64,
    sin_angle: f64,
    semi_major_px: f64,
    semi_minor_px: f64,
    outline: Outline,
    haematoxylin_od: f64,
    /// How clumped the chromatin is, relative to the scene's `chromatin_strength`.
    chromatin_gain: f64,
    /// Centre and radius, px.
    nucleolus: Option<(f64, f64, f64)>,
}

impl CellLook {
    fn random(p: &TissueParams, extent: &CellExtent, um_per_px: f64, rng: &mut SimRng) -> Self {
        // A common factor (section thickness, fixation) and a per-stain factor.
        let common = (p.stain_variation * rng.normal()).exp();
        let eosin = common * (0.7 * p.stain_variation * rng.normal()).exp();
        let haem = common * (0.7 * p.stain_variation * rng.normal()).exp();
        let angle = rng.range(0.0, std::f64::consts::PI);
        let cell_radius_px = (extent.area_px / std::f64::consts::PI).sqrt();
        let offset_tile = |rng: &mut SimRng| rng.below(TILE_SIZE as u64) as i64;
        let texture_offset = (offset_tile(rng), offset_tile(rng));
        let nucleus = if rng.uniform() < p.anucleate_fraction {
            None
        } else {
            let diameter_px =
                2.0 * cell_radius_px * rng.range(p.nucleus_fraction_min, p.nucleus_fraction_max);
            let aspect = rng.range(1.0, p.nucleus_aspect_max).sqrt();
            let offset_px = p.nucleus_offset_fraction * cell_radius_px * rng.uniform().sqrt();
            let offset_angle = rng.range(0.0, std::f64::consts::TAU);
            let axis_angle = rng.range(0.0, std::f64::consts::PI);
            let centre = (
                extent.centroid.0 + offset_px * offset_angle.cos(),
                extent.centroid.1 + offset_px * offset_angle.sin(),
            );
            let nucleolus = (rng.uniform() < p.nucleolus_fraction).then(|| {
                let r = 0.5 * rng.range(NUCLEOLUS_DIAMETER_UM.0, NUCLEOLUS_DIAMETER_UM.1) / um_per_px;
                let (d, a) = (
                    0.3 * diameter_px * 0.5 * rng.uniform(),
                    rng.range(0.0, std::f64::consts::TAU),
                );
                (centre.0 + d * a.cos(), centre.1 + d * a.sin(), r)
            });
            Some(Nucleus {
                centre,
                cos_angle: axis_angle.cos(),
                sin_angle: axis_angle.sin(),
                semi_major_px: 0.5 * diameter_px * aspect,
                semi_minor_px: 0.5 * diameter_px / aspect,
                outline: Outline::random(rng, p.nucleus_irregularity),
                haematoxylin_od: p.haematoxylin_nucleus_od * haem * (0.25 * rng.normal()).exp(),
                chromatin_gain: rng.range(0.5, 1.5),
                nucleolus,
            })
        };
        Self {
            eosin_od: p.eosin_cytoplasm_od * eosin,
            haematoxylin_od: p.haematoxylin_cytoplasm_od * haem,
            membrane_eosin_od: p.eosin_membrane_od * eosin,
            texture_cos: angle.cos(),
            texture_sin: angle.sin(),
            texture_stretch: rng.range(1.0, 3.0),
            texture_offset,
            nucleus,
        }
    }
}

/// Per-pixel rendering state: stain densities and the label before cleanup.
struct Canvas {
    haematoxylin: Vec<f32>,
    eosin: Vec<f32>,
    labels: Vec<u32>,
    /// Signed distance from the membrane centre line into the cytoplasm, px.
    inner_px: Vec<f32>,
    nucleus: Vec<bool>,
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
    let layout = Layout::new(p, width, height, um_per_px, pad_px, rng);
    let (w, h) = (width as f64, height as f64);
    let extent = 2.0 * w.hypot(h) + 4.0 * pad_px;

    let warp_step = (0.25 * px(WARP_WAVELENGTH_UM)).max(1.0);
    let warp_noise = (
        Fbm::new(rng, extent, px(WARP_WAVELENGTH_UM), 2),
        Fbm::new(rng, extent, px(WARP_WAVELENGTH_UM), 2),
    );
    let warp = (
        CoarseField::new(w, h, warp_step, |x, y| warp_noise.0.sample(x, y)),
        CoarseField::new(w, h, warp_step, |x, y| warp_noise.1.sample(x, y)),
    );
    let part = partition(&layout, width, height, &warp, warp_px);

    // Tears: elongated noise along a random direction, plus sometimes a section edge (a ramp).
    let tear_noise = Fbm::new(rng, extent * TEAR_ELONGATION, px(TEAR_SCALE_UM), 3);
    let (tear_cos, tear_sin) = {
        let a = rng.range(0.0, std::f64::consts::PI);
        (a.cos(), a.sin())
    };
    let edge_gain = rng.range(0.0, 1.0) / w.hypot(h);
    let tear = CoarseField::new(w, h, (0.1 * px(TEAR_SCALE_UM)).max(1.0), |x, y| {
        let (u, v) = (x * tear_cos + y * tear_sin, -x * tear_sin + y * tear_cos);
        tear_noise.sample(u / TEAR_ELONGATION, v) + edge_gain * (u - 0.5 * w)
    });
    let tear_threshold = tear.quantile(1.0 - p.tissue_coverage) as f32;
    let stain_noise = Fbm::new(rng, extent, px(STAIN_SCALE_UM), 2);
    let stain = CoarseField::new(w, h, (0.1 * px(STAIN_SCALE_UM)).max(1.0), |x, y| {
        1.0 + p.stain_unevenness * (2.0 * stain_noise.sample(x, y) - 1.0)
    });
    let fine = Tile::new(rng, px(CYTOPLASM_GRAIN_UM), 3);
    let mottle = Tile::new(rng, px(MOTTLE_GRAIN_UM), 2);
    let chromatin = Tile::new(rng, px(CHROMATIN_GRAIN_UM), 2);
    let looks: Vec<CellLook> = layout
        .extents
        .iter()
        .map(|e| CellLook::random(p, e, um_per_px, rng))
        .collect();
    let gap_salt = rng.next_u64();
    let gap_between = |a: u32, b: u32| b != NO_CELL && pair_unit(gap_salt, a, b) < p.gap_fraction;

    let mut present = tear.upsample(width, height);
    for (idx, t) in present.iter_mut().enumerate() {
        // Fine mottle makes torn edges ragged; 1 = tissue, 0 = bare.
        let ragged = TEAR_RAGGEDNESS * mottle.at((idx % width) as i64 + 101, (idx / width) as i64);
        *t = if *t + ragged >= tear_threshold { 1.0 } else { 0.0 };
    }
    let mut area_in_view = vec![(0usize, 0usize); layout.seeds.len()];
    for (idx, &o) in part.owner.iter().enumerate() {
        if o != NO_CELL {
            area_in_view[o as usize].0 += 1;
            area_in_view[o as usize].1 += usize::from(present[idx] > 0.0);
        }
    }
    let lost: Vec<bool> = area_in_view
        .iter()
        .map(|&(all, kept)| (kept as f64) < MIN_TORN_FRACTION * all as f64)
        .collect();

    let stain_px = stain.upsample(width, height);
    let mut canvas = Canvas {
        haematoxylin: vec![0.0; n],
        eosin: vec![0.0; n],
        labels: vec![0; n],
        inner_px: vec![f32::NEG_INFINITY; n],
        nucleus: vec![false; n],
    };
    // Corner rounding radius; the membrane's peak coverage keeps its density for sub-pixel widths.
    let round_px = (0.75 * membrane_px).max(0.5);
    let (membrane_half_px, membrane_peak) = (0.5 * membrane_px + 0.5, membrane_px.min(1.0));
    for idx in 0..n {
        let o = part.owner[idx];
        if o == NO_CELL || present[idx] == 0.0 || lost[o as usize] {
            continue;
        }
        let (x, y) = ((idx % width) as i64, (idx / width) as i64);
        // Retraction gaps taper and vary along a border; their width depends on position only,
        // so both cells of a border agree.
        let half_gap = half_gap_px * 2.0 * smoothstep(-1.5, 1.5, f64::from(mottle.at(x + 37, y + 291)));
        let (d1, d2) = (f64::from(part.d1[idx]), f64::from(part.d2[idx]));
        let (g1, g2) = (gap_between(o, part.j1[idx]), gap_between(o, part.j2[idx]));
        if (g1 && d1 < half_gap) || (g2 && d2 < half_gap) {
            continue;
        }
        // Distance from each border's membrane centre line: on the bisector, or just inside the
        // gap edge when the border is split; a soft minimum of the two rounds the corners.
        let shift = |gap: bool| if gap { half_gap + 0.5 * membrane_px } else { 0.0 };
        let (e1, e2) = (d1 - shift(g1), d2 - shift(g2));
        // Far from a corner the soft minimum is e1 to within exp(-SOFTMIN_CUTOFF).
        let inner = if e2 - e1 < SOFTMIN_CUTOFF * round_px {
            e1 - round_px * (1.0 + ((e1 - e2) / round_px).exp()).ln()
        } else {
            e1
        };
        let membrane_profile = (1.0 - (inner / membrane_half_px).powi(2)).max(0.0);
        let membrane_strength = (1.0 + MEMBRANE_VARIATION * f64::from(mottle.at(x + 503, y + 17))).max(0.0);
        let membrane = membrane_profile * membrane_peak * membrane_strength;
        let look = &looks[o as usize];
        let (xf, yf) = (x as f64, y as f64);
        let u = (xf * look.texture_cos + yf * look.texture_sin) as i64;
        let v = ((yf * look.texture_cos - xf * look.texture_sin) * look.texture_stretch) as i64;
        let fibres = f64::from(fine.at(u + look.texture_offset.0, v + look.texture_offset.1));
        let blotches = f64::from(mottle.at(x + look.texture_offset.1, y + look.texture_offset.0));
        let texture = FIBRE_WEIGHT * fibres + MOTTLE_WEIGHT * blotches;
        let s = f64::from(stain_px[idx]);
        let eosin = look.eosin_od * (1.0 + p.texture_strength * texture).max(0.1);
        canvas.eosin[idx] = (s * (eosin + (look.membrane_eosin_od - eosin).max(0.0) * membrane)) as f32;
        canvas.haematoxylin[idx] =
            (s * look.haematoxylin_od * (1.0 + (MEMBRANE_HAEMATOXYLIN_GAIN - 1.0) * membrane)) as f32;
        canvas.labels[idx] = o + 1;
        canvas.inner_px[idx] = inner as f32;
    }
    for (o, look) in looks.iter().enumerate() {
        if let Some(nucleus) = &look.nucleus {
            if !lost[o] && layout.extents[o].x_min <= layout.extents[o].x_max {
                paint_nucleus(
                    &mut canvas,
                    width,
                    height,
                    o as u32 + 1,
                    look,
                    nucleus,
                    &chromatin,
                    p,
                    membrane_px,
                );
            }
        }
    }

    let unit = |v: [f64; 3]| {
        let norm = v.iter().map(|c| c * c).sum::<f64>().sqrt();
        v.map(|c| (c / norm) as f32)
    };
    let (od_h, od_e) = (unit(HAEMATOXYLIN_OD_RGB), unit(EOSIN_OD_RGB));
    let mut transmittance_rgb = vec![0.0f32; 3 * n];
    for idx in 0..n {
        let (x, y) = ((idx % width) as i64, (idx / width) as i64);
        let mut neutral = p.paraffin_od as f32 * (1.0 + PARAFFIN_TEXTURE * fine.at(x + 211, y + 97));
        if canvas.labels[idx] != 0 {
            neutral += p.tissue_neutral_od as f32;
        }
        let (hd, ed) = (canvas.haematoxylin[idx], canvas.eosin[idx]);
        for c in 0..3 {
            let od = (hd * od_h[c] + ed * od_e[c] + neutral).clamp(0.0, MAX_OD);
            transmittance_rgb[3 * idx + c] = (-od).exp();
        }
    }

    let mut labels = canvas.labels;
    keep_largest_components(&mut labels, width, layout.seeds.len());
    let count = compact_labels(&mut labels, layout.seeds.len());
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

/// Paints one nucleus into the cytoplasm of cell `label` (never over its membrane).
#[allow(clippy::too_many_arguments)]
fn paint_nucleus(
    canvas: &mut Canvas,
    width: usize,
    height: usize,
    label: u32,
    look: &CellLook,
    nucleus: &Nucleus,
    chromatin: &Tile,
    p: &TissueParams,
    membrane_px: f64,
) {
    let reach = nucleus.semi_major_px * nucleus.outline.max_radius() + 2.0;
    let (cx, cy) = nucleus.centre;
    if cx + reach < 0.0 || cy + reach < 0.0 || cx - reach > width as f64 || cy - reach > height as f64 {
        return;
    }
    let clip = |v: f64, n: usize| v.clamp(0.0, n as f64 - 1.0) as usize;
    let mean_radius_px = (nucleus.semi_major_px * nucleus.semi_minor_px).sqrt();
    let eosin = NUCLEUS_EOSIN_FRACTION * look.eosin_od;
    // Clumped chromatin: granules where the texture is high, paler nucleoplasm between.
    let clumping = 0.5 * p.chromatin_strength * nucleus.chromatin_gain;
    for y in clip(cy - reach, height)..=clip(cy + reach, height) {
        for x in clip(cx - reach, width)..=clip(cx + reach, width) {
            let idx = y * width + x;
            if canvas.labels[idx] != label {
                continue;
            }
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            let u = (dx * nucleus.cos_angle + dy * nucleus.sin_angle) / nucleus.semi_major_px;
            let v = (dy * nucleus.cos_angle - dx * nucleus.sin_angle) / nucleus.semi_minor_px;
            let rho = u.hypot(v);
            let (c, s) = if rho > 1e-9 {
                (u / rho, v / rho)
            } else {
                (1.0, 0.0)
            };
            let relative = rho / nucleus.outline.radius(c, s);
            // One-pixel anti-aliased edge; fade out where the nucleus would reach the membrane.
            let inside = (f64::from(canvas.inner_px[idx]) - membrane_px + 0.5).clamp(0.0, 1.0);
            let alpha = ((1.0 - relative) * mean_radius_px + 0.5).clamp(0.0, 1.0) * inside;
            if alpha <= 0.0 {
                continue;
            }
            let grain = smoothstep(
                -0.8,
                1.6,
                f64::from(chromatin.at(x as i64, y as i64 + 7 * i64::from(label))),
            );
            let rim = 1.0 + NUCLEAR_RIM_GAIN * smoothstep(0.75, 1.0, relative);
            let mut haem = nucleus.haematoxylin_od * (1.0 - clumping + 2.0 * clumping * grain) * rim;
            let mut eosin_here = eosin;
            if let Some((nx, ny, nr)) = nucleus.nucleolus {
                let beta = ((1.0 - (x as f64 - nx).hypot(y as f64 - ny) / nr) * nr + 0.5).clamp(0.0, 1.0);
                haem += NUCLEOLUS_GAIN * nucleus.haematoxylin_od * beta;
                eosin_here += look.eosin_od * beta;
            }
            let (h0, e0) = (f64::from(canvas.haematoxylin[idx]), f64::from(canvas.eosin[idx]));
            canvas.haematoxylin[idx] = (h0 + (haem - h0) * alpha) as f32;
            canvas.eosin[idx] = (e0 + (eosin_here - e0) * alpha) as f32;
            canvas.nucleus[idx] = alpha >= 0.5;
        }
    }
}

fn smoothstep(edge0: f64, edge1: f64, x: f64) -> f64 {
    let t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A uniform number in `[0, 1)` for the unordered pair `{a, b}` (SplitMix64 finaliser), so both
/// cells agree on whether their shared border has a gap.
fn pair_unit(salt: u64, a: u32, b: u32) -> f64 {
    let (lo, hi) = (a.min(b), a.max(b));
    let mut z = salt ^ (u64::from(lo) << 32 | u64::from(hi));
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise on a periodic lattice of `nx × ny` nodes `spacing_px` apart, in `[0, 1]`.
pub(super) struct ValueNoise {
    values: Vec<f32>,
    nx: usize,
    ny: usize,
    inv_spacing: f64,
}

impl ValueNoise {
    pub(super) fn new(rng: &mut SimRng, nx: usize, ny: usize, spacing_px: f64) -> Self {
        let (nx, ny) = (nx.max(1), ny.max(1));
        let values = (0..nx * ny).map(|_| rng.uniform() as f32).collect();
        Self {
            values,
            nx,
            ny,
            inv_spacing: 1.0 / spacing_px,
        }
    }

    pub(super) fn sample(&self, x: f64, y: f64) -> f64 {
        let (fx, fy) = (x * self.inv_spacing, y * self.inv_spacing);
        let (x0, y0) = (fx.floor(), fy.floor());
        let (tx, ty) = (smoothstep(0.0, 1.0, fx - x0), smoothstep(0.0, 1.0, fy - y0));
        let ix = (x0 as i64).rem_euclid(self.nx as i64) as usize;
        let iy = (y0 as i64).rem_euclid(self.ny as i64) as usize;
        let (ix1, iy1) = ((ix + 1) % self.nx, (iy + 1) % self.ny);
        let at = |i: usize, j: usize| f64::from(self.values[j * self.nx + i]);
        let top = at(ix, iy) + (at(ix1, iy) - at(ix, iy)) * tx;
        let bottom = at(ix, iy1) + (at(ix1, iy1) - at(ix, iy1)) * tx;
        top + (bottom - top) * ty
    }
}

/// Fractal sum of value noise: octaves twice as fine at half the amplitude, in `[0, 1]`.
pub(super) struct Fbm {
    octaves: Vec<ValueNoise>,
}

impl Fbm {
    /// Noise with its coarsest nodes `spacing_px` apart, not repeating over `extent_px`.
    pub(super) fn new(rng: &mut SimRng, extent_px: f64, spacing_px: f64, octaves: usize) -> Self {
        let octaves = (0..octaves)
            .map(|k| {
                let spacing = (spacing_px / f64::from(1u32 << k)).max(1.0);
                let nodes = (extent_px / spacing).ceil() as usize + 2;
                ValueNoise::new(rng, nodes, nodes, spacing)
            })
            .collect();
        Self { octaves }
    }

    pub(super) fn sample(&self, x: f64, y: f64) -> f64 {
        let (mut sum, mut norm, mut amplitude) = (0.0, 0.0, 1.0);
        for octave in &self.octaves {
            sum += amplitude * octave.sample(x, y);
            norm += amplitude;
            amplitude *= 0.5;
        }
        sum / norm.max(f64::MIN_POSITIVE)
    }
}

/// A smooth field sampled every `step_px` over `[0, width] × [0, height]` and upsampled
/// bilinearly, so the per-pixel cost does not depend on how expensive the field is.
pub(super) struct CoarseField {
    values: Vec<f32>,
    nx: usize,
    ny: usize,
    inv_step: f64,
}

impl CoarseField {
    pub(super) fn new(width: f64, height: f64, step_px: f64, mut f: impl FnMut(f64, f64) -> f64) -> Self {
        let nx = (width / step_px).ceil() as usize + 2;
        let ny = (height / step_px).ceil() as usize + 2;
        let mut values = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                values.push(f(i as f64 * step_px, j as f64 * step_px) as f32);
            }
        }
        Self {
            values,
            nx,
            ny,
            inv_step: 1.0 / step_px,
        }
    }

    /// The field at every pixel of a `width × height` image, row-major.
    pub(super) fn upsample(&self, width: usize, height: usize) -> Vec<f32> {
        let limit = |n: usize| (n - 1) as f64 - 1e-6;
        let columns: Vec<(usize, f32)> = (0..width)
            .map(|x| {
                let fx = (x as f64 * self.inv_step).clamp(0.0, limit(self.nx));
                (fx as usize, (fx - fx.floor()) as f32)
            })
            .collect();
        let mut out = Vec::with_capacity(width * height);
        for y in 0..height {
            let fy = (y as f64 * self.inv_step).clamp(0.0, limit(self.ny));
            let (j, ty) = (fy as usize, (fy - fy.floor()) as f32);
            let (top, bottom) = (&self.values[j * self.nx..], &self.values[(j + 1) * self.nx..]);
            out.extend(columns.iter().map(|&(i, tx)| {
                let a = top[i] + (top[i + 1] - top[i]) * tx;
                let b = bottom[i] + (bottom[i + 1] - bottom[i]) * tx;
                a + (b - a) * ty
            }));
        }
        out
    }

    /// The value below which a fraction `q` of the samples lie (`-∞` for `q ≤ 0`).
    fn quantile(&self, q: f64) -> f64 {
        if q <= 0.0 {
            return f64::NEG_INFINITY;
        }
        let mut sorted = self.values.clone();
        sorted.sort_by(f32::total_cmp);
        let rank = ((q * sorted.len() as f64) as usize).min(sorted.len() - 1);
        f64::from(sorted[rank]) + if q >= 1.0 { 1.0 } else { 0.0 }
    }
}

/// A periodic `TILE_SIZE²` texture, zero mean and unit variance, read at integer pixels with
/// wrap-around: cheap fine texture without per-pixel noise evaluation.
pub(super) struct Tile {
    values: Vec<f32>,
}

impl Tile {
    /// Fractal noise with grain `grain_px` (the coarsest octave's node spacing).
    pub(super) fn new(rng: &mut SimRng, grain_px: f64, octaves: u32) -> Self {
        let mut values = vec![0.0f64; TILE_SIZE * TILE_SIZE];
        let mut amplitude = 1.0;
        for k in 0..octaves {
            // A whole number of nodes across the tile keeps it periodic.
            let nodes = (TILE_SIZE as f64 / grain_px * f64::from(1u32 << k))
                .round()
                .clamp(1.0, TILE_SIZE as f64) as usize;
            let noise = ValueNoise::new(rng, nodes, nodes, TILE_SIZE as f64 / nodes as f64);
            // Lattice cell and smoothed fraction per column, computed once per octave.
            let axis: Vec<(usize, usize, f64)> = (0..TILE_SIZE)
                .map(|i| {
                    let f = i as f64 * noise.inv_spacing;
                    let cell = f as usize % nodes;
                    (cell, (cell + 1) % nodes, smoothstep(0.0, 1.0, f - f.floor()))
                })
                .collect();
            for (y, row) in values.chunks_mut(TILE_SIZE).enumerate() {
                let (j0, j1, ty) = axis[y];
                let (top, bottom) = (&noise.values[j0 * nodes..], &noise.values[j1 * nodes..]);
                for (v, &(i0, i1, tx)) in row.iter_mut().zip(&axis) {
                    let a = f64::from(top[i0]) + f64::from(top[i1] - top[i0]) * tx;
                    let b = f64::from(bottom[i0]) + f64::from(bottom[i1] - bottom[i0]) * tx;
                    *v += amplitude * (a + (b - a) * ty);
                }
            }
            amplitude *= 0.5;
            if nodes == TILE_SIZE {
                break;
            }
        }
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64;
        let inv_sd = 1.0 / var.sqrt().max(1e-12);
        Self {
            values: values.iter().map(|v| ((v - mean) * inv_sd) as f32).collect(),
        }
    }

    #[inline]
    pub(super) fn at(&self, x: i64, y: i64) -> f32 {
        // Two's complement wrap: negative coordinates repeat the tile too.
        self.values[(y as usize & TILE_MASK) * TILE_SIZE + (x as usize & TILE_MASK)]
    }
}

/// An irregular closed outline `r(θ) = 1 + Σ_k a_k cos(kθ + φ_k)`, `k = 2..=6`.
pub(super) struct Outline {
    /// `(a_k cos φ_k, a_k sin φ_k)` for `k = 1..`; `k = 1` (a shift) is zero.
    harmonics: Vec<(f64, f64)>,
}

impl Outline {
    const HARMONICS: usize = 6;

    /// Harmonic amplitudes `amplitude · N(0,1) / k`: rougher at low orders, like real outlines.
    pub(super) fn random(rng: &mut SimRng, amplitude: f64) -> Self {
        let harmonics = (1..=Self::HARMONICS)
            .map(|k| {
                if k == 1 {
                    return (0.0, 0.0);
                }
                let a = amplitude * rng.normal() / k as f64;
                let phase = rng.range(0.0, std::f64::consts::TAU);
                (a * phase.cos(), a * phase.sin())
            })
            .collect();
        Self { harmonics }
    }

    /// Relative radius in the direction `(cos θ, sin θ)`; `kθ` by repeated angle addition.
    pub(super) fn radius(&self, cos: f64, sin: f64) -> f64 {
        let (mut ck, mut sk) = (cos, sin);
        let mut r = 1.0;
        for &(ac, as_) in &self.harmonics {
            r += ac * ck - as_ * sk;
            (ck, sk) = (ck * cos - sk * sin, sk * cos + ck * sin);
        }
        r.max(0.2)
    }

    /// An upper bound of [`Outline::radius`].
    pub(super) fn max_radius(&self) -> f64 {
        1.0 + self.harmonics.iter().map(|(c, s)| c.hypot(*s)).sum::<f64>()
    }
}

/// Keeps, for every label, only its largest 4-connected component; other fragments become 0.
///
/// Two-pass connected components with union–find over the left and upper neighbours.
fn keep_largest_components(labels: &mut [u32], width: usize, label_count: usize) {
    fn find(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let grand = parent[parent[i as usize] as usize];
            parent[i as usize] = grand;
            i = grand;
        }
        i
    }
    let mut component = vec![u32::MAX; labels.len()];
    let mut parent: Vec<u32> = Vec::new();
    for idx in 0..labels.len() {
        let label = labels[idx];
        if label == 0 {
            continue;
        }
        let left = (idx % width > 0 && labels[idx - 1] == label).then(|| component[idx - 1]);
        let up = (idx >= width && labels[idx - width] == label).then(|| component[idx - width]);
        component[idx] = match (left, up) {
            (Some(l), Some(u)) => {
                let (rl, ru) = (find(&mut parent, l), find(&mut parent, u));
                parent[rl.max(ru) as usize] = rl.min(ru);
                rl.min(ru)
            }
            (Some(c), None) | (None, Some(c)) => c,
            (None, None) => {
                parent.push(parent.len() as u32);
                parent.len() as u32 - 1
            }
        };
    }
    let mut size = vec![0usize; parent.len()];
    for c in component.iter_mut().filter(|c| **c != u32::MAX) {
        *c = find(&mut parent, *c);
        size[*c as usize] += 1;
    }
    let mut largest = vec![(u32::MAX, 0usize); label_count + 1];
    for (label, &c) in labels.iter().zip(&component) {
        if *label != 0 && size[c as usize] > largest[*label as usize].1 {
            largest[*label as usize] = (c, size[c as usize]);
        }
    }
    for (label, c) in labels.iter_mut().zip(&component) {
        if *label != 0 && *c != largest[*label as usize].0 {
            *label = 0;
        }
    }
}

/// Renumbers labels `1..=count` in order of first appearance (raster order); returns `count`.
fn compact_labels(labels: &mut [u32], label_count: usize) -> usize {
    let mut new_id = vec![0u32; label_count + 1];
    let mut count = 0u32;
    for label in labels.iter_mut().filter(|l| **l != 0) {
        if new_id[*label as usize] == 0 {
            count += 1;
            new_id[*label as usize] = count;
        }
        *label = new_id[*label as usize];
    }
    count as usize
}

/// Centroid, area, equivalent diameter and border contact of labels `1..=count`.
pub(super) fn cell_truths(
    labels: &[u32],
    width: usize,
    height: usize,
    count: usize,
    um_per_px: f64,
) -> Vec<CellTruth> {
    let mut sums = vec![(0.0f64, 0.0f64, 0usize, false); count + 1];
    for (idx, &label) in labels.iter().enumerate() {
        if label == 0 {
            continue;
        }
        let (x, y) = (idx % width, idx / width);
        let s = &mut sums[label as usize];
        s.0 += x as f64;
        s.1 += y as f64;
        s.2 += 1;
        s.3 |= x == 0 || y == 0 || x + 1 == width || y + 1 == height;
    }
    sums.iter()
        .enumerate()
        .skip(1)
        .map(|(id, &(sx, sy, area_px, touches_border))| {
            let area = area_px.max(1) as f64;
            CellTruth {
                id: id as u32,
                centroid_px: (sx / area, sy / area),
                area_px,
                diameter_um: 2.0 * (area_px as f64 / std::f64::consts::PI).sqrt() * um_per_px,
                touches_border,
            }
        })
        .collect()
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// The default 40x scene: 1280×1024 at 0.2 µm/px.
    fn scene(seed: u64, um_per_px: f64) -> (SpecimenImage, Vec<bool>) {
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

    /// Writes a binary PPM of the transmittance ×255 (the preview).
    pub(crate) fn write_ppm(path: &str, image: &SpecimenImage) {
        let mut bytes = format!("P6\n{} {}\n255\n", image.width, image.height).into_bytes();
        bytes.extend(
            image
                .transmittance_rgb
                .iter()
                .map(|t| (t.clamp(0.0, 1.0) * 255.0).round() as u8),
        );
        std::fs::write(path, bytes).unwrap();
    }

    #[test]
    #[ignore = "writes /tmp/tissue_preview.ppm for viewing"]
    fn preview() {
        write_ppm("/tmp/tissue_preview.ppm", &scene(1, 0.2).0);
        write_ppm("/tmp/tissue_preview_05.ppm", &scene(2, 0.5).0);
    }

    /// Per-pixel haematoxylin by colour deconvolution with the H, E and neutral vectors.
    fn haematoxylin(image: &SpecimenImage) -> Vec<f64> {
        let unit = |v: [f64; 3]| nalgebra::Vector3::from(v).normalize();
        let neutral = nalgebra::Vector3::new(1.0, 1.0, 1.0).normalize();
        let stains =
            nalgebra::Matrix3::from_columns(&[unit(HAEMATOXYLIN_OD_RGB), unit(EOSIN_OD_RGB), neutral]);
        let unmix = stains.try_inverse().unwrap();
        image
            .transmittance_rgb
            .chunks(3)
            .map(|t| (unmix * nalgebra::Vector3::from_fn(|c, _| -f64::from(t[c]).ln()))[0])
            .collect()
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
    fn diameters_are_within_the_range() {
        for (seed, um_per_px) in [(1, 0.2), (2, 0.2), (3, 0.5), (4, 0.5)] {
            let (image, _) = scene(seed, um_per_px);
            let inner: Vec<f64> = image
                .cells
                .iter()
                .filter(|c| !c.touches_border)
                .map(|c| c.diameter_um)
                .collect();
            let in_range = inner.iter().filter(|d| (20.0..=50.0).contains(*d)).count();
            assert!(inner.len() >= 15, "{} inner cells", inner.len());
            assert!(
                in_range as f64 >= 0.9 * inner.len() as f64,
                "{in_range} of {} in 20–50 µm",
                inner.len()
            );
        }
    }

    #[test]
    fn cells_touch_their_neighbours() {
        let p = TissueParams::default();
        let (image, _) = scene(1, 0.2);
        let (w, h) = (image.width as i64, image.height as i64);
        let reach = (2.0 * p.membrane_width_um / 0.2).ceil() as i64;
        let label = |x: i64, y: i64| image.labels[(y * w + x) as usize];
        let (mut edge, mut touching) = (0, 0);
        for y in reach..h - reach {
            for x in reach..w - reach {
                let l = label(x, y);
                if l == 0
                    || [(1, 0), (-1, 0), (0, 1), (0, -1)]
                        .iter()
                        .all(|(dx, dy)| label(x + dx, y + dy) == l)
                {
                    continue;
                }
                edge += 1;
                let near = (-reach..=reach)
                    .any(|dy| (-reach..=reach).any(|dx| ![0, l].contains(&label(x + dx, y + dy))));
                touching += usize::from(near);
            }
        }
        assert!(
            touching as f64 > 0.6 * edge as f64,
            "{touching} of {edge} border pixels touch another cell"
        );
    }

    #[test]
    fn nuclei_have_more_haematoxylin_than_cytoplasm() {
        let (image, nucleus) = scene(1, 0.2);
        let h = haematoxylin(&image);
        let mean = |want: bool| {
            let v: Vec<f64> = (0..h.len())
                .filter(|&i| image.labels[i] != 0 && nucleus[i] == want)
                .map(|i| h[i])
                .collect();
            (v.iter().sum::<f64>() / v.len() as f64, v.len())
        };
        let ((nuclear, n_nuclear), (cytoplasm, _)) = (mean(true), mean(false));
        assert!(n_nuclear > 0 && nuclear > 0.8 && cytoplasm < 0.2 && nuclear > 5.0 * cytoplasm);
    }

    #[test]
    fn colours_are_those_of_h_and_e() {
        let (image, nucleus) = scene(1, 0.2);
        assert!(image.transmittance_rgb.iter().all(|t| *t > 0.0 && *t <= 1.0));
        let mean = |select: &dyn Fn(usize) -> bool| {
            let mut sum = [0.0; 3];
            let mut count = 0.0;
            for i in (0..image.labels.len()).filter(|&i| select(i)) {
                (0..3).for_each(|c| sum[c] += f64::from(image.transmittance_rgb[3 * i + c]));
                count += 1.0;
            }
            sum.map(|s| s / count)
        };
        let cells = mean(&|i| image.labels[i] != 0);
        let nuclei = mean(&|i| image.labels[i] != 0 && nucleus[i]);
        assert!(
            cells[0] > cells[1] && cells[2] > cells[1],
            "cells not pink: {cells:?}"
        );
        assert!(nuclei[2] >= nuclei[0], "nuclei not blue-purple: {nuclei:?}");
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
