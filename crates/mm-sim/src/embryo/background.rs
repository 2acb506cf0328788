//! What does not move during an indentation run: the illumination, the medium with its debris,
//! and the holding pipette. Drawn once per scene.

use super::config::EmbryoConfig;
use super::shape::Body;
use crate::rng::SimRng;

/// Weight of the linear gradient against the vignette in the illumination field.
const GRADIENT_WEIGHT: f64 = 0.5;
/// Low-frequency blotches: how many, their size (px) and amplitude (in units of the
/// non-uniformity), centred in a ring between these fractions of the centre-to-corner distance
/// so that they shade the view without deciding the corner-to-centre contrast.
const BLOTCHES: usize = 3;
const BLOTCH_SIGMA_PX: [f64; 2] = [60.0, 140.0];
const BLOTCH_AMPLITUDE: f64 = 0.3;
const BLOTCH_RING: [f64; 2] = [0.3, 0.7];

/// Debris specks: count range, radius range (px), darkness range, and how far from the embryo
/// (in radii) and from the pipettes (px) they keep.
const DEBRIS_COUNT: [u64; 2] = [5, 12];
const DEBRIS_RADIUS_PX: [f64; 2] = [0.8, 2.6];
const DEBRIS_DARKNESS: [f64; 2] = [0.25, 0.7];
const DEBRIS_CLEAR_RADII: f64 = 1.8;
const DEBRIS_CLEAR_PIPETTE_PX: f64 = 12.0;

/// Holding pipette transmittance: lumen (a little darker than medium), wall body, and the
/// darker lines where the light is refracted at the wall's outer and inner surfaces.
const HOLDING_LUMEN: f64 = 0.9;
const HOLDING_WALL: f64 = 0.36;
const HOLDING_WALL_MIDDLE_LIFT: f64 = 0.2;
const HOLDING_OUTER_LINE: (f64, f64) = (0.18, 3.0);
const HOLDING_INNER_LINE: (f64, f64) = (0.12, 2.0);
/// Vertical subsamples per row when averaging a pipette's cross-section over a pixel.
pub(super) const PROFILE_SUBSAMPLES: usize = 8;

/// Grey level at transmittance 1 for every pixel: vignette, gradient and blotches.
pub(super) fn illumination(config: &EmbryoConfig, rng: &mut SimRng) -> Vec<f32> {
    let (w, h) = (config.camera.width_px as usize, config.camera.height_px as usize);
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let corner = cx.hypot(cy);
    let amplitude = config.illumination.non_uniformity;
    let grey = config.illumination.medium_grey;
    let gradient_angle = rng.range(0.0, std::f64::consts::TAU);
    let gradient = [gradient_angle.cos(), gradient_angle.sin()];
    let blotches: Vec<[f64; 4]> = (0..BLOTCHES)
        .map(|_| {
            let at = rng.range(0.0, std::f64::consts::TAU);
            let distance = rng.range(BLOTCH_RING[0], BLOTCH_RING[1]) * corner;
            let sigma = rng.range(BLOTCH_SIGMA_PX[0], BLOTCH_SIGMA_PX[1]);
            let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
            [
                cx + distance * at.cos(),
                cy + distance * at.sin(),
                sigma,
                sign * BLOTCH_AMPLITUDE,
            ]
        })
        .collect();
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let (u, v) = ((x as f64 - cx) / corner, (y as f64 - cy) / corner);
            // −1 at the corners, 0 at the centre; the gradient cancels over opposite corners.
            let mut field = -(u * u + v * v) + GRADIENT_WEIGHT * (u * gradient[0] + v * gradient[1]);
            for b in &blotches {
                let d2 = (x as f64 - b[0]).powi(2) + (y as f64 - b[1]).powi(2);
                field += b[3] * (-0.5 * d2 / (b[2] * b[2])).exp();
            }
            out.push((grey * (1.0 + amplitude * field)) as f32);
        }
    }
    out
}

/// The static transmittance: medium (1) with debris, and the holding pipette whose mouth meets
/// the embryo where its lumen edges touch the undeformed membrane.
pub(super) fn static_transmittance(config: &EmbryoConfig, body: &Body, rng: &mut SimRng) -> Vec<f32> {
    let (w, h) = (config.camera.width_px as usize, config.camera.height_px as usize);
    let mut t = vec![1.0f32; w * h];
    draw_debris(&mut t, w, h, config, body, rng);
    draw_holding_pipette(&mut t, w, h, config, body);
    t
}

fn draw_debris(t: &mut [f32], w: usize, h: usize, config: &EmbryoConfig, body: &Body, rng: &mut SimRng) {
    let upp = config.camera.um_per_px;
    let holding_half = config.pipettes.holding_outer_diameter_um / 2.0 / upp;
    let count = DEBRIS_COUNT[0] + rng.below(DEBRIS_COUNT[1] - DEBRIS_COUNT[0] + 1);
    let (cx, cy) = (body.centre.x, body.centre.y);
    let clear = |x: f64, y: f64| {
        let far_from_embryo = (x - cx).hypot(y - cy) > DEBRIS_CLEAR_RADII * body.radius_px;
        let off_holding = x > cx || (y - cy).abs() > holding_half + DEBRIS_CLEAR_PIPETTE_PX;
        let off_injection =
            x < cx || (y - body.axis_y_px).abs() > body.half_width_px + DEBRIS_CLEAR_PIPETTE_PX;
        far_from_embryo && off_holding && off_injection
    };
    let mut placed = 0;
    for _ in 0..count * 50 {
        if placed == count {
            break;
        }
        let (x, y) = (rng.range(4.0, w as f64 - 5.0), rng.range(4.0, h as f64 - 5.0));
        let radius = rng.range(DEBRIS_RADIUS_PX[0], DEBRIS_RADIUS_PX[1]);
        let darkness = rng.range(DEBRIS_DARKNESS[0], DEBRIS_DARKNESS[1]);
        if !clear(x, y) {
            continue;
        }
        placed += 1;
        let reach = radius.ceil() as i64 + 1;
        for py in (y.round() as i64 - reach).max(0)..=(y.round() as i64 + reach).min(h as i64 - 1) {
            for px in (x.round() as i64 - reach).max(0)..=(x.round() as i64 + reach).min(w as i64 - 1) {
                let d = ((px as f64 - x).hypot(py as f64 - y) / radius).min(1.0);
                let weight = (1.0 - d * d) * (1.0 - d * d);
                t[py as usize * w + px as usize] *= (1.0 - darkness * weight) as f32;
            }
        }
    }
}

/// A soft line of depth `depth` and half-width `half` centred at 0.
fn line(depth: f64, half: f64, offset: f64) -> f64 {
    let x = (offset / half).abs();
    if x >= 1.0 {
        0.0
    } else {
        depth * (0.5 + 0.5 * (std::f64::consts::PI * x).cos())
    }
}

/// Holding pipette cross-section at distance `q` (px) from its axis.
fn holding_profile(q: f64, inner: f64, outer: f64) -> f64 {
    if q > outer {
        1.0
    } else if q < inner {
        HOLDING_LUMEN - line(HOLDING_INNER_LINE.0, HOLDING_INNER_LINE.1, q - inner)
    } else {
        let middle = ((q - inner) / (outer - inner) * std::f64::consts::PI).sin();
        HOLDING_WALL + HOLDING_WALL_MIDDLE_LIFT * middle
            - line(HOLDING_OUTER_LINE.0, HOLDING_OUTER_LINE.1, q - outer)
            - line(HOLDING_INNER_LINE.0, HOLDING_INNER_LINE.1, q - inner)
    }
}

/// The mean of a cross-section profile over the pixel row centred `dy` px from the axis.
pub(super) fn row_average(profile: impl Fn(f64) -> f64, dy: f64) -> f64 {
    let sum: f64 = (0..PROFILE_SUBSAMPLES)
        .map(|k| profile((dy - 0.5 + (k as f64 + 0.5) / PROFILE_SUBSAMPLES as f64).abs()))
        .sum();
    sum / PROFILE_SUBSAMPLES as f64
}

fn draw_holding_pipette(t: &mut [f32], w: usize, h: usize, config: &EmbryoConfig, body: &Body) {
    let upp = config.camera.um_per_px;
    let outer = config.pipettes.holding_outer_diameter_um / 2.0 / upp;
    let inner = config.pipettes.holding_inner_diameter_um / 2.0 / upp;
    let r = body.radius_px;
    let mouth_x = body.centre.x - (r * r - inner * inner).sqrt();
    let axis = body.centre.y;
    let rows =
        ((axis - outer - 2.0).floor().max(0.0) as usize)..((axis + outer + 2.0).ceil() as usize).min(h);
    let columns = (mouth_x + 1.0).ceil().max(0.0) as usize;
    for y in rows {
        let profile = row_average(|q| holding_profile(q, inner, outer), y as f64 - axis);
        let row = &mut t[y * w..(y + 1) * w];
        for (x, value) in row.iter_mut().enumerate().take(columns.min(w)) {
            let coverage = (mouth_x - x as f64 + 0.5).clamp(0.0, 1.0);
            *value *= (1.0 + coverage * (profile - 1.0)) as f32;
        }
    }
}
