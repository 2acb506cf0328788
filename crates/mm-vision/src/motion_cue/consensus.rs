//! Stage 6: consensus of consecutive estimates with constant-velocity motion.

use mm_core::{Point2, Timestamp};

use super::{Detection, MotionCueDetector};

impl MotionCueDetector {
    /// Stage 6: keeps the run of consecutive estimates and tests it against constant velocity.
    pub(super) fn update_consensus(
        &mut self,
        time: Timestamp,
        estimate: Option<Detection>,
    ) -> Option<Detection> {
        let Some(estimate) = estimate else {
            self.history.clear();
            return None;
        };
        self.history.push_back((time.as_secs_f64(), estimate.position));
        while self.history.len() > self.config.agreement_frames {
            self.history.pop_front();
        }
        if self.history.len() < self.config.agreement_frames {
            return None;
        }
        let (t_last, _) = *self.history.back()?;
        let n = self.history.len() as f64;
        // Least-squares line through (t − t_last, position) per axis.
        let (mut st, mut stt, mut sx, mut sy, mut stx, mut sty) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for &(t, p) in &self.history {
            let dt = t - t_last;
            st += dt;
            stt += dt * dt;
            sx += p.x;
            sy += p.y;
            stx += dt * p.x;
            sty += dt * p.y;
        }
        let det = n * stt - st * st;
        let (vx, vy, x0, y0) = if det.abs() > f64::EPSILON {
            let vx = (n * stx - st * sx) / det;
            let vy = (n * sty - st * sy) / det;
            (vx, vy, (sx - vx * st) / n, (sy - vy * st) / n)
        } else {
            // All at one time stamp: agreement means agreeing on one point.
            (0.0, 0.0, sx / n, sy / n)
        };
        let mut worst = 0.0f64;
        let mut sum_sq = 0.0;
        for &(t, p) in &self.history {
            let dt = t - t_last;
            let r = (p.x - (x0 + vx * dt)).hypot(p.y - (y0 + vy * dt));
            worst = worst.max(r);
            sum_sq += r * r;
        }
        let tolerance = self.config.agreement_tolerance_px;
        (worst <= tolerance).then(|| Detection {
            position: Point2::new(x0, y0),
            confidence: (1.0 - (sum_sq / n).sqrt() / tolerance).clamp(0.0, 1.0),
        })
    }
}
