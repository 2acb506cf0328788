//! The embryo's interior: a yolk sphere (darker where it is thicker) with granular texture and a
//! lighter blastoderm cap of faintly outlined cells, as a transmittance image over a fixed box.
//!
//! Drawn once per scene in image coordinates; the deformation only changes which of it is
//! inside the membrane.

use super::render::Rect;
use crate::rng::SimRng;

/// Transmittance through the centre and just inside the rim of the yolk (medium = 1): about
/// 120/190 grey on average, darker where the sphere is thicker.
const YOLK_CENTRE: f64 = 0.56;
const YOLK_EDGE: f64 = 0.72;
/// Relative amplitude of the fine mottling.
const MOTTLE_AMPLITUDE: f64 = 0.09;
/// Mottling lattice spacing, px.
const MOTTLE_GRAIN_PX: f64 = 3.0;
/// Yolk granules per px² of the disc, their radius range (px) and contrast range.
const GRANULE_DENSITY: f64 = 0.035;
const GRANULE_RADIUS_PX: [f64; 2] = [0.7, 2.2];
const GRANULE_CONTRAST: [f64; 2] = [-0.25, 0.1];
/// The blastoderm cap: where the position along the cap direction exceeds this fraction of r.
const CAP_START_FRACTION: f64 = 0.45;
const CAP_LIGHTENING: f64 = 0.12;
/// Cells in the cap per px² and the darkening of their outlines.
const CAP_CELL_DENSITY: f64 = 0.006;
const CAP_OUTLINE_DARKENING: f64 = 0.08;

/// Smooth value noise on a lattice over `[0, w] × [0, h]`, in `[0, 1]`.
pub(super) struct ValueNoise {
    values: Vec<f32>,
    nx: usize,
    inv_spacing: f64,
}

impl ValueNoise {
    pub(super) fn new(rng: &mut SimRng, w: f64, h: f64, spacing_px: f64) -> Self {
        let nx = (w / spacing_px).ceil() as usize + 2;
        let ny = (h / spacing_px).ceil() as usize + 2;
        Self {
            values: (0..nx * ny).map(|_| rng.uniform() as f32).collect(),
            nx,
            inv_spacing: 1.0 / spacing_px,
        }
    }

    /// The noise at `(x, y)`, clamped to the lattice.
    pub(super) fn sample(&self, x: f64, y: f64) -> f64 {
        let ny = self.values.len() / self.nx;
        let fx = (x * self.inv_spacing).clamp(0.0, (self.nx - 2) as f64);
        let fy = (y * self.inv_spacing).clamp(0.0, (ny - 2) as f64);
        let (i, j) = (fx as usize, fy as usize);
        let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
        let (tx, ty) = (smooth(fx - i as f64), smooth(fy - j as f64));
        let at = |i: usize, j: usize| f64::from(self.values[j * self.nx + i]);
        let top = at(i, j) + (at(i + 1, j) - at(i, j)) * tx;
        let bottom = at(i, j + 1) + (at(i + 1, j + 1) - at(i, j + 1)) * tx;
        top + (bottom - top) * ty
    }
}

/// The interior transmittance over `area` (row-major), for an embryo of radius `radius_px`
/// centred at `centre`.
pub(super) fn interior(area: Rect, centre: [f64; 2], radius_px: f64, rng: &mut SimRng) -> Vec<f32> {
    let (w, h) = (area.width(), area.height());
    let origin = [area.x0 as f64, area.y0 as f64];
    let mottle = ValueNoise::new(rng, w as f64, h as f64, MOTTLE_GRAIN_PX);
    let mottle_fine = ValueNoise::new(rng, w as f64, h as f64, MOTTLE_GRAIN_PX / 2.0);
    // The cap faces away from the injection side (the pipette enters the yolk).
    let cap_angle = rng.range(100.0f64.to_radians(), 260.0f64.to_radians());
    let cap_dir = [cap_angle.cos(), -cap_angle.sin()];
    let cap_area = 0.5 * radius_px * radius_px * std::f64::consts::PI * (1.0 - CAP_START_FRACTION);
    let cells: Vec<[f64; 2]> = (0..(cap_area * CAP_CELL_DENSITY).ceil() as usize)
        .map(|_| {
            let along = rng.range(CAP_START_FRACTION, 1.0) * radius_px;
            let across = rng.range(-1.0, 1.0) * radius_px;
            [
                centre[0] + along * cap_dir[0] - across * cap_dir[1],
                centre[1] + along * cap_dir[1] + across * cap_dir[0],
            ]
        })
        .collect();

    let mut out = vec![0.0f32; w * h];
    for (j, row) in out.chunks_exact_mut(w).enumerate() {
        for (i, t) in row.iter_mut().enumerate() {
            let (x, y) = (origin[0] + i as f64, origin[1] + j as f64);
            let (dx, dy) = (x - centre[0], y - centre[1]);
            let rho2 = (dx * dx + dy * dy) / (radius_px * radius_px);
            let thickness = (1.0 - rho2).max(0.0).sqrt();
            let mut value = YOLK_EDGE - (YOLK_EDGE - YOLK_CENTRE) * thickness;
            let noise =
                0.6 * mottle.sample(i as f64, j as f64) + 0.4 * mottle_fine.sample(i as f64, j as f64);
            let along = (dx * cap_dir[0] + dy * cap_dir[1]) / radius_px;
            let cap = smoothstep(CAP_START_FRACTION - 0.05, CAP_START_FRACTION + 0.08, along);
            value *= 1.0 + MOTTLE_AMPLITUDE * (1.0 - 0.5 * cap) * (2.0 * noise - 1.0);
            value *= 1.0 + CAP_LIGHTENING * cap;
            if cap > 0.0 {
                value *= 1.0 - CAP_OUTLINE_DARKENING * cap * cell_outline(&cells, x, y);
            }
            *t = value as f32;
        }
    }
    stamp_granules(&mut out, area, centre, radius_px, rng);
    out
}

fn smoothstep(edge0: f64, edge1: f64, x: f64) -> f64 {
    let t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// 1 on the boundary between the two nearest cell centres, falling to 0 a pixel away.
fn cell_outline(cells: &[[f64; 2]], x: f64, y: f64) -> f64 {
    let (mut d1, mut d2) = (f64::INFINITY, f64::INFINITY);
    for c in cells {
        let d = (c[0] - x).hypot(c[1] - y);
        if d < d1 {
            d2 = d1;
            d1 = d;
        } else if d < d2 {
            d2 = d;
        }
    }
    (1.0 - 0.5 * (d2 - d1)).clamp(0.0, 1.0)
}

/// Yolk granules: small soft discs, mostly darker, some brighter, multiplied in.
fn stamp_granules(out: &mut [f32], area: Rect, centre: [f64; 2], radius_px: f64, rng: &mut SimRng) {
    let count = (std::f64::consts::PI * radius_px * radius_px * GRANULE_DENSITY) as usize;
    let w = area.width();
    for _ in 0..count {
        // Uniform in the disc, a little inside the rim.
        let rho = radius_px * 0.97 * rng.uniform().sqrt();
        let phi = rng.range(0.0, std::f64::consts::TAU);
        let (gx, gy) = (centre[0] + rho * phi.cos(), centre[1] + rho * phi.sin());
        let radius = rng.range(GRANULE_RADIUS_PX[0], GRANULE_RADIUS_PX[1]);
        let contrast = rng.range(GRANULE_CONTRAST[0], GRANULE_CONTRAST[1]);
        let reach = radius.ceil() as i64 + 1;
        for y in gy.round() as i64 - reach..=gy.round() as i64 + reach {
            for x in gx.round() as i64 - reach..=gx.round() as i64 + reach {
                let Some(index) = area.index(x, y, w) else {
                    continue;
                };
                let d = ((x as f64 - gx).hypot(y as f64 - gy) / radius).min(1.0);
                let weight = (1.0 - d * d) * (1.0 - d * d);
                out[index] *= (1.0 + contrast * weight) as f32;
            }
        }
    }
}
