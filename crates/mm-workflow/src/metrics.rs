//! Tracking and detection accuracy against ground truth, in the papers' terms: Euclidean
//! error, orthogonal distance to the known path (DFTS Fig. 5), and success rate against
//! tolerance (DFTS Fig. 6), in pixels and micrometres. Evaluation only.

use mm_core::{distance_to_polyline, Point2, Px};
use serde::Serialize;

/// Tolerances of the success-rate curve, px (DFTS Fig. 6 spans 1 to 60 px).
pub const TOLERANCES_PX: [f64; 12] = [1.0, 2.0, 3.0, 4.0, 5.0, 7.5, 10.0, 15.0, 20.0, 30.0, 45.0, 60.0];

/// One tolerance and the share of frames within it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SuccessAt {
    /// Tolerance, px.
    pub tolerance_px: f64,
    /// Tolerance, µm.
    pub tolerance_um: f64,
    /// Share of evaluated frames whose error is within the tolerance, 0 to 1.
    pub success_rate: f64,
}

/// Accuracy of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AccuracyMetrics {
    /// Frames with ground truth.
    pub frames: usize,
    /// Frames with an estimate (not lost).
    pub frames_with_estimate: usize,
    /// Mean Euclidean error over frames with an estimate, px.
    pub mean_error_px: f64,
    /// Largest Euclidean error, px.
    pub max_error_px: f64,
    /// Median Euclidean error, px.
    pub median_error_px: f64,
    /// Mean orthogonal distance of the estimates to the true path (polyline of true tips), px.
    pub mean_orthogonal_px: f64,
    /// The same errors in µm.
    pub mean_error_um: f64,
    /// Largest error, µm.
    pub max_error_um: f64,
    /// Mean orthogonal distance, µm.
    pub mean_orthogonal_um: f64,
    /// Success rate against tolerance; frames without an estimate count as failures.
    pub success: Vec<SuccessAt>,
}

impl AccuracyMetrics {
    /// The success rate at `tolerance_px`, when it is one of [`TOLERANCES_PX`].
    pub fn success_within(&self, tolerance_px: f64) -> Option<f64> {
        self.success
            .iter()
            .find(|s| s.tolerance_px == tolerance_px)
            .map(|s| s.success_rate)
    }
}

/// Metrics of `estimates` (None = no estimate that frame) against `truth`, with `um_per_px`
/// for the µm figures.
pub fn accuracy(estimates: &[Option<Point2<Px>>], truth: &[Point2<Px>], um_per_px: f64) -> AccuracyMetrics {
    let n = truth.len().min(estimates.len());
    let mut errors: Vec<f64> = Vec::new();
    let mut orthogonal: Vec<f64> = Vec::new();
    for (estimate, t) in estimates[..n].iter().zip(&truth[..n]) {
        if let Some(e) = estimate {
            errors.push(e.distance(t));
            orthogonal.push(distance_to_polyline(*e, &truth[..n]));
        }
    }
    let mean = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN);
    let max = sorted.last().copied().unwrap_or(f64::NAN);
    let success = TOLERANCES_PX
        .iter()
        .map(|&tol| SuccessAt {
            tolerance_px: tol,
            tolerance_um: tol * um_per_px,
            success_rate: if n == 0 {
                f64::NAN
            } else {
                errors.iter().filter(|&&e| e <= tol).count() as f64 / n as f64
            },
        })
        .collect();
    AccuracyMetrics {
        frames: n,
        frames_with_estimate: errors.len(),
        mean_error_px: mean(&errors),
        max_error_px: max,
        median_error_px: median,
        mean_orthogonal_px: mean(&orthogonal),
        mean_error_um: mean(&errors) * um_per_px,
        max_error_um: max * um_per_px,
        mean_orthogonal_um: mean(&orthogonal) * um_per_px,
        success,
    }
}

/// Distribution of the per-frame loop time, µs: the vision (detector, darkening, tracker),
/// the estimation (Kalman filter) and the control (the command computed and sent) of one
/// frame, on the wall clock (monotonic, `mm_core::RealClock`), without the camera's grab
/// (on the simulator: its rendering). Each workflow's trace has the per-frame value as
/// `loop_time_us`. A measurement of this machine, not an evaluation against ground truth.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LoopTime {
    /// Frames timed.
    pub count: usize,
    /// Mean, µs.
    pub mean_us: f64,
    /// Median, µs.
    pub p50_us: f64,
    /// 95th percentile, µs.
    pub p95_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Largest, µs.
    pub max_us: f64,
}

impl LoopTime {
    /// The distribution of `times_us` (nearest-rank quantiles on the sorted values); `None`
    /// when empty.
    pub fn of(times_us: &[f64]) -> Option<Self> {
        if times_us.is_empty() {
            return None;
        }
        let mut sorted = times_us.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        // Nearest rank: the smallest value with at least q·n values at or below it.
        let at = |q: f64| sorted[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        Some(Self {
            count: n,
            mean_us: sorted.iter().sum::<f64>() / n as f64,
            p50_us: at(0.50),
            p95_us: at(0.95),
            p99_us: at(0.99),
            max_us: sorted[n - 1],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mm_core::{Point2, Px};

    #[test]
    fn errors_and_orthogonal_distances_on_a_straight_path() {
        let truth: Vec<Point2<Px>> = (0..11).map(|i| Point2::new(i as f64, 0.0)).collect();
        // Every estimate is 1 px ahead along the path and 2 px off it.
        let est: Vec<Option<Point2<Px>>> = truth.iter().map(|t| Some(Point2::new(t.x + 1.0, 2.0))).collect();
        let m = accuracy(&est, &truth, 0.5);
        assert!((m.mean_error_px - 5f64.sqrt()).abs() < 1e-12);
        // The last estimate runs past the path's end: its distance is to the end point.
        let expected = (10.0 * 2.0 + 5f64.sqrt()) / 11.0;
        assert!(
            (m.mean_orthogonal_px - expected).abs() < 1e-12,
            "{}",
            m.mean_orthogonal_px
        );
        assert!((m.mean_error_um - 0.5 * 5f64.sqrt()).abs() < 1e-12);
        assert_eq!(m.success[1].success_rate, 0.0); // 2 px
        assert_eq!(m.success[2].success_rate, 1.0); // 3 px
    }

    #[test]
    fn lost_frames_count_as_failures() {
        let truth = vec![Point2::<Px>::new(0.0, 0.0); 4];
        let est = vec![
            Some(Point2::new(0.0, 0.0)),
            None,
            None,
            Some(Point2::new(0.5, 0.0)),
        ];
        let m = accuracy(&est, &truth, 1.0);
        assert_eq!(m.frames_with_estimate, 2);
        assert_eq!(m.success[0].success_rate, 0.5);
    }

    #[test]
    fn loop_time_quantiles_are_nearest_ranks() {
        assert!(LoopTime::of(&[]).is_none());
        // 1..=200 µs shuffled: the quantiles are the ranks themselves.
        let times: Vec<f64> = (1..=200).map(|i| f64::from((i * 37) % 200 + 1)).collect();
        let t = LoopTime::of(&times).unwrap();
        assert_eq!(t.count, 200);
        assert_eq!(
            (t.p50_us, t.p95_us, t.p99_us, t.max_us),
            (100.0, 190.0, 198.0, 200.0)
        );
        assert!((t.mean_us - 100.5).abs() < 1e-9);
        let one = LoopTime::of(&[42.0]).unwrap();
        assert_eq!((one.p50_us, one.p99_us, one.max_us), (42.0, 42.0, 42.0));
    }
}
