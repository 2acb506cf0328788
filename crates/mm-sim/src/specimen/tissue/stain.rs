//! Staining: each cell's look (stain densities, texture, nucleus), the per-pixel haematoxylin
//! and eosin densities of cytoplasm, membranes and nuclei, and the bright-field transmittance by
//! Beer–Lambert.
//!
//! Membranes follow the distances to the two nearest borders of the [`Partition`], rounded at the
//! corners by a soft minimum; paraffin gaps split a random share of the borders. This is the
//! *Colour* part of the tissue model.

use super::layout::{CellExtent, Partition, NO_CELL};
use super::tear::Section;
use super::{DensityFactors, TissueParams, EOSIN_OD_RGB, HAEMATOXYLIN_OD_RGB, HAEMOGLOBIN_OD_RGB};
use crate::rng::SimRng;
use crate::specimen::noise::{smoothstep, CoarseField, Fbm, Tile, TILE_SIZE};
use crate::specimen::outline::Outline;

/// Grain of cytoplasm texture (eosinophilic fibrils and granules).
pub(super) const CYTOPLASM_GRAIN_UM: f64 = 1.6;
/// Grain of chromatin (heterochromatin clumps).
pub(super) const CHROMATIN_GRAIN_UM: f64 = 0.8;
/// Grain of the blotchy variation of cytoplasm, membranes and gaps.
pub(super) const MOTTLE_GRAIN_UM: f64 = 5.0;
/// Weights of fibrils and blotches in the cytoplasm texture.
pub(super) const FIBRE_WEIGHT: f64 = 0.7;
pub(super) const MOTTLE_WEIGHT: f64 = 0.6;
/// Optical densities are capped here (T ≥ 4.5e-5, far below what a camera resolves) so that
/// extreme stains never underflow to T = 0.
const MAX_OD: f32 = 10.0;
/// Beyond this many rounding radii from a corner the soft minimum is skipped.
const SOFTMIN_CUTOFF: f64 = 8.0;
/// Relative variation of membrane staining along a border.
pub(super) const MEMBRANE_VARIATION: f64 = 0.4;
/// Relative variation of the paraffin's density (faint crystalline texture).
const PARAFFIN_TEXTURE: f32 = 0.15;
/// Scale of section-thickness and staining unevenness.
const STAIN_SCALE_UM: f64 = 90.0;
/// Haematoxylin in the membrane relative to the cytoplasm (membranes stain slightly purple).
pub(super) const MEMBRANE_HAEMATOXYLIN_GAIN: f64 = 3.0;
/// Eosin in the nucleus relative to the cytoplasm of its cell (real H&E nuclei deconvolve to
/// about as much eosin as haematoxylin: they are purple, not blue).
pub(super) const NUCLEUS_EOSIN_FRACTION: f64 = 1.3;
/// Darkening of the chromatin rim under the nuclear envelope.
pub(super) const NUCLEAR_RIM_GAIN: f64 = 0.4;
pub(super) const NUCLEOLUS_DIAMETER_UM: (f64, f64) = (1.5, 3.0);
/// Extra haematoxylin of a nucleolus relative to its nucleus.
pub(super) const NUCLEOLUS_GAIN: f64 = 0.8;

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
pub(super) struct Canvas {
    /// Haematoxylin optical density (before the scene's strength, balance and thickness).
    pub(super) haematoxylin: Vec<f32>,
    /// Eosin optical density (likewise).
    pub(super) eosin: Vec<f32>,
    /// Layers of tissue over the pixel, for its neutral density: 0 bare, 1 one section, 2 a
    /// fold; fractions for faint fibres and red cells.
    pub(super) tissue: Vec<f32>,
    /// Per pixel, the stained cell's index + 1, or 0; not yet cleaned up.
    pub(super) labels: Vec<u32>,
    /// Signed distance from the membrane centre line into the cytoplasm, px.
    inner_px: Vec<f32>,
    /// Pixels at least half covered by a nucleus.
    pub(super) nucleus: Vec<bool>,
    /// Haemoglobin optical density (red blood cells), along [`HAEMOGLOBIN_OD_RGB`].
    pub(super) haemoglobin: Vec<f32>,
    /// Coverage by red blood cells, `[0, 1]`.
    pub(super) red_cell: Vec<f32>,
    /// Pixels inside a fold.
    pub(super) fold: Vec<bool>,
}

impl Canvas {
    /// An unstained canvas of `n` pixels.
    pub(super) fn new(n: usize) -> Self {
        Self {
            haematoxylin: vec![0.0; n],
            eosin: vec![0.0; n],
            tissue: vec![0.0; n],
            labels: vec![0; n],
            inner_px: vec![f32::NEG_INFINITY; n],
            nucleus: vec![false; n],
            haemoglobin: vec![0.0; n],
            red_cell: vec![0.0; n],
            fold: vec![false; n],
        }
    }
}

/// Everything random about a scene's staining: the unevenness field, the textures and every
/// cell's look.
pub(super) struct Staining {
    stain: CoarseField,
    fine: Tile,
    mottle: Tile,
    chromatin: Tile,
    /// One per cell, in layout order.
    looks: Vec<CellLook>,
    gap_salt: u64,
    membrane_px: f64,
    half_gap_px: f64,
}

impl Staining {
    /// The staining of the cells `extents` on a `width × height` image at `um_per_px`; the
    /// unevenness does not repeat over `extent_px`.
    pub(super) fn random(
        p: &TissueParams,
        extents: &[CellExtent],
        width: usize,
        height: usize,
        um_per_px: f64,
        extent_px: f64,
        rng: &mut SimRng,
    ) -> Self {
        let px = |um: f64| um / um_per_px;
        let (w, h) = (width as f64, height as f64);
        let stain_noise = Fbm::new(rng, extent_px, px(STAIN_SCALE_UM), 2);
        let stain = CoarseField::new(w, h, (0.1 * px(STAIN_SCALE_UM)).max(1.0), |x, y| {
            1.0 + p.stain_unevenness * (2.0 * stain_noise.sample(x, y) - 1.0)
        });
        let fine = Tile::new(rng, px(CYTOPLASM_GRAIN_UM), 3);
        let mottle = Tile::new(rng, px(MOTTLE_GRAIN_UM), 2);
        let chromatin = Tile::new(rng, px(CHROMATIN_GRAIN_UM), 2);
        let looks: Vec<CellLook> = extents
            .iter()
            .map(|e| CellLook::random(p, e, um_per_px, rng))
            .collect();
        let gap_salt = rng.next_u64();
        Self {
            stain,
            fine,
            mottle,
            chromatin,
            looks,
            gap_salt,
            membrane_px: px(p.membrane_width_um),
            half_gap_px: 0.5 * px(p.gap_width_um),
        }
    }

    /// The blotchy texture of cytoplasm, membranes and gaps (it also makes torn edges ragged).
    pub(super) fn mottle(&self) -> &Tile {
        &self.mottle
    }

    /// Stains the intact `section` of the cells `part` (laid out as `extents`) on a
    /// `width × height` image: cytoplasm and membranes, then nuclei.
    pub(super) fn paint(
        &self,
        p: &TissueParams,
        extents: &[CellExtent],
        part: &Partition,
        section: &Section,
        width: usize,
        height: usize,
    ) -> Canvas {
        let n = width * height;
        let Self {
            stain,
            fine,
            mottle,
            chromatin,
            looks,
            ..
        } = self;
        let (gap_salt, membrane_px, half_gap_px) = (self.gap_salt, self.membrane_px, self.half_gap_px);
        let (present, lost) = (&section.present, &section.lost);
        let gap_between = |a: u32, b: u32| b != NO_CELL && pair_unit(gap_salt, a, b) < p.gap_fraction;

        let stain_px = stain.upsample(width, height);
        let mut canvas = Canvas::new(n);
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
            let membrane_strength =
                (1.0 + MEMBRANE_VARIATION * f64::from(mottle.at(x + 503, y + 17))).max(0.0);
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
            canvas.tissue[idx] = 1.0;
            canvas.inner_px[idx] = inner as f32;
        }
        for (o, look) in looks.iter().enumerate() {
            if let Some(nucleus) = &look.nucleus {
                if !lost[o] && extents[o].x_min <= extents[o].x_max {
                    paint_nucleus(
                        &mut canvas,
                        width,
                        height,
                        o as u32 + 1,
                        look,
                        nucleus,
                        chromatin,
                        p,
                        membrane_px,
                    );
                }
            }
        }
        canvas
    }

    /// The unevenness of section thickness and staining at every pixel (about 1).
    pub(super) fn unevenness(&self, width: usize, height: usize) -> Vec<f32> {
        self.stain.upsample(width, height)
    }

    /// The fine fibrous texture (grain [`CYTOPLASM_GRAIN_UM`]).
    pub(super) fn fine(&self) -> &Tile {
        &self.fine
    }

    /// The chromatin texture (grain [`CHROMATIN_GRAIN_UM`]).
    pub(super) fn chromatin(&self) -> &Tile {
        &self.chromatin
    }

    /// Bright-field transmittance of the stained `canvas` of a `width`-pixel-wide image,
    /// interleaved R, G, B: Beer–Lambert over haematoxylin, eosin and the neutral density, each
    /// stain's density times its factor in `factors` (strength, balance, thickness), the
    /// tissue's neutral density times the layers of tissue and the thickness factor.
    pub(super) fn transmittance(
        &self,
        p: &TissueParams,
        canvas: &Canvas,
        width: usize,
        factors: DensityFactors,
    ) -> Vec<f32> {
        let n = canvas.labels.len();
        let fine = &self.fine;
        let unit = |v: [f64; 3]| {
            let norm = v.iter().map(|c| c * c).sum::<f64>().sqrt();
            v.map(|c| (c / norm) as f32)
        };
        let (od_h, od_e, od_hb) = (
            unit(HAEMATOXYLIN_OD_RGB),
            unit(EOSIN_OD_RGB),
            unit(HAEMOGLOBIN_OD_RGB),
        );
        let mut transmittance_rgb = vec![0.0f32; 3 * n];
        for idx in 0..n {
            let (x, y) = ((idx % width) as i64, (idx / width) as i64);
            let mut neutral = p.paraffin_od as f32 * (1.0 + PARAFFIN_TEXTURE * fine.at(x + 211, y + 97));
            // Multiplying by factors of exactly 1 (the defaults) leaves every value as it was.
            neutral += p.tissue_neutral_od as f32 * (canvas.tissue[idx] * factors.tissue);
            let (hd, ed) = (
                canvas.haematoxylin[idx] * factors.haematoxylin,
                canvas.eosin[idx] * factors.eosin,
            );
            // Haemoglobin is the cells' own pigment: thickness scales it, the stains do not.
            let hb = canvas.haemoglobin[idx] * factors.tissue;
            for c in 0..3 {
                // Adding a zero haemoglobin density leaves the stained tissue as it was.
                let od = (hd * od_h[c] + ed * od_e[c] + neutral + hb * od_hb[c]).clamp(0.0, MAX_OD);
                transmittance_rgb[3 * idx + c] = (-od).exp();
            }
        }
        transmittance_rgb
    }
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

#[cfg(test)]
mod tests {
    use super::super::tests::scene;
    use super::*;
    use crate::specimen::SpecimenImage;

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
}
