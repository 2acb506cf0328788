//! Stages 3–5 of the silhouette refinement: the Harris seed, and the sub-pixel apex from the
//! current frame's darkening profile along the needle's axis.

use mm_core::{Point2, Px, Vector2};

use super::{Detection, MotionCueDetector, BACKGROUND_ONE, HALF_RES_AREA};
use crate::error::VisionError;
use crate::filters::Plane;
use crate::harris::{strongest_corner, PeakSearch};

/// Geometry of the silhouette profile, in px along (`s`, positive towards the tip) and across
/// (`q`) the axis.
const PROFILE_BEHIND_PX: f64 = 20.0;
const PROFILE_AHEAD_PX: f64 = 10.0;
const PROFILE_STEP_PX: f64 = 0.5;
const PROFILE_HALF_WIDTH_PX: i32 = 5;
/// The width line is fitted on `s ∈ [−20, −7]` px: far enough behind the apex that blur does
/// not bend it.
const LINE_FIT_END_PX: f64 = -7.0;
/// Samples at `s ≥ PROFILE_AHEAD_PX − FLOOR_SPAN_PX` measure the floor ahead of the apex.
const FLOOR_SPAN_PX: f64 = 4.0;
/// Samples at `s ∈ [−12, −8]` px measure the silhouette level behind the apex.
const LEVEL_SPAN_PX: (f64, f64) = (-12.0, -8.0);
/// A floor above this fraction of the level behind means the silhouette goes on: no apex here.
const MAX_FLOOR_FRACTION: f64 = 0.3;
/// The lateral centroid is taken over `s ∈ [s* − 8, s* − 1]` px.
const CENTROID_SPAN_PX: (f64, f64) = (-8.0, -1.0);
/// Fraction of the axis samples on the fit span whose background must have been seen: where
/// the needle has covered a pixel ever since the start, the background model holds the needle
/// itself, and the silhouette there is invisible.
const MIN_SEEN_FRACTION: f64 = 0.8;
/// A pixel's background counts as seen when its brightest value exceeds its darkest by this
/// fraction: it has been both covered and uncovered.
const SEEN_CONTRAST: f64 = 0.25;
/// Half-width, px, of the strip around the axis checked for a seen background.
const SEEN_CHECK_HALF_WIDTH_PX: i32 = 1;
/// Passes of the apex fit, each re-centred on the previous result.
const APEX_PASSES: usize = 2;
/// Largest distance (px) between the coarse tip and the refined apex.
const MAX_APEX_SHIFT_PX: f64 = 6.0;
/// Sample positions `s` are multiples of the step computed in floating point: span ends are
/// widened by this much so that a sample exactly on an end is included.
const GRID_EPSILON_PX: f64 = 1e-9;
const PROFILE_SAMPLES: usize = ((PROFILE_BEHIND_PX + PROFILE_AHEAD_PX) / PROFILE_STEP_PX) as usize + 1;
const PROFILE_COLUMNS: usize = 2 * PROFILE_HALF_WIDTH_PX as usize + 1;

/// Intensities and background sampled along the axis for the apex fit.
struct Profile {
    darkening: [[f64; PROFILE_COLUMNS]; PROFILE_SAMPLES],
    /// Fraction of the samples near the axis on the line-fit span with a seen background.
    seen_fraction: f64,
}

fn profile_s(index: usize) -> f64 {
    -PROFILE_BEHIND_PX + index as f64 * PROFILE_STEP_PX
}

fn median_of(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

/// Bilinear sample of a plane at `(x, y)`, clamped to the image.
fn bilinear<T: Copy + Default + Into<f64>>(plane: &Plane<T>, x: f64, y: f64) -> f64 {
    let (w, h) = (plane.width() as usize, plane.height() as usize);
    let xc = x.clamp(0.0, (w - 1) as f64);
    let yc = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (xc.floor() as usize, yc.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (xc - x0 as f64, yc - y0 as f64);
    let d = plane.as_slice();
    let at = |xx: usize, yy: usize| -> f64 { d[yy * w + xx].into() };
    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
    let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
    top * (1.0 - fy) + bottom * fy
}

impl MotionCueDetector {
    /// Stages 3–5.
    pub(super) fn silhouette(&mut self, thr: f32) -> Result<Option<Detection>, VisionError> {
        // Stage 3: Harris on the thresholded half-resolution energy, in place.
        for e in self.energy_half.as_mut_slice() {
            let above = *e - thr;
            *e = if above > 0.0 { above } else { 0.0 };
        }
        self.harris
            .response_f32_into(&self.energy_half.view(), &mut self.response)?;
        let search = PeakSearch::for_params(&self.config.harris, self.config.border_margin_px / 2);
        let Some(corner) = strongest_corner(&self.response, &search) else {
            return Ok(None);
        };
        // The blob is grown at half resolution too: it only needs to be good to a pixel or
        // two (the apex fit refines it), and it costs a quarter.
        let seed = (
            corner.position.x.round().max(0.0) as i64,
            corner.position.y.round().max(0.0) as i64,
        );
        self.diagnostics.seed = Some(Point2::new(2.0 * seed.0 as f64, 2.0 * seed.1 as f64));
        // Stage 4: the blob around the seed.
        let Some(start) = self.nearest_moving_pixel(seed) else {
            return Ok(None);
        };
        self.grow_blob(start)?;
        let blob_px = self.blob.len() * HALF_RES_AREA;
        self.diagnostics.blob_px = blob_px;
        if blob_px < self.config.min_blob_px as usize {
            return Ok(None);
        }
        let Some((coarse, direction)) = self.blob_extremity() else {
            return Ok(None);
        };
        let (coarse, direction) = self.refine_extremity(coarse, direction, thr)?;
        self.diagnostics.coarse_tip = Some(coarse);
        self.diagnostics.tip_direction = Some(Vector2::new(direction.0, direction.1));
        // Stage 5.
        Ok(self.apex(coarse, direction))
    }

    /// Samples the darkening `D = 1 − G / B` on the grid around `centre` along `u`.
    fn sample_profile(&self, centre: Point2<Px>, u: (f64, f64)) -> Profile {
        let n = (-u.1, u.0);
        let mut darkening = [[0.0; PROFILE_COLUMNS]; PROFILE_SAMPLES];
        let (mut checked, mut seen) = (0u32, 0u32);
        let (wh, hh) = (self.darkest_half.width(), self.darkest_half.height());
        for (i, row) in darkening.iter_mut().enumerate() {
            let s = profile_s(i);
            for (j, d) in row.iter_mut().enumerate() {
                let offset = j as i32 - PROFILE_HALF_WIDTH_PX;
                let q = f64::from(offset);
                let x = centre.x + s * u.0 + q * n.0;
                let y = centre.y + s * u.1 + q * n.1;
                let g = bilinear(&self.current, x, y);
                let b = bilinear(&self.background, x, y) / BACKGROUND_ONE;
                *d = (1.0 - g / b.max(1.0)).max(0.0);
                if s <= LINE_FIT_END_PX + GRID_EPSILON_PX && offset.abs() <= SEEN_CHECK_HALF_WIDTH_PX {
                    checked += 1;
                    let xh = ((x * 0.5).round().max(0.0) as u32).min(wh.saturating_sub(1));
                    let yh = ((y * 0.5).round().max(0.0) as u32).min(hh.saturating_sub(1));
                    let darkest = f64::from(self.darkest_half.get(xh, yh).unwrap_or(0));
                    seen += u32::from(b - darkest > SEEN_CONTRAST * b);
                }
            }
        }
        let seen_fraction = if checked > 0 {
            f64::from(seen) / f64::from(checked)
        } else {
            0.0
        };
        Profile {
            darkening,
            seen_fraction,
        }
    }

    /// Stage 5: the apex from the area of the silhouette's width profile.
    fn apex(&self, coarse: Point2<Px>, u: (f64, f64)) -> Option<Detection> {
        let n = (-u.1, u.0);
        let mut centre = coarse;
        let mut confidence = 0.0;
        for _ in 0..APEX_PASSES {
            let profile = self.sample_profile(centre, u);
            let (apex_s, lateral_q, quality) = fit_apex(&profile)?;
            confidence = quality;
            centre = Point2::new(
                centre.x + apex_s * u.0 + lateral_q * n.0,
                centre.y + apex_s * u.1 + lateral_q * n.1,
            );
        }
        if centre.distance(&coarse) > MAX_APEX_SHIFT_PX {
            return None;
        }
        Some(Detection {
            position: centre,
            confidence,
        })
    }
}

/// The area-preserving apex fit on one profile: returns the apex position along the axis
/// (`s*`, px from the profile centre), the lateral offset of the silhouette's centre (px) and
/// the quality in `[0, 1]`; `None` when the profile is not a tip.
fn fit_apex(profile: &Profile) -> Option<(f64, f64, f64)> {
    if profile.seen_fraction < MIN_SEEN_FRACTION {
        return None;
    }
    let mut width = [0.0; PROFILE_SAMPLES];
    for (w, row) in width.iter_mut().zip(profile.darkening.iter()) {
        *w = row.iter().sum();
    }
    let mut floor_samples = [0.0; PROFILE_SAMPLES];
    let mut level_samples = [0.0; PROFILE_SAMPLES];
    let (mut nf, mut nl) = (0, 0);
    for (i, &w) in width.iter().enumerate() {
        let s = profile_s(i);
        if s >= PROFILE_AHEAD_PX - FLOOR_SPAN_PX - GRID_EPSILON_PX {
            floor_samples[nf] = w;
            nf += 1;
        }
        if (LEVEL_SPAN_PX.0 - GRID_EPSILON_PX..=LEVEL_SPAN_PX.1 + GRID_EPSILON_PX).contains(&s) {
            level_samples[nl] = w;
            nl += 1;
        }
    }
    let floor = median_of(&mut floor_samples[..nf]);
    let level = median_of(&mut level_samples[..nl]);
    if level.is_nan() || level <= 0.0 || floor > MAX_FLOOR_FRACTION * level {
        return None;
    }
    for w in &mut width {
        *w -= floor;
    }
    // Least-squares line W = a + b·s on the fit span.
    let (mut n, mut ss, mut sss, mut sw, mut ssw, mut sww) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (i, &w) in width.iter().enumerate() {
        let s = profile_s(i);
        if s <= LINE_FIT_END_PX + GRID_EPSILON_PX {
            n += 1.0;
            ss += s;
            sss += s * s;
            sw += w;
            ssw += s * w;
            sww += w * w;
        }
    }
    let det = n * sss - ss * ss;
    if det <= 0.0 {
        return None;
    }
    let b = (n * ssw - ss * sw) / det;
    let a = (sw - b * ss) / n;
    // The silhouette must widen behind the apex (b < 0 as s grows towards the tip).
    if b.is_nan() || b >= 0.0 {
        return None;
    }
    let var_w = sww - sw * sw / n;
    let residual: f64 = width
        .iter()
        .enumerate()
        .filter(|(i, _)| profile_s(*i) <= LINE_FIT_END_PX + GRID_EPSILON_PX)
        .map(|(i, &w)| (w - (a + b * profile_s(i))).powi(2))
        .sum();
    let r_squared = if var_w > 0.0 { 1.0 - residual / var_w } else { 0.0 };
    // Area under the profile from the start of the fit span (trapezoid, open at the far end
    // where the profile is at the floor).
    let s_lo = -PROFILE_BEHIND_PX;
    let area = PROFILE_STEP_PX * (width.iter().sum::<f64>() - 0.5 * width[0]);
    // ∫_{s_lo}^{s*} (a + b s) ds = area  ⇔  (b/2) s*² + a s* − (a s_lo + (b/2) s_lo² + area) = 0.
    let qa = 0.5 * b;
    let qb = a;
    let qc = -(a * s_lo + 0.5 * b * s_lo * s_lo) - area;
    let disc = qb * qb - 4.0 * qa * qc;
    if disc < 0.0 {
        return None;
    }
    let root = disc.sqrt();
    // The physical root is the one before the line reaches zero: the smaller one.
    let apex_s = ((-qb + root) / (2.0 * qa)).min((-qb - root) / (2.0 * qa));
    if !(apex_s > s_lo && apex_s < PROFILE_AHEAD_PX) || a + b * apex_s <= 0.0 {
        return None;
    }
    // Lateral centre: centroid of the darkening just behind the apex.
    let (mut mass, mut moment) = (0.0, 0.0);
    for (i, row) in profile.darkening.iter().enumerate() {
        let s = profile_s(i);
        if s >= apex_s + CENTROID_SPAN_PX.0 && s <= apex_s + CENTROID_SPAN_PX.1 {
            for (j, &d) in row.iter().enumerate() {
                mass += d;
                moment += d * f64::from(j as i32 - PROFILE_HALF_WIDTH_PX);
            }
        }
    }
    let lateral = if mass > 0.0 { moment / mass } else { 0.0 };
    let quality = r_squared.clamp(0.0, 1.0) * (1.0 - floor / level).clamp(0.0, 1.0);
    Some((apex_s, lateral, quality))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apex_fit_of_an_ideal_wedge_profile() {
        // Width 1 + 0.2·(apex − s) behind an apex at s = 1.5, zero ahead: exact area answer.
        let mut darkening = [[0.0; PROFILE_COLUMNS]; PROFILE_SAMPLES];
        for (i, row) in darkening.iter_mut().enumerate() {
            let s = profile_s(i);
            let w = if s <= 1.5 { 1.0 + 0.2 * (1.5 - s) } else { 0.0 };
            row[PROFILE_HALF_WIDTH_PX as usize + 1] = w;
        }
        let (s, q, quality) = fit_apex(&Profile {
            darkening,
            seen_fraction: 1.0,
        })
        .unwrap();
        // The trapezoid rule puts half a sample's area at the step: within a quarter step.
        assert!((s - 1.5).abs() < 0.3, "apex at {s}");
        assert!((q - 1.0).abs() < 1e-9);
        assert!(quality > 0.99);
    }
}
