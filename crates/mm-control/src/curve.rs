//! Reading a focus curve: the vertex of a fitted parabola, the two-peak shape of a transparent
//! tool, and the best plane of a z-stack.

use crate::error::ControlError;

/// How the tool shows focus in a focus measure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ToolOptics {
    /// An opaque tool (steel, tungsten): sharpest, so highest-scoring, at focus.
    Opaque,
    /// A transparent phase object (glass pipette): faintest at focus, with refraction halos
    /// either side, so the curve has a dip at focus between two peaks. Falls back to the peak
    /// when no such dip is found.
    Phase,
}

/// Thresholds of the two-peak test ([`find_dip`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DipParams {
    /// The lower peak must reach this fraction of the higher one (0–1).
    pub partner_ratio: f64,
    /// The dip must fall below this fraction of the lower peak (0–1).
    pub depth_ratio: f64,
}

impl Default for DipParams {
    /// A partner peak of at least half the main one, a dip below 80 % of the lower peak. On
    /// the holypipette stack the dips reach 20–60 % of the lower peak; on the simulated steel
    /// needle no dip below 95 % occurs.
    fn default() -> Self {
        Self {
            partner_ratio: 0.5,
            depth_ratio: 0.8,
        }
    }
}

impl DipParams {
    /// Checks both ratios lie in (0, 1].
    pub fn validate(&self) -> Result<(), ControlError> {
        for (name, value) in [
            ("partner_ratio", self.partner_ratio),
            ("depth_ratio", self.depth_ratio),
        ] {
            if !(value.is_finite() && value > 0.0 && value <= 1.0) {
                return Err(ControlError::InvalidParameter {
                    name,
                    value,
                    reason: "must lie in (0, 1]",
                });
            }
        }
        Ok(())
    }
}

/// A dip between two peaks of a sampled curve, by index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dip {
    /// The lowest sample between the peaks.
    pub index: usize,
    /// The peak before it.
    pub left_peak: usize,
    /// The peak after it.
    pub right_peak: usize,
}

/// True when `scores[i]` is at least as high as its neighbours (an end counts with its one
/// neighbour).
fn is_local_max(scores: &[f64], i: usize) -> bool {
    let left = i == 0 || scores[i] >= scores[i - 1];
    let right = i + 1 == scores.len() || scores[i] >= scores[i + 1];
    left && right
}

/// Looks for the two-peak shape of a phase object in `scores` (samples in order of height,
/// evenly spaced or not): from the highest sample, the deepest dip, on either side, before a
/// second local maximum of at least `partner_ratio` of the highest, that falls below
/// `depth_ratio` of the lower peak. `None` when there is no such dip (or any score is not
/// finite).
pub fn find_dip(scores: &[f64], params: DipParams) -> Option<Dip> {
    if scores.len() < 3 || scores.iter().any(|s| !s.is_finite()) {
        return None;
    }
    let main = argmax(scores)?;
    let mut best: Option<(f64, Dip)> = None;
    for direction in [-1isize, 1] {
        let mut low = main;
        let mut j = main as isize + direction;
        while j >= 0 && (j as usize) < scores.len() {
            let k = j as usize;
            if scores[k] < scores[low] {
                low = k;
            }
            let partner = scores[k];
            if k != low
                && is_local_max(scores, k)
                && partner >= params.partner_ratio * scores[main]
                && scores[low] < params.depth_ratio * partner
            {
                let depth = scores[low] / partner;
                let dip = Dip {
                    index: low,
                    left_peak: main.min(k),
                    right_peak: main.max(k),
                };
                if best.is_none_or(|(d, _)| depth < d) {
                    best = Some((depth, dip));
                }
            }
            j += direction;
        }
    }
    best.map(|(_, dip)| dip)
}

/// Index of the highest score (the first of equals); `None` for an empty slice.
fn argmax(scores: &[f64]) -> Option<usize> {
    (0..scores.len()).fold(None, |best, i| match best {
        Some(b) if scores[b] >= scores[i] => Some(b),
        _ => Some(i),
    })
}

/// What [`choose_plane`] found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CurveShape {
    /// A single best plane: the highest score.
    Peak,
    /// A phase object's dip between two peaks (only with [`ToolOptics::Phase`]).
    Dip(Dip),
    /// No plane stands out: the highest score is less than [`crate::MIN_PEAK_PROMINENCE`]
    /// times the lowest (identical planes, or a stack that never reaches focus). The index is
    /// the highest score's, and it is not a focus.
    Flat,
}

/// The plane a focus stack is best focused at, and why.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlaneChoice {
    /// Index of the chosen plane.
    pub index: usize,
    /// The shape that decided it.
    pub shape: CurveShape,
}

/// The in-focus plane of a z-stack from its planes' focus scores, in order of height: the
/// highest for an opaque tool; for a phase object the dip between two peaks ([`find_dip`] with
/// default thresholds), else the highest. Fails on an empty or non-finite score list.
pub fn choose_plane(scores: &[f64], optics: ToolOptics) -> Result<PlaneChoice, ControlError> {
    if let Some(&score) = scores.iter().find(|s| !s.is_finite()) {
        return Err(ControlError::NonFiniteScore {
            controller: "choose_plane",
            score,
        });
    }
    let Some(peak) = argmax(scores) else {
        return Err(ControlError::TooFewScores {
            what: "choose_plane",
            required: 1,
            actual: 0,
        });
    };
    if optics == ToolOptics::Phase {
        if let Some(dip) = find_dip(scores, DipParams::default()) {
            return Ok(PlaneChoice {
                index: dip.index,
                shape: CurveShape::Dip(dip),
            });
        }
    }
    // The same criterion as a focus search's (`StopReason::NoPeak`).
    let lowest = scores.iter().copied().fold(f64::INFINITY, f64::min);
    let flat = !(scores[peak] > 0.0 && scores[peak] >= crate::MIN_PEAK_PROMINENCE * lowest.max(0.0));
    Ok(PlaneChoice {
        index: peak,
        shape: if flat { CurveShape::Flat } else { CurveShape::Peak },
    })
}

/// The vertex of the least-squares parabola `y = a x² + b x + c` through `points` (x, y), or
/// `None` with fewer than three distinct x, a degenerate fit, or `a` of the wrong sign:
/// `maximum` asks for a peak (`a < 0`), otherwise a trough (`a > 0`). x is centred on the mean
/// before fitting, so large heights (µm in a 25 mm travel) stay well conditioned.
pub fn parabola_vertex(points: &[(f64, f64)], maximum: bool) -> Option<f64> {
    if points.len() < 3 || points.iter().any(|(x, y)| !(x.is_finite() && y.is_finite())) {
        return None;
    }
    let n = points.len() as f64;
    let mean_x = points.iter().map(|p| p.0).sum::<f64>() / n;
    let scale = points.iter().map(|p| (p.0 - mean_x).abs()).fold(0.0, f64::max);
    if scale <= 0.0 {
        return None;
    }
    // Normal equations in u = (x − mean) / scale: [Σu⁴ Σu³ Σu²; Σu³ Σu² Σu; Σu² Σu n] · (a b c)ᵀ.
    let (mut s1, mut s2, mut s3, mut s4, mut t0, mut t1, mut t2) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for &(x, y) in points {
        let u = (x - mean_x) / scale;
        let u2 = u * u;
        s1 += u;
        s2 += u2;
        s3 += u2 * u;
        s4 += u2 * u2;
        t0 += y;
        t1 += u * y;
        t2 += u2 * y;
    }
    let m = [[s4, s3, s2], [s3, s2, s1], [s2, s1, n]];
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    if d.abs() < 1e-12 * s4.max(1.0) * n * n {
        return None;
    }
    let with_column = |col: usize| {
        let mut k = m;
        let rhs = [t2, t1, t0];
        for (row, value) in k.iter_mut().zip(rhs) {
            row[col] = value;
        }
        det(&k) / d
    };
    let (a, b) = (with_column(0), with_column(1));
    let right_sign = if maximum { a < 0.0 } else { a > 0.0 };
    if !right_sign || !a.is_finite() || !b.is_finite() {
        return None;
    }
    Some(mean_x - b / (2.0 * a) * scale)
}

/// `ln(score)`, floored so that zero scores stay finite.
pub(crate) fn log_score(score: f64) -> f64 {
    score.max(1e-12).ln()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn parabola_vertex_of_exact_and_noisy_points() {
        let p = |x: f64| -2.0 * (x - 1234.5).powi(2) + 7.0;
        let pts: Vec<(f64, f64)> = [1200.0, 1230.0, 1260.0].iter().map(|&x| (x, p(x))).collect();
        assert!((parabola_vertex(&pts, true).unwrap() - 1234.5).abs() < 1e-6);
        assert_eq!(parabola_vertex(&pts, false), None, "a peak is not a trough");
        let five: Vec<(f64, f64)> = (0..5)
            .map(|i| (f64::from(i), (f64::from(i) - 2.2).powi(2)))
            .collect();
        assert!((parabola_vertex(&five, false).unwrap() - 2.2).abs() < 1e-9);
        assert_eq!(parabola_vertex(&pts[..2], true), None);
        assert_eq!(parabola_vertex(&[(1.0, 0.0), (1.0, 1.0), (1.0, 2.0)], true), None);
    }

    proptest::proptest! {
        /// Any concave parabola sampled at 3–7 distinct heights, far from 0 or not, gives back
        /// its vertex; the same points turned over give it as a trough.
        #[test]
        fn parabola_vertex_recovers_random_parabolas(
            vertex in -20_000.0f64..20_000.0,
            curvature in 1e-4f64..10.0,
            spacing in 0.5f64..200.0,
            offset in -3.0f64..3.0,
            n in 3usize..8,
        ) {
            let pts: Vec<(f64, f64)> = (0..n)
                .map(|i| {
                    let x = vertex + (i as f64 + offset - n as f64 / 2.0) * spacing;
                    (x, 5.0 - curvature * (x - vertex).powi(2))
                })
                .collect();
            let tolerance = 1e-6 * spacing * n as f64;
            let peak = parabola_vertex(&pts, true).unwrap();
            proptest::prop_assert!((peak - vertex).abs() <= tolerance, "{peak} vs {vertex}");
            let flipped: Vec<(f64, f64)> = pts.iter().map(|&(x, y)| (x, -y)).collect();
            let trough = parabola_vertex(&flipped, false).unwrap();
            proptest::prop_assert!((trough - vertex).abs() <= tolerance, "{trough} vs {vertex}");
        }
    }

    #[test]
    fn finds_the_dip_of_a_two_peak_curve_and_none_on_one_peak() {
        // The holypipette Tenengrad curve on a 32×32 ROI (normalised).
        let glass = [
            0.47, 0.48, 0.63, 0.66, 0.66, 0.65, 0.82, 0.78, 0.20, 0.65, 1.00, 0.80, 0.58, 0.46, 0.42, 0.34,
            0.32,
        ];
        let dip = find_dip(&glass, DipParams::default()).unwrap();
        assert_eq!((dip.index, dip.left_peak, dip.right_peak), (8, 6, 10));
        let choice = choose_plane(&glass, ToolOptics::Phase).unwrap();
        assert_eq!(choice.index, 8);
        assert_eq!(choose_plane(&glass, ToolOptics::Opaque).unwrap().index, 10);
        let steel = [0.1, 0.2, 0.4, 0.8, 1.0, 0.9, 0.93, 0.5, 0.2];
        assert_eq!(
            find_dip(&steel, DipParams::default()),
            None,
            "a 3 % wobble is no dip"
        );
        assert_eq!(
            choose_plane(&steel, ToolOptics::Phase).unwrap().shape,
            CurveShape::Peak
        );
        // A partner at the end of the list counts.
        assert_eq!(
            find_dip(&[1.0, 0.3, 0.9], DipParams::default()).map(|d| d.index),
            Some(1)
        );
    }

    #[test]
    fn a_curve_without_a_prominent_best_is_flat_not_a_peak() {
        let flat =
            |scores: &[f64]| choose_plane(scores, ToolOptics::Opaque).unwrap().shape == CurveShape::Flat;
        // Identical planes, noise (1.3x), zero everywhere: no focus.
        assert!(flat(&[5.0; 6]));
        assert!(flat(&[1.0, 1.1, 1.3, 1.2, 1.05]));
        assert!(flat(&[0.0, 0.0, 0.0]));
        assert!(flat(&[4.0]));
        // Twice the lowest is enough; the real stack0 curve is 5x.
        assert!(!flat(&[1.0, 1.5, 2.0, 1.2]));
        assert!(!flat(&[0.0, 0.5, 0.1]));
        let c = choose_plane(&[1.0, 1.2, 1.1], ToolOptics::Phase).unwrap();
        assert_eq!((c.index, c.shape), (1, CurveShape::Flat));
    }

    #[test]
    fn choose_plane_rejects_empty_and_non_finite_lists() {
        assert!(matches!(
            choose_plane(&[], ToolOptics::Opaque),
            Err(ControlError::TooFewScores { .. })
        ));
        assert!(choose_plane(&[1.0, f64::NAN], ToolOptics::Phase).is_err());
        assert!(DipParams {
            partner_ratio: 1.5,
            depth_ratio: 0.5
        }
        .validate()
        .is_err());
    }
}
