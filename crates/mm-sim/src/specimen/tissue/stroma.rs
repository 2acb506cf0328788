//! Stroma: spindle cells aligned in wavy bundles, in eosin-rich fibres.
//!
//! A stream function `ψ(x, y) = v' + A·(n(u', v'/S) − ½)` over axes `(u', v')` turned to a
//! random direction, with `n` smooth value noise of node spacing half the bundle wavelength and
//! `S` a stretch that keeps neighbouring bundles in phase, sets the orientation field: fibres
//! and cells run along its level lines. Each cell is a spindle in the `(u', ψ)` chart
//! ([`Chart::Flow`]), so it bends with its bundle; its nucleus is elongated along it. Thin
//! broken clefts along the level lines split the fibres into bundles; cells keep out of them.

use super::bodies::{paint_bodies, Body, BodyLook, Chart, FlowCoords, NucleusPlace, Paints, Placer};
use super::layout::NO_CELL;
use super::stain::{Canvas, Staining};
use super::tear::Tears;
use super::TissueParams;
use crate::rng::SimRng;
use crate::specimen::noise::{smoothstep, CoarseField, Fbm};

/// The noise of the stream function varies this many times slower across the flow than along
/// it, so that neighbouring bundles wave together.
const ACROSS_STRETCH: f64 = 4.0;
/// Amplitude of the stream function per unit waviness, in node spacings of its noise.
const WAVE_GAIN: f64 = 1.0;
/// Bundles are about this far apart across the flow.
const BUNDLE_SPACING_UM: f64 = 45.0;
/// Width of the clefts between bundles.
const CLEFT_WIDTH_UM: f64 = 1.6;
/// Extra gap between two cells beyond their retraction clefts.
const CELL_GAP_UM: f64 = 0.8;
/// Spindle width profiles are drawn from this range (1 = parabolic, pointed ends).
const PROFILE: (f64, f64) = (0.75, 1.1);
/// A nucleus's half width as a fraction of its cell's, and its elongation.
const NUCLEUS_WIDTH_SHARE: (f64, f64) = (0.3, 0.5);
const NUCLEUS_ASPECT: (f64, f64) = (3.0, 5.0);
/// Fibres run along the flow: their texture is this much coarser along it than across.
const FIBRE_STRETCH: f64 = 6.0;
/// Haematoxylin of the fibres (collagen takes almost none).
const MATRIX_HAEMATOXYLIN_OD: f64 = 0.02;
/// Dart throwing gives up after this many tries per cell the target area holds.
const TRIES_PER_CELL: f64 = 40.0;

/// The flow field of the bundles.
struct Flow {
    cos0: f64,
    sin0: f64,
    noise: Fbm,
    amplitude_px: f64,
}

impl Flow {
    fn random(p: &TissueParams, um_per_px: f64, extent_px: f64, rng: &mut SimRng) -> Self {
        let spacing_px = 0.5 * p.bundle_wavelength_um / um_per_px;
        let noise = Fbm::new(rng, extent_px, spacing_px, 2);
        let angle = rng.range(0.0, std::f64::consts::PI);
        Self {
            cos0: angle.cos(),
            sin0: angle.sin(),
            noise,
            amplitude_px: p.bundle_waviness * WAVE_GAIN * spacing_px,
        }
    }

    fn along(&self, x: f64, y: f64) -> f64 {
        x * self.cos0 + y * self.sin0
    }

    /// The stream function.
    fn psi(&self, x: f64, y: f64) -> f64 {
        let (u, v) = (self.along(x, y), y * self.cos0 - x * self.sin0);
        v + self.amplitude_px * (self.noise.sample(u, v / ACROSS_STRETCH) - 0.5)
    }

    fn gradient(&self, x: f64, y: f64) -> (f64, f64) {
        (
            0.5 * (self.psi(x + 1.0, y) - self.psi(x - 1.0, y)),
            0.5 * (self.psi(x, y + 1.0) - self.psi(x, y - 1.0)),
        )
    }

    /// The unit tangent of the level line through `(x, y)`, pointing along `+u'`.
    fn tangent(&self, x: f64, y: f64) -> (f64, f64) {
        let (gx, gy) = self.gradient(x, y);
        let (tx, ty) = (gy, -gx);
        let norm = tx.hypot(ty).max(1e-12);
        let sign = if tx * self.cos0 + ty * self.sin0 >= 0.0 {
            1.0
        } else {
            -1.0
        };
        (sign * tx / norm, sign * ty / norm)
    }

    /// The chart at every pixel; the stream function is sampled every `step_px` and upsampled.
    fn coords(&self, width: usize, height: usize, step_px: f64) -> FlowCoords {
        let (w, h) = (width as f64, height as f64);
        let across = CoarseField::new(w, h, step_px, |x, y| self.psi(x, y)).upsample(width, height);
        let scale = CoarseField::new(w, h, step_px, |x, y| {
            let (gx, gy) = self.gradient(x, y);
            1.0 / gx.hypot(gy).max(0.2)
        })
        .upsample(width, height);
        let along = (0..width * height)
            .map(|i| self.along((i % width) as f64, (i / width) as f64) as f32)
            .collect();
        FlowCoords { along, across, scale }
    }

    /// The image box a spindle centred at `(x, y)` reaches: its centre line followed along the
    /// flow until `u'` has changed by `half_length`, widened by `margin`.
    fn bounds(&self, x: f64, y: f64, half_length: f64, margin: f64) -> (f64, f64, f64, f64) {
        let mut b = (x, y, x, y);
        let u0 = self.along(x, y);
        let step = (0.05 * half_length).max(1.0);
        for sign in [1.0, -1.0] {
            let (mut px, mut py) = (x, y);
            for _ in 0..(4.0 * half_length / step) as usize + 1 {
                if (self.along(px, py) - u0).abs() >= half_length {
                    break;
                }
                let (tx, ty) = self.tangent(px, py);
                (px, py) = (px + sign * step * tx, py + sign * step * ty);
                b = (b.0.min(px), b.1.min(py), b.2.max(px), b.3.max(py));
            }
        }
        (b.0 - margin, b.1 - margin, b.2 + margin, b.3 + margin)
    }
}

/// Paints a stroma section of `width × height` at `um_per_px`; `staining` gives the textures
/// and unevenness, `tears` the torn parts; the flow's noise does not repeat over `extent_px`.
/// Returns the canvas and the number of cell ids.
#[allow(clippy::too_many_arguments)]
pub(super) fn paint(
    p: &TissueParams,
    width: usize,
    height: usize,
    um_per_px: f64,
    extent_px: f64,
    staining: &Staining,
    tears: &Tears,
    rng: &mut SimRng,
) -> (Canvas, usize) {
    let n = width * height;
    let px = |um: f64| um / um_per_px;
    let flow = Flow::random(p, um_per_px, extent_px, rng);
    let coords = flow.coords(width, height, (0.05 * px(p.bundle_wavelength_um)).max(1.0));
    let mottle = staining.mottle();

    // Clefts between bundles: level lines of ψ every bundle spacing, broken along their length.
    let (spacing_px, half_cleft_px) = (px(BUNDLE_SPACING_UM), 0.5 * px(CLEFT_WIDTH_UM));
    // Per pixel, how open the cleft is (1 = clear), anti-aliased over a pixel.
    let cleft: Vec<f32> = (0..n)
        .map(|idx| {
            let (along, across) = (f64::from(coords.along[idx]), f64::from(coords.across[idx]));
            let wobble = 0.1 * mottle.sample(along / 8.0 + 71.0, across / 8.0);
            let s = across / spacing_px + wobble;
            let distance_px = (s - s.round()).abs() * spacing_px * f64::from(coords.scale[idx]);
            // Broken along its length, and of varying width.
            let opening = mottle.sample(along / 12.0 + 300.0, across / 12.0 + 300.0);
            let half = half_cleft_px * smoothstep(-0.4, 0.4, opening) * 1.5;
            (1.0 - smoothstep(half - 0.5, half + 0.5, distance_px)) as f32
        })
        .collect();

    let mut placer = Placer::new(width, height);
    placer.reserved = cleft.iter().map(|&c| c > 0.0).collect();
    let cleft_px = px(p.gap_width_um);
    let gap_px = cleft_px + px(CELL_GAP_UM);
    let (d_min, d_max) = (px(p.cell_diameter_min_um), px(p.cell_diameter_max_um));
    let target_px = p.stroma_cell_fraction * n as f64;
    let mean_area = std::f64::consts::PI * (0.25 * (d_min + d_max)).powi(2);
    let tries = (TRIES_PER_CELL * target_px / mean_area).ceil() as usize + 100;
    let mut looks = Vec::new();
    for _ in 0..tries {
        if placer.area_px as f64 >= target_px {
            break;
        }
        let diameter = rng
            .gaussian(0.5 * (d_min + d_max), 0.25 * (d_max - d_min))
            .clamp(d_min, d_max);
        let aspect = rng.range(p.spindle_aspect_min, p.spindle_aspect_max);
        let profile = rng.range(PROFILE.0, PROFILE.1);
        let area = std::f64::consts::PI * 0.25 * diameter * diameter;
        let half_width = Body::half_width_for(area, aspect, profile);
        let half_length = aspect * half_width;
        let margin = half_length;
        let (x, y) = (
            rng.range(-margin, width as f64 + margin),
            rng.range(-margin, height as f64 + margin),
        );
        let body = Body {
            chart: Chart::Flow {
                u0: flow.along(x, y),
                v0: flow.psi(x, y),
            },
            v0: 0.0,
            half_length,
            half_width,
            profile,
            bounds: flow.bounds(x, y, half_length, 1.5 * half_width + 2.0),
            centre: (x, y),
        };
        let nucleus_across = half_width * rng.range(NUCLEUS_WIDTH_SHARE.0, NUCLEUS_WIDTH_SHARE.1);
        let place = NucleusPlace {
            u: rng.range(-0.15, 0.15) * half_length,
            v: 0.0,
            semi_along: (nucleus_across * rng.range(NUCLEUS_ASPECT.0, NUCLEUS_ASPECT.1))
                .min(0.55 * half_length),
            semi_across: nucleus_across,
        };
        if placer.place(body, gap_px, &coords) {
            looks.push(BodyLook::random(p, place, cleft_px, um_per_px, rng));
        }
    }

    let owner: Vec<u32> = placer.owner.iter().map(|&o| o.wrapping_sub(1)).collect();
    debug_assert!(owner
        .iter()
        .all(|&o| o == NO_CELL || (o as usize) < placer.bodies.len()));
    let section = tears.section(width, height, mottle, &owner, placer.bodies.len());
    let stain = staining.unevenness(width, height);
    let (fine, chromatin) = (staining.fine(), staining.chromatin());

    // Fibres: the fine texture stretched along the flow, with thin brighter collagen lines.
    let mut canvas = Canvas::new(n);
    for idx in 0..n {
        let fibre_share = 1.0 - f64::from(cleft[idx]);
        if section.present[idx] == 0.0 || fibre_share == 0.0 {
            continue;
        }
        let (along, across) = (f64::from(coords.along[idx]), f64::from(coords.across[idx]));
        let (u, v) = (along / FIBRE_STRETCH, across);
        let fibres = fine.sample(u + 17.0, v + 5.0);
        let lines = smoothstep(0.6, 1.8, chromatin.sample(0.5 * u + 401.0, v + 99.0));
        let s = f64::from(stain[idx]);
        let s = s * fibre_share;
        canvas.eosin[idx] = (s * p.matrix_eosin_od * (0.8 + 0.3 * fibres + 0.6 * lines).max(0.2)) as f32;
        canvas.haematoxylin[idx] = (s * MATRIX_HAEMATOXYLIN_OD) as f32;
        canvas.tissue[idx] = fibre_share as f32;
    }
    let paints = Paints {
        fine,
        mottle,
        chromatin,
        stain: &stain,
        present: &section.present,
        flow: &coords,
        membrane_px: px(p.membrane_width_um),
    };
    paint_bodies(p, &placer, &looks, &section.lost, &paints, &mut canvas);
    (canvas, placer.bodies.len())
}
