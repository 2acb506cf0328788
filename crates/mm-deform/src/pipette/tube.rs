//! Where a straight, horizontal tube lies in a frame, from intensity profiles: its axis row
//! from the row profile at the right border, its end face from the cross-sections along it.

use mm_core::ImageView;

use crate::error::DeformError;

/// Columns at the right border averaged into the row profile that finds the tube.
const BORDER_STRIP_PX: u32 = 16;
/// The dark band found must be this close to the expected outer diameter (ratio).
const DIAMETER_TOLERANCE: f64 = 0.4;
/// The tube must be this much darker than the medium at the border, grey levels.
const MIN_TUBE_CONTRAST: f64 = 20.0;
/// Rows of the cross-section kept clear of the tube's outer edges, px.
const PROFILE_INSET_PX: f64 = 2.0;
/// A column in front of the face holds none of the tube's cross-section, one behind all of
/// it; the face is where half of it is seen (the pixel half covered, the blur symmetric).
const HALF_COVERED: f64 = 0.5;
/// A tube's cross-section (walls and lumen) has at least this standard deviation, grey.
const MIN_PATTERN_SD: f64 = 5.0;
/// Columns averaged into the reference cross-section.
const REFERENCE_COLUMNS: i64 = 4;
/// A membrane pressed on the face shows as a dark line across the lumen, at least this much
/// darker than the lumen behind and the embryo in front, grey levels.
const MIN_RIM_DIP: f64 = 15.0;
/// The membrane line is looked for this far in front of the tube's visible end, px.
const RIM_SEARCH_PX: i64 = 4;

pub(super) fn not_found(score: f64, threshold: f64, reason: &'static str) -> DeformError {
    DeformError::PipetteNotFound {
        score,
        threshold,
        reason,
    }
}

/// The tube's axis row and its outer edges (upper, lower), from the row profile of the strip
/// at the right border: the darkest band of the tube's height, edges at the half level
/// between its darkest row and the median (medium).
pub(super) fn find_tube_rows(
    frame: ImageView<'_, u8>,
    half_width_px: f64,
) -> Result<(f64, f64, f64), DeformError> {
    let (w, h) = (frame.width(), frame.height());
    let strip = BORDER_STRIP_PX.min(w / 2).max(1);
    let profile: Vec<f64> = frame
        .rows()
        .map(|row| {
            row[(w - strip) as usize..]
                .iter()
                .map(|&v| f64::from(v))
                .sum::<f64>()
                / f64::from(strip)
        })
        .collect();
    let diameter = (2.0 * half_width_px).round().max(1.0) as usize;
    if profile.len() < 3 * diameter {
        return Err(not_found(f64::NAN, 0.0, "the frame is too short for the pipette"));
    }
    let mut sum: f64 = profile[..diameter].iter().sum();
    let (mut best, mut best_start) = (sum, 0usize);
    for start in 1..=profile.len() - diameter {
        sum += profile[start + diameter - 1] - profile[start - 1];
        if sum < best {
            best = sum;
            best_start = start;
        }
    }
    let mut sorted = profile.clone();
    sorted.sort_by(f64::total_cmp);
    let medium = sorted[sorted.len() / 2];
    let darkest = profile[best_start..best_start + diameter]
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    if medium - darkest < MIN_TUBE_CONTRAST {
        return Err(not_found(f64::NAN, 0.0, "no dark tube at the right border"));
    }
    let half = 0.5 * (medium + darkest);
    let lo = best_start.saturating_sub(diameter);
    let hi = (best_start + 2 * diameter).min(h as usize - 1);
    let (Some(first), Some(last)) = (
        (lo..=hi).find(|&y| profile[y] < half),
        (lo..=hi).rev().find(|&y| profile[y] < half),
    ) else {
        return Err(not_found(f64::NAN, 0.0, "no dark tube at the right border"));
    };
    let crossing = |dark: usize, bright: usize| {
        let (a, b) = (profile[bright], profile[dark]);
        bright as f64 + (a - half) / (a - b) * (dark as f64 - bright as f64)
    };
    let upper = if first > 0 {
        crossing(first, first - 1)
    } else {
        0.0
    };
    let lower = if last + 1 < h as usize {
        crossing(last, last + 1)
    } else {
        f64::from(h - 1)
    };
    if ((lower - upper) / (2.0 * half_width_px) - 1.0).abs() > DIAMETER_TOLERANCE {
        return Err(not_found(
            f64::NAN,
            0.0,
            "the dark band at the right border is not the pipette's width",
        ));
    }
    Ok((0.5 * (upper + lower), upper, lower))
}

/// The tube's cross-section: rows `axis ± (w − inset)` of columns `x..x + 4` averaged, in a
/// caller-owned buffer (reused from frame to frame).
pub(super) struct CrossSection<'a> {
    centre: i64,
    reference: &'a [f64],
    mean: f64,
    energy: f64,
}

impl<'a> CrossSection<'a> {
    /// The cross-section at column `x` into `buffer`, or `None` outside the frame or without
    /// a pattern.
    pub(super) fn at(
        frame: &ImageView<'_, u8>,
        x: i64,
        axis_y: f64,
        half_width_px: f64,
        buffer: &'a mut Vec<f64>,
    ) -> Option<Self> {
        let rows = ((half_width_px - PROFILE_INSET_PX).max(1.0)).floor() as i64;
        let centre = axis_y.round() as i64;
        let x_end = x + REFERENCE_COLUMNS;
        if x < 0
            || x_end > i64::from(frame.width())
            || centre - rows < 0
            || centre + rows >= i64::from(frame.height())
        {
            return None;
        }
        buffer.clear();
        buffer.extend((centre - rows..=centre + rows).map(|y| {
            let row = frame.row(y as u32);
            (x..x_end).map(|c| f64::from(row[c as usize])).sum::<f64>() / REFERENCE_COLUMNS as f64
        }));
        let reference: &'a [f64] = buffer;
        let mean = reference.iter().sum::<f64>() / reference.len() as f64;
        let energy: f64 = reference.iter().map(|r| (r - mean).powi(2)).sum();
        (energy / reference.len() as f64 >= MIN_PATTERN_SD * MIN_PATTERN_SD).then_some(Self {
            centre,
            reference,
            mean,
            energy,
        })
    }

    /// How much of the cross-section column `x` holds: the least-squares coefficient of its
    /// zero-mean profile on the reference's (1 on the tube, 0 on anything flat across the
    /// rows, linear in the share of the pixel the tube covers).
    fn share(&self, frame: &ImageView<'_, u8>, x: i64) -> f64 {
        let reach = (self.reference.len() / 2) as i64;
        let n = self.reference.len() as f64;
        let column = |k: usize| f64::from(frame.row((self.centre - reach) as u32 + k as u32)[x as usize]);
        let mean_c = (0..self.reference.len()).map(column).sum::<f64>() / n;
        let num: f64 = self
            .reference
            .iter()
            .enumerate()
            .map(|(k, &r)| (column(k) - mean_c) * (r - self.mean))
            .sum();
        num / self.energy
    }

    /// Mean over the lumen rows (the reference's brighter-than-average rows) of column `x`.
    fn lumen_mean(&self, frame: &ImageView<'_, u8>, x: i64) -> f64 {
        let reach = (self.reference.len() / 2) as i64;
        let (mut sum, mut count) = (0.0, 0usize);
        for (k, &r) in self.reference.iter().enumerate() {
            if r > self.mean {
                sum += f64::from(frame.row((self.centre - reach) as u32 + k as u32)[x as usize]);
                count += 1;
            }
        }
        sum / count.max(1) as f64
    }

    /// The membrane pressed on the face: the membrane is drawn over the pipette's end, so the
    /// tube's pattern ends up to a rim half-width behind the face, and the face is the dark
    /// line across the lumen just in front of `visible_end` (parabola through its minimum).
    /// `None` before contact (no such line).
    pub(super) fn membrane_on_face(&self, frame: &ImageView<'_, u8>, visible_end: f64) -> Option<f64> {
        let end = visible_end.round() as i64;
        let (lo, hi) = (end - RIM_SEARCH_PX, end + 1);
        if lo < 1 || hi + 2 >= i64::from(frame.width()) {
            return None;
        }
        let (mut best, mut at) = (f64::INFINITY, lo);
        for x in lo..=hi {
            let v = self.lumen_mean(frame, x);
            if v < best {
                best = v;
                at = x;
            }
        }
        let (left, right) = (self.lumen_mean(frame, at - 1), self.lumen_mean(frame, at + 1));
        let lumen = self.lumen_mean(frame, end + 3);
        let front = (lo - 3..lo)
            .map(|x| self.lumen_mean(frame, x))
            .fold(f64::INFINITY, f64::min);
        if at == lo || at == hi || lumen - best < MIN_RIM_DIP || front - best < MIN_RIM_DIP {
            return None;
        }
        let curvature = left - 2.0 * best + right;
        let delta = if curvature > 0.0 {
            (0.5 * (left - right) / curvature).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        Some(at as f64 + delta)
    }

    /// Walking left from `start_x` (on the tube) to `min_x`, the end face: the half-share
    /// crossing. The medium before contact and the membrane along the face after it are both
    /// flat across the rows, so either way the face is found. `None` when the tube runs on.
    pub(super) fn end_face(&self, frame: &ImageView<'_, u8>, start_x: i64, min_x: i64) -> Option<f64> {
        let mut inside = 1.0;
        let mut x = start_x.min(i64::from(frame.width()) - 1);
        while x >= min_x.max(0) {
            let share = self.share(frame, x);
            if share < HALF_COVERED {
                return Some(x as f64 + (HALF_COVERED - share) / (inside - share));
            }
            inside = share;
            x -= 1;
        }
        None
    }
}
