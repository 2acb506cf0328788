//! Stage 4: the moving blob around the Harris seed, its principal axis and the extremity that
//! is the coarse tip.

use mm_core::{Point2, Px};

use super::{MotionCueDetector, MotionThreshold, HALF_RES_AREA};
use crate::error::VisionError;

/// The seed may lie this far (half-resolution px) from the nearest pixel above threshold.
const SEED_SEARCH_RADIUS_PX: i64 = 2;
/// Pixels within this distance (px, along the axis) of each end of the blob measure its width
/// there: the tip end is the narrow one.
const END_WINDOW_PX: f64 = 10.0;
/// An orientation vote longer than this (unit votes) overrides a frame's own width test.
const ORIENTATION_VOTE_CONFIDENT: f64 = 2.0;
/// Blob pixels within this radius of the coarse tip give the local needle axis.
const LOCAL_AXIS_RADIUS_PX: f64 = 25.0;
/// Half-size of the box around the half-resolution extremity searched at full resolution, px.
const LOCAL_BOX_HALF_PX: i64 = 40;
/// The full-resolution start may lie this far (px) from the half-resolution extremity.
const FULL_SEED_RADIUS_PX: i64 = 4;
/// The darkening beyond each end of the blob is sampled on this span along the axis, px out
/// from the end: the tip end is where the silhouette stops, the shank end where it goes on.
const BEYOND_END_PX: (f64, f64) = (4.0, 16.0);
const BEYOND_END_STEP_PX: f64 = 2.0;
/// The silhouette decides the orientation when the darkening beyond one end exceeds that
/// beyond the other by this factor and by `BEYOND_END_MIN_DARKENING`.
const BEYOND_END_RATIO: f64 = 2.0;
const BEYOND_END_MIN_DARKENING: f64 = 0.05;
/// Fewest full-resolution pixels for a local axis (else the blob's axis is kept).
const MIN_LOCAL_AXIS_PX: f64 = 20.0;

/// Principal direction (unit vector) of a 2×2 covariance `[cxx, cxy; cxy, cyy]`.
fn principal_axis(cxx: f64, cxy: f64, cyy: f64) -> (f64, f64) {
    let angle = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
    (angle.cos(), angle.sin())
}

impl MotionCueDetector {
    /// The half-resolution pixel above threshold nearest to `seed`, within a few pixels.
    pub(super) fn nearest_moving_pixel(&self, seed: (i64, i64)) -> Option<(u32, u32)> {
        let e = &self.energy_half;
        let (w, h) = (i64::from(e.width()), i64::from(e.height()));
        let mut best: Option<((u32, u32), i64)> = None;
        for dy in -SEED_SEARCH_RADIUS_PX..=SEED_SEARCH_RADIUS_PX {
            for dx in -SEED_SEARCH_RADIUS_PX..=SEED_SEARCH_RADIUS_PX {
                let (x, y) = (seed.0 + dx, seed.1 + dy);
                if x < 0 || y < 0 || x >= w || y >= h {
                    continue;
                }
                let d2 = dx * dx + dy * dy;
                if best.is_some_and(|(_, b)| b <= d2) {
                    continue;
                }
                if e.get(x as u32, y as u32).is_some_and(|v| v > 0.0) {
                    best = Some(((x as u32, y as u32), d2));
                }
            }
        }
        best.map(|(p, _)| p)
    }

    /// 8-connected flood fill of the thresholded half-resolution energy (`> 0`) from `start`
    /// into `self.blob`, at most `max_blob_px` (full-resolution pixels).
    pub(super) fn grow_blob(&mut self, start: (u32, u32)) -> Result<(), VisionError> {
        let (w, h) = (self.energy_half.width(), self.energy_half.height());
        if (self.visited.width(), self.visited.height()) != (w, h) {
            self.visited.resize(w, h)?;
            self.visited.as_mut_slice().fill(0);
            self.generation = 0;
        }
        // A new generation marks a fresh search without clearing the plane (until it wraps).
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.visited.as_mut_slice().fill(0);
            self.generation = 1;
        }
        let stamp = self.generation;
        let wu = w as usize;
        let energy = self.energy_half.as_slice();
        let visited = self.visited.as_mut_slice();
        self.blob.clear();
        self.stack.clear();
        self.stack.push(start);
        visited[start.1 as usize * wu + start.0 as usize] = stamp;
        let limit = (self.config.max_blob_px as usize).div_ceil(HALF_RES_AREA);
        while let Some((x, y)) = self.stack.pop() {
            self.blob.push((x, y));
            if self.blob.len() >= limit {
                break;
            }
            let (x0, x1) = (x.saturating_sub(1), (x + 1).min(w - 1));
            let (y0, y1) = (y.saturating_sub(1), (y + 1).min(h - 1));
            for ny in y0..=y1 {
                for nx in x0..=x1 {
                    let i = ny as usize * wu + nx as usize;
                    if visited[i] != stamp {
                        visited[i] = stamp;
                        if energy[i] > 0.0 {
                            self.stack.push((nx, ny));
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Stage 4: the blob's axis, which end is the tip, and the extremity pixel there.
    pub(super) fn blob_extremity(&mut self) -> Option<(Point2<Px>, (f64, f64))> {
        // Half-resolution pixel (x, y) is full-resolution pixel (2x, 2y).
        for p in &mut self.blob {
            *p = (2 * p.0, 2 * p.1);
        }
        let n = self.blob.len() as f64;
        let (mut sx, mut sy) = (0.0, 0.0);
        for &(x, y) in &self.blob {
            sx += f64::from(x);
            sy += f64::from(y);
        }
        let (mx, my) = (sx / n, sy / n);
        let (mut cxx, mut cxy, mut cyy) = (0.0, 0.0, 0.0);
        for &(x, y) in &self.blob {
            let (dx, dy) = (f64::from(x) - mx, f64::from(y) - my);
            cxx += dx * dx;
            cxy += dx * dy;
            cyy += dy * dy;
        }
        let axis = principal_axis(cxx, cxy, cyy);
        let project = |p: &(u32, u32)| f64::from(p.0) * axis.0 + f64::from(p.1) * axis.1;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut lo_px, mut hi_px) = ((0, 0), (0, 0));
        for p in &self.blob {
            let s = project(p);
            if s < lo {
                lo = s;
                lo_px = *p;
            }
            if s > hi {
                hi = s;
                hi_px = *p;
            }
        }
        let near_hi = self
            .blob
            .iter()
            .filter(|p| project(p) > hi - END_WINDOW_PX)
            .count();
        let near_lo = self
            .blob
            .iter()
            .filter(|p| project(p) < lo + END_WINDOW_PX)
            .count();
        let (w, h) = (self.current.width(), self.current.height());
        let m = self.config.border_margin_px;
        let at_border = |p: (u32, u32)| p.0 < m || p.1 < m || p.0 + m >= w || p.1 + m >= h;
        let (hi_border, lo_border) = (at_border(hi_px), at_border(lo_px));
        // The shank leaves the image; the tip does not. Otherwise the silhouette stops beyond
        // the tip and goes on beyond the shank (at 40x the moving blob is widest at the tip, so
        // width alone picks the shank); failing a clear answer, the past frames' orientation,
        // and at the start the narrower end.
        let towards_hi = match (hi_border, lo_border) {
            (true, true) => return None,
            (true, false) => false,
            (false, true) => true,
            (false, false) => {
                let beyond = |end: (u32, u32), out: (f64, f64)| {
                    let mut sum = 0.0;
                    let mut count = 0.0;
                    let mut k = BEYOND_END_PX.0;
                    while k <= BEYOND_END_PX.1 {
                        sum += self.darkening_at(f64::from(end.0) + k * out.0, f64::from(end.1) + k * out.1);
                        count += 1.0;
                        k += BEYOND_END_STEP_PX;
                    }
                    sum / count
                };
                let beyond_hi = beyond(hi_px, axis);
                let beyond_lo = beyond(lo_px, (-axis.0, -axis.1));
                let vote = self.orientation_vote;
                let vote_len = vote.0.hypot(vote.1);
                let vote_hi = vote.0 * axis.0 + vote.1 * axis.1 >= 0.0;
                let decisive =
                    |more: f64, less: f64| more > BEYOND_END_RATIO * less && more > BEYOND_END_MIN_DARKENING;
                if decisive(beyond_lo, beyond_hi) {
                    true
                } else if decisive(beyond_hi, beyond_lo) {
                    false
                } else if vote_len > ORIENTATION_VOTE_CONFIDENT {
                    vote_hi
                } else {
                    near_hi <= near_lo
                }
            }
        };
        let u = if towards_hi { axis } else { (-axis.0, -axis.1) };
        self.orientation_vote.0 += u.0;
        self.orientation_vote.1 += u.1;
        let tip_px = if towards_hi { hi_px } else { lo_px };
        Some((Point2::new(f64::from(tip_px.0), f64::from(tip_px.1)), u))
    }

    /// Stage 4 at full resolution, around the half-resolution extremity: the moving pixels
    /// connected to it within a box, their farthest one along `u` (the coarse tip) and their
    /// local axis near it. A thin, faint tip often survives the threshold only at full
    /// resolution.
    pub(super) fn refine_extremity(
        &mut self,
        coarse: Point2<Px>,
        u: (f64, f64),
        thr: MotionThreshold,
    ) -> Result<(Point2<Px>, (f64, f64)), VisionError> {
        let (w, h) = (self.current.width(), self.current.height());
        let (cx, cy) = (coarse.x.round() as i64, coarse.y.round() as i64);
        let Some(start) = self.nearest_moving_full(cx, cy, thr) else {
            return Ok((coarse, u));
        };
        if (self.visited_full.width(), self.visited_full.height()) != (w, h) {
            self.visited_full.resize(w, h)?;
            self.visited_full.as_mut_slice().fill(0);
            self.generation_full = 0;
        }
        self.generation_full = self.generation_full.wrapping_add(1);
        if self.generation_full == 0 {
            self.visited_full.as_mut_slice().fill(0);
            self.generation_full = 1;
        }
        let stamp = self.generation_full;
        let box_x = (
            (cx - LOCAL_BOX_HALF_PX).max(0) as u32,
            ((cx + LOCAL_BOX_HALF_PX).min(i64::from(w) - 1)).max(0) as u32,
        );
        let box_y = (
            (cy - LOCAL_BOX_HALF_PX).max(0) as u32,
            ((cy + LOCAL_BOX_HALF_PX).min(i64::from(h) - 1)).max(0) as u32,
        );
        let wu = w as usize;
        self.stack.clear();
        self.local.clear();
        self.stack.push(start);
        self.visited_full.as_mut_slice()[start.1 as usize * wu + start.0 as usize] = stamp;
        while let Some((x, y)) = self.stack.pop() {
            self.local.push((x, y));
            let (x0, x1) = (x.saturating_sub(1).max(box_x.0), (x + 1).min(box_x.1));
            let (y0, y1) = (y.saturating_sub(1).max(box_y.0), (y + 1).min(box_y.1));
            for ny in y0..=y1 {
                for nx in x0..=x1 {
                    let i = ny as usize * wu + nx as usize;
                    if self.visited_full.as_slice()[i] != stamp {
                        self.visited_full.as_mut_slice()[i] = stamp;
                        if thr.moving(self.current.as_slice()[i], self.previous.as_slice()[i]) {
                            self.stack.push((nx, ny));
                        }
                    }
                }
            }
        }
        let project = |p: &(u32, u32)| f64::from(p.0) * u.0 + f64::from(p.1) * u.1;
        let Some(&tip_px) = self.local.iter().max_by(|a, b| project(a).total_cmp(&project(b))) else {
            return Ok((coarse, u));
        };
        let tip = (f64::from(tip_px.0), f64::from(tip_px.1));
        // The local axis near the tip (the blob may bend where it merges with noise far away).
        let r2 = LOCAL_AXIS_RADIUS_PX * LOCAL_AXIS_RADIUS_PX;
        let near = |p: &&(u32, u32)| {
            let (dx, dy) = (f64::from(p.0) - tip.0, f64::from(p.1) - tip.1);
            dx * dx + dy * dy < r2
        };
        let (mut n_local, mut lx, mut ly) = (0.0, 0.0, 0.0);
        for p in self.local.iter().filter(near) {
            n_local += 1.0;
            lx += f64::from(p.0);
            ly += f64::from(p.1);
        }
        let mut axis = u;
        if n_local >= MIN_LOCAL_AXIS_PX {
            let (mx, my) = (lx / n_local, ly / n_local);
            let (mut cxx, mut cxy, mut cyy) = (0.0, 0.0, 0.0);
            for p in self.local.iter().filter(near) {
                let (dx, dy) = (f64::from(p.0) - mx, f64::from(p.1) - my);
                cxx += dx * dx;
                cxy += dx * dy;
                cyy += dy * dy;
            }
            let local = principal_axis(cxx, cxy, cyy);
            axis = if local.0 * u.0 + local.1 * u.1 >= 0.0 {
                local
            } else {
                (-local.0, -local.1)
            };
        }
        Ok((Point2::new(tip.0, tip.1), axis))
    }

    /// The full-resolution moving pixel nearest to `(cx, cy)`, within a few pixels.
    fn nearest_moving_full(&self, cx: i64, cy: i64, thr: MotionThreshold) -> Option<(u32, u32)> {
        let (w, h) = (i64::from(self.current.width()), i64::from(self.current.height()));
        let mut best: Option<((u32, u32), i64)> = None;
        for dy in -FULL_SEED_RADIUS_PX..=FULL_SEED_RADIUS_PX {
            for dx in -FULL_SEED_RADIUS_PX..=FULL_SEED_RADIUS_PX {
                let (x, y) = (cx + dx, cy + dy);
                let d2 = dx * dx + dy * dy;
                if x < 0 || y < 0 || x >= w || y >= h || best.is_some_and(|(_, b)| b <= d2) {
                    continue;
                }
                let i = y as usize * w as usize + x as usize;
                if thr.moving(self.current.as_slice()[i], self.previous.as_slice()[i]) {
                    best = Some(((x as u32, y as u32), d2));
                }
            }
        }
        best.map(|(p, _)| p)
    }
}
