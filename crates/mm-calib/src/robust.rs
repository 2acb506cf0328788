//! Robust fitting around any solver, against outlier detections: RANSAC with a seedable
//! generator, and Huber-weighted iteratively reweighted least squares.
//!
//! Both are generic: the caller hands a closure that fits a model to a subset of the pairs
//! (RANSAC) or to all pairs with weights (IRLS), and one that measures a pair's residual under a
//! model (eq. 15, in the destination unit). [`crate::calibrate`] wires them to the four 2-D
//! solvers; the 3-D solvers plug in the same way.

use crate::error::CalibError;
use crate::rng::XorShift64Star;

/// Refits on the inliers until the set stops changing, at most this many times (the "local
/// optimisation" of LO-RANSAC, Chum, Matas & Kittler 2003, in its simplest form).
const MAX_REFITS: usize = 10;

/// How RANSAC separates inliers from outliers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InlierThreshold {
    /// A pair is an inlier when its residual is at most this (destination unit, e.g. µm).
    /// Samples are scored by MSAC (Torr & Zisserman 2000), `Σ min(rᵢ², T²)`.
    Fixed(f64),
    /// No guess needed: samples are scored by their median residual (least median of squares,
    /// Rousseeuw 1984), and the threshold is `sigmas × σ̂` with the robust scale
    /// `σ̂ = (1 + 5/(n − s)) · median(rᵢ) / √(2 ln 2)` of the best sample (Rousseeuw & Leroy 1987,
    /// §5.1, for 2-D residual norms, whose median is `σ√(2 ln 2)`), at least `floor`. Tolerates
    /// up to half the pairs being outliers, and absorbs model mismatch (a rigid fit of a rig with
    /// scale errors) into the scale.
    Auto {
        /// Multiple of `σ̂` (3: a 2-D Gaussian residual exceeds 3σ with probability 1.1 %).
        sigmas: f64,
        /// Smallest threshold, so exact data do not give a zero threshold (destination unit).
        floor: f64,
    },
}

impl InlierThreshold {
    /// `Auto` at 3 σ̂ with a 0.01 floor (10 nm for µm).
    pub const AUTO: InlierThreshold = InlierThreshold::Auto {
        sigmas: 3.0,
        floor: 0.01,
    };
}

/// Settings of [`ransac`].
///
/// A [`InlierThreshold::Fixed`] threshold must exceed what the *model* cannot explain, not only
/// the detection noise: a rigid fit (SVDT, QT) on a rig with 3 % per-axis scale errors leaves
/// residuals of about 3 % of the trajectory's radius on good points, and a threshold below that
/// rejects them. [`InlierThreshold::Auto`] (the default) adapts to both.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacParams {
    /// Inlier rule and sample scoring.
    pub inlier_threshold: InlierThreshold,
    /// Upper bound on the number of minimal samples drawn.
    pub max_iterations: usize,
    /// Stop once a sample free of outliers has been drawn with this probability, given the best
    /// inlier ratio so far (Fischler & Bolles 1981, §II: `N = ln(1 − p) / ln(1 − wˢ)`).
    pub confidence: f64,
    /// The final model must have at least this fraction of all pairs as inliers.
    pub min_inlier_fraction: f64,
    /// Seed of the sampler: same seed and data, same result.
    pub seed: u64,
}

impl Default for RansacParams {
    /// Automatic threshold ([`InlierThreshold::AUTO`]), 2000 samples at most, 99.9 % confidence,
    /// at least half the pairs inliers, seed 0.
    fn default() -> Self {
        Self {
            inlier_threshold: InlierThreshold::AUTO,
            max_iterations: 2000,
            confidence: 0.999,
            min_inlier_fraction: 0.5,
            seed: 0,
        }
    }
}

impl RansacParams {
    /// The defaults with a fixed threshold (destination unit).
    pub fn fixed(threshold: f64) -> Self {
        Self {
            inlier_threshold: InlierThreshold::Fixed(threshold),
            ..Self::default()
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), CalibError> {
        let bad = |name, value, reason| Err(CalibError::InvalidParameter { name, value, reason });
        let positive = |v: f64| v.is_finite() && v > 0.0;
        match self.inlier_threshold {
            InlierThreshold::Fixed(t) if !positive(t) => {
                return bad("inlier_threshold", t, "must be finite and positive")
            }
            InlierThreshold::Auto { sigmas, .. } if !positive(sigmas) => {
                return bad("sigmas", sigmas, "must be finite and positive")
            }
            InlierThreshold::Auto { floor, .. } if !positive(floor) => {
                return bad("floor", floor, "must be finite and positive")
            }
            _ => {}
        }
        if self.max_iterations == 0 {
            return bad("max_iterations", 0.0, "must be at least 1");
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return bad("confidence", self.confidence, "must lie strictly between 0 and 1");
        }
        if !(0.0..=1.0).contains(&self.min_inlier_fraction) {
            return bad(
                "min_inlier_fraction",
                self.min_inlier_fraction,
                "must lie in [0, 1]",
            );
        }
        Ok(())
    }
}

/// Huber IRLS uses every pair; for reporting, a pair counts as an inlier when its residual is
/// within this multiple of the final `k` (3 σ̂ at the default `k = 2 σ̂`, the cut RANSAC's
/// automatic threshold uses). Pairs between `k` and this are down-weighted inliers.
pub const HUBER_INLIER_FACTOR: f64 = 1.5;

/// Settings of [`huber_irls`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HuberParams {
    /// Huber's threshold `k` (destination unit); `None` estimates it each iteration as
    /// `sigmas × σ̂`, with `σ̂ = median(rᵢ) / √(2 ln 2)` (the median of a 2-D Gaussian residual's
    /// norm is `σ√(2 ln 2)`).
    pub threshold: Option<f64>,
    /// Multiple of `σ̂` used when `threshold` is `None`.
    pub sigmas: f64,
    /// Floor on the estimated threshold, so an exact fit does not drive it to zero.
    pub min_threshold: f64,
    /// Upper bound on reweighting iterations.
    pub max_iterations: usize,
    /// Stop when no weight changes by more than this.
    pub tolerance: f64,
}

impl Default for HuberParams {
    /// Estimated threshold at 2 σ̂ with a 0.01 floor, 50 iterations, weights converged to 1e-6.
    fn default() -> Self {
        Self {
            threshold: None,
            sigmas: 2.0,
            min_threshold: 0.01,
            max_iterations: 50,
            tolerance: 1e-6,
        }
    }
}

impl HuberParams {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), CalibError> {
        let bad = |name, value, reason| Err(CalibError::InvalidParameter { name, value, reason });
        if let Some(k) = self.threshold {
            if !(k.is_finite() && k > 0.0) {
                return bad("threshold", k, "must be finite and positive");
            }
        }
        if !(self.sigmas.is_finite() && self.sigmas > 0.0) {
            return bad("sigmas", self.sigmas, "must be finite and positive");
        }
        if !(self.min_threshold.is_finite() && self.min_threshold > 0.0) {
            return bad("min_threshold", self.min_threshold, "must be finite and positive");
        }
        if self.max_iterations == 0 {
            return bad("max_iterations", 0.0, "must be at least 1");
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return bad("tolerance", self.tolerance, "must be finite and positive");
        }
        Ok(())
    }
}

/// A model fitted robustly, with how each pair was judged.
#[derive(Clone, Debug, PartialEq)]
pub struct RobustFit<M> {
    /// The model, refitted on the inliers (RANSAC) or with the final weights (IRLS).
    pub model: M,
    /// Per pair: residual within [`RobustFit::threshold`].
    pub inliers: Vec<bool>,
    /// Per pair: the final weight (RANSAC: 1 for inliers, 0 otherwise).
    pub weights: Vec<f64>,
    /// Per pair: residual under `model`.
    pub residuals: Vec<f64>,
    /// The inlier threshold in the end: RANSAC's fixed or estimated one; for Huber
    /// [`HUBER_INLIER_FACTOR`] × its final `k`.
    pub threshold: f64,
    /// Samples drawn (RANSAC) or reweighting iterations (IRLS).
    pub iterations: usize,
}

impl<M> RobustFit<M> {
    /// Number of inliers.
    pub fn inlier_count(&self) -> usize {
        self.inliers.iter().filter(|&&b| b).count()
    }
}

/// Samples needed to draw one all-inlier sample of size `s` with probability `p` when a fraction
/// `w` of the pairs are inliers.
fn samples_needed(p: f64, w: f64, s: usize) -> f64 {
    let all_inliers = w.powi(s as i32);
    if all_inliers >= 1.0 {
        return 0.0;
    }
    let denominator = (1.0 - all_inliers).ln();
    if denominator == 0.0 {
        f64::INFINITY
    } else {
        (1.0 - p).ln() / denominator
    }
}

/// How one sample's model scores (lower is better) and the threshold it implies.
fn judge(rule: InlierThreshold, residuals: &[f64], sample_size: usize) -> (f64, f64) {
    match rule {
        InlierThreshold::Fixed(t) => {
            // MSAC (Torr & Zisserman 2000): Σ min(rᵢ², T²).
            let t2 = t * t;
            (residuals.iter().map(|r| (r * r).min(t2)).sum(), t)
        }
        InlierThreshold::Auto { sigmas, floor } => {
            let m = median(residuals);
            let n = residuals.len();
            let correction = 1.0 + 5.0 / n.saturating_sub(sample_size).max(1) as f64;
            let sigma = correction * m / (2.0 * std::f64::consts::LN_2).sqrt();
            (m, (sigmas * sigma).max(floor))
        }
    }
}

/// RANSAC (Fischler & Bolles 1981) with a least-squares refit on the inliers.
///
/// Draws minimal samples of `sample_size` distinct pairs out of `n` with [`XorShift64Star`]
/// seeded by `params.seed`, fits each with `fit(indices)` (samples the solver refuses, e.g.
/// collinear, are skipped), scores all pairs by `residual(model, index)` — MSAC for a fixed
/// threshold, the median residual for [`InlierThreshold::Auto`] — and keeps the best. The
/// iteration count adapts to the best inlier ratio (`params.confidence`). The winner is refitted
/// on its inliers, and the inliers re-selected with the same threshold, until the set is stable.
///
/// Deterministic: the same data, closures and seed give the same result.
///
/// # Errors
/// [`CalibError::InvalidParameter`] for bad `params`; [`CalibError::TooFewPoints`] when
/// `n < sample_size`; [`CalibError::RansacFailed`] when no model gathers
/// `max(sample_size, ⌈min_inlier_fraction · n⌉)` inliers.
pub fn ransac<M>(
    n: usize,
    sample_size: usize,
    params: &RansacParams,
    mut fit: impl FnMut(&[usize]) -> Result<M, CalibError>,
    residual: impl Fn(&M, usize) -> f64,
) -> Result<RobustFit<M>, CalibError> {
    params.validate()?;
    if sample_size == 0 || n < sample_size {
        return Err(CalibError::TooFewPoints {
            method: "RANSAC",
            required: sample_size.max(1),
            actual: n,
        });
    }
    let required = sample_size.max((params.min_inlier_fraction * n as f64).ceil() as usize);
    let residuals_of = |model: &M| (0..n).map(|i| residual(model, i)).collect::<Vec<f64>>();
    let count_within = |r: &[f64], t: f64| r.iter().filter(|&&x| x <= t).count();

    let mut rng = XorShift64Star::new(params.seed);
    let mut scratch = Vec::new();
    // (cost, threshold, inliers, model) of the best sample so far.
    let mut best: Option<(f64, f64, usize, M)> = None;
    let mut needed = params.max_iterations as f64;
    let mut iterations = 0;
    while iterations < params.max_iterations && (iterations as f64) < needed {
        iterations += 1;
        let sample = rng.sample_distinct(&mut scratch, n, sample_size);
        let Ok(model) = fit(&sample) else {
            continue;
        };
        let residuals = residuals_of(&model);
        let (cost, threshold) = judge(params.inlier_threshold, &residuals, sample_size);
        if best.as_ref().is_none_or(|(best_cost, ..)| cost < *best_cost) {
            let inliers = count_within(&residuals, threshold);
            let mut ratio = inliers as f64 / n as f64;
            if let InlierThreshold::Auto { .. } = params.inlier_threshold {
                // A sample with outliers inflates its own median and threshold and would claim
                // every pair; the median tells nothing beyond half the pairs, so plan for 50 %.
                ratio = ratio.min(0.5);
            }
            needed = samples_needed(params.confidence, ratio, sample_size);
            best = Some((cost, threshold, inliers, model));
        }
    }
    let Some((_, threshold, best_inliers, mut model)) = best else {
        return Err(CalibError::RansacFailed {
            iterations,
            best_inliers: 0,
            required,
        });
    };
    if best_inliers < required {
        return Err(CalibError::RansacFailed {
            iterations,
            best_inliers,
            required,
        });
    }

    let mut residuals = residuals_of(&model);
    let mut inliers: Vec<bool> = residuals.iter().map(|&r| r <= threshold).collect();
    for _ in 0..MAX_REFITS {
        let indices: Vec<usize> = (0..n).filter(|&i| inliers[i]).collect();
        let Ok(refit) = fit(&indices) else {
            break;
        };
        let refit_residuals = residuals_of(&refit);
        let refit_inliers: Vec<bool> = refit_residuals.iter().map(|&r| r <= threshold).collect();
        if refit_inliers.iter().filter(|&&b| b).count() < required {
            break;
        }
        let stable = refit_inliers == inliers;
        model = refit;
        residuals = refit_residuals;
        inliers = refit_inliers;
        if stable {
            break;
        }
    }
    let weights = inliers.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect();
    Ok(RobustFit {
        model,
        inliers,
        weights,
        residuals,
        threshold,
        iterations,
    })
}

fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len().is_multiple_of(2) {
        0.5 * (v[m - 1] + v[m])
    } else {
        v[m]
    }
}

/// Huber M-estimation by iteratively reweighted least squares (Huber 1964; Holland & Welsch
/// 1977): starting from the ordinary fit, each pair gets weight `wᵢ = 1` for `rᵢ ≤ k` and
/// `wᵢ = k / rᵢ` beyond, and the weighted fit is repeated until the weights settle. Residuals
/// are Euclidean norms, so this is Huber's loss on the distance of eq. 15.
///
/// Unlike RANSAC it needs no threshold guess and keeps every pair (down-weighted), but it starts
/// from the least-squares fit, so many gross outliers pull it to a wrong optimum. Measured in
/// `tests/recovery.rs` (affine, 40 pairs, noise 0.05 µm, outliers 20–200 µm off, 20 data sets
/// per fraction): Huber recovers every set up to 30 % outliers, 14 of 20 at 40 %, none at 50 %;
/// RANSAC with the automatic threshold every set up to 45 %, none at 50 %; RANSAC with a fixed
/// 1 µm threshold every set up to 70 % (with `min_inlier_fraction` lowered to 0.2).
///
/// # Errors
/// [`CalibError::InvalidParameter`] for bad `params`; whatever `fit_weighted` returns.
pub fn huber_irls<M>(
    n: usize,
    params: &HuberParams,
    mut fit_weighted: impl FnMut(&[f64]) -> Result<M, CalibError>,
    residual: impl Fn(&M, usize) -> f64,
) -> Result<RobustFit<M>, CalibError> {
    params.validate()?;
    let mut weights = vec![1.0; n];
    let mut model = fit_weighted(&weights)?;
    let mut residuals: Vec<f64> = (0..n).map(|i| residual(&model, i)).collect();
    let threshold_of = |r: &[f64]| match params.threshold {
        Some(k) => k,
        None if r.is_empty() => params.min_threshold,
        None => (params.sigmas * median(r) / (2.0 * std::f64::consts::LN_2).sqrt()).max(params.min_threshold),
    };
    let mut k = threshold_of(&residuals);
    let mut iterations = 0;
    while iterations < params.max_iterations {
        iterations += 1;
        let new_weights: Vec<f64> = residuals
            .iter()
            .map(|&r| if r <= k { 1.0 } else { k / r })
            .collect();
        let change = new_weights
            .iter()
            .zip(&weights)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        weights = new_weights;
        if change <= params.tolerance && iterations > 1 {
            break;
        }
        model = fit_weighted(&weights)?;
        residuals = (0..n).map(|i| residual(&model, i)).collect();
        k = threshold_of(&residuals);
    }
    let cut = HUBER_INLIER_FACTOR * k;
    let inliers = residuals.iter().map(|&r| r <= cut).collect();
    Ok(RobustFit {
        model,
        inliers,
        weights,
        residuals,
        threshold: cut,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::solve_rigid::{fit_rigid3_svd, fit_rigid3_svd_weighted};
    use crate::space::ImageUm;
    use mm_core::{Point3, Rigid3, Um, Vector3};
    use nalgebra::UnitQuaternion;

    struct Pairs3 {
        truth: Rigid3<Um, ImageUm>,
        to: Vec<Point3<Um>>,
        from: Vec<Point3<ImageUm>>,
    }

    /// 3-D pairs from a known rigid map, the first `outliers` of them moved 50 µm.
    fn pairs3(outliers: usize) -> Pairs3 {
        let truth = Rigid3::new(
            UnitQuaternion::from_euler_angles(0.1, -0.05, 1.2),
            Vector3::new(100.0, -50.0, 20.0),
        );
        let mut rng = XorShift64Star::new(9);
        let from: Vec<Point3<ImageUm>> = (0..30)
            .map(|_| {
                Point3::new(
                    rng.range(-100.0, 100.0),
                    rng.range(-100.0, 100.0),
                    rng.range(-5.0, 5.0),
                )
            })
            .collect();
        let mut to: Vec<Point3<Um>> = from.iter().map(|&p| truth * p).collect();
        for p in to.iter_mut().take(outliers) {
            p.x += 50.0;
        }
        Pairs3 { truth, to, from }
    }

    #[test]
    fn ransac_and_huber_wrap_a_3d_solver() {
        let Pairs3 { truth, to, from } = pairs3(6);
        let residual = |m: &Rigid3<Um, ImageUm>, i: usize| to[i].distance(&(*m * from[i]));
        let subset = |idx: &[usize]| {
            let t: Vec<_> = idx.iter().map(|&i| to[i]).collect();
            let f: Vec<_> = idx.iter().map(|&i| from[i]).collect();
            fit_rigid3_svd(&t, &f)
        };
        for params in [RansacParams::default(), RansacParams::fixed(0.5)] {
            let fit = ransac(30, 3, &params, subset, residual).unwrap();
            assert_eq!(fit.inlier_count(), 24, "{params:?}");
            assert!(fit.inliers[..6].iter().all(|&b| !b));
            assert!(fit.model.rotation.angle_to(&truth.rotation) < 1e-9);
            assert!(fit.residuals[6..].iter().all(|&r| r < 1e-9));
        }
        let huber = huber_irls(
            30,
            &HuberParams::default(),
            |w| fit_rigid3_svd_weighted(&to, &from, w),
            residual,
        )
        .unwrap();
        assert!(huber.inliers[..6].iter().all(|&b| !b));
        assert!(
            huber.weights[..6].iter().all(|&w| w < 0.01),
            "{:?}",
            &huber.weights[..6]
        );
        // Huber's loss is not redescending: each outlier keeps a pull of k = 0.01 µm (the floor,
        // these data being exact), which leaves a small bias.
        assert!(
            huber.residuals[6..].iter().all(|&r| r < 0.01),
            "{:?}",
            &huber.residuals[6..]
        );
        assert!(huber.model.rotation.angle_to(&truth.rotation) < 1e-4);
    }

    #[test]
    fn ransac_refuses_bad_params_and_hopeless_data() {
        let Pairs3 { to, from, .. } = pairs3(0);
        let residual = |m: &Rigid3<Um, ImageUm>, i: usize| to[i].distance(&(*m * from[i]));
        let fit_all = |_: &[usize]| fit_rigid3_svd(&to, &from);
        assert!(matches!(
            ransac(2, 3, &RansacParams::default(), fit_all, residual),
            Err(CalibError::TooFewPoints { actual: 2, .. })
        ));
        for params in [
            RansacParams::fixed(0.0),
            RansacParams {
                confidence: 1.0,
                ..RansacParams::default()
            },
            RansacParams {
                max_iterations: 0,
                ..RansacParams::default()
            },
            RansacParams {
                min_inlier_fraction: 1.5,
                ..RansacParams::default()
            },
            RansacParams {
                inlier_threshold: InlierThreshold::Auto {
                    sigmas: f64::NAN,
                    floor: 0.01,
                },
                ..RansacParams::default()
            },
        ] {
            assert!(
                matches!(
                    ransac(30, 3, &params, fit_all, residual),
                    Err(CalibError::InvalidParameter { .. })
                ),
                "{params:?}"
            );
        }
        // Every sample refused: nothing found.
        let refuse = |_: &[usize]| -> Result<Rigid3<Um, ImageUm>, CalibError> { Err(CalibError::NoErrors) };
        assert!(matches!(
            ransac(30, 3, &RansacParams::default(), refuse, residual),
            Err(CalibError::RansacFailed { best_inliers: 0, .. })
        ));
        assert!(HuberParams {
            threshold: Some(-1.0),
            ..HuberParams::default()
        }
        .validate()
        .is_err());
    }
}
