//! Validation of solver input: lengths, finiteness, weights, and the spread of the points.

use mm_core::{Point2, Point3, Space};
use nalgebra::{Matrix2, Matrix3, SymmetricEigen, Vector2 as NVector2, Vector3 as NVector3};

use crate::error::CalibError;

/// Points whose RMS spread about their centroid is below this fraction of the centroid's
/// distance from the origin are treated as one point: their differences are rounding noise.
pub(crate) const COINCIDENT_RELATIVE: f64 = 1e-9;

/// A point set whose principal standard deviations have a ratio below this is treated as lying
/// on a line (2nd/1st) or in a plane (3rd/1st): e.g. 100 µm of travel with 0.1 nm of width.
pub(crate) const MIN_ASPECT_RATIO: f64 = 1e-6;

/// How spread out a point set must be for a model to be determined.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Spread {
    /// Not all in one place (2-D rigid and similarity).
    Distinct,
    /// Not all on one line (2-D affine; 3-D rigid and similarity).
    TwoDirections,
    /// Not all in one plane (3-D affine).
    ThreeDirections,
}

/// The weights to use: all ones when none are given; otherwise checked to be finite,
/// non-negative, one per point and not all zero.
pub(crate) fn weights_or_ones(weights: Option<&[f64]>, n: usize) -> Result<Vec<f64>, CalibError> {
    let Some(w) = weights else {
        return Ok(vec![1.0; n]);
    };
    if w.len() != n {
        return Err(CalibError::LengthMismatch {
            what: "weights",
            expected: n,
            actual: w.len(),
        });
    }
    if let Some((index, &value)) = w.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= 0.0)) {
        return Err(CalibError::InvalidWeight { index, value });
    }
    if n > 0 && w.iter().sum::<f64>() <= 0.0 {
        return Err(CalibError::InvalidWeight { index: n, value: 0.0 });
    }
    Ok(w.to_vec())
}

/// Checks the pairing, finiteness, weights and count shared by every solver; returns the
/// weights to use.
pub(crate) fn common_checks(
    method: &'static str,
    required: usize,
    to_len: usize,
    from_len: usize,
    finite: impl Fn() -> Result<(), CalibError>,
    weights: Option<&[f64]>,
) -> Result<Vec<f64>, CalibError> {
    if to_len != from_len {
        return Err(CalibError::LengthMismatch {
            what: "from points",
            expected: to_len,
            actual: from_len,
        });
    }
    finite()?;
    let w = weights_or_ones(weights, to_len)?;
    let actual = w.iter().filter(|&&v| v > 0.0).count();
    if actual < required {
        return Err(CalibError::TooFewPoints {
            method,
            required,
            actual,
        });
    }
    Ok(w)
}

pub(crate) fn finite2<S: Space>(set: &'static str, points: &[Point2<S>]) -> Result<(), CalibError> {
    match points.iter().position(|p| !p.is_finite()) {
        Some(index) => Err(CalibError::NonFinitePoint {
            set,
            index,
            point: format!("{:?}", points[index]),
        }),
        None => Ok(()),
    }
}

pub(crate) fn finite3<S: Space>(set: &'static str, points: &[Point3<S>]) -> Result<(), CalibError> {
    match points.iter().position(|p| !p.is_finite()) {
        Some(index) => Err(CalibError::NonFinitePoint {
            set,
            index,
            point: format!("{:?}", points[index]),
        }),
        None => Ok(()),
    }
}

/// Weighted centroid and weighted scatter `Σ wᵢ (pᵢ − c)(pᵢ − c)ᵀ / Σ wᵢ` of a 2-D set.
pub(crate) fn moments2<S: Space>(points: &[Point2<S>], w: &[f64]) -> (NVector2<f64>, Matrix2<f64>) {
    let total: f64 = w.iter().sum();
    let c = points.iter().zip(w).fold(NVector2::zeros(), |acc, (p, &wi)| {
        acc + NVector2::new(p.x, p.y) * wi
    }) / total;
    let s = points.iter().zip(w).fold(Matrix2::zeros(), |acc, (p, &wi)| {
        let d = NVector2::new(p.x, p.y) - c;
        acc + d * d.transpose() * wi
    }) / total;
    (c, s)
}

/// Weighted centroid and scatter of a 3-D set.
pub(crate) fn moments3<S: Space>(points: &[Point3<S>], w: &[f64]) -> (NVector3<f64>, Matrix3<f64>) {
    let total: f64 = w.iter().sum();
    let c = points.iter().zip(w).fold(NVector3::zeros(), |acc, (p, &wi)| {
        acc + NVector3::new(p.x, p.y, p.z) * wi
    }) / total;
    let s = points.iter().zip(w).fold(Matrix3::zeros(), |acc, (p, &wi)| {
        let d = NVector3::new(p.x, p.y, p.z) - c;
        acc + d * d.transpose() * wi
    }) / total;
    (c, s)
}

/// Eigenvalues of a symmetric scatter matrix, largest first, clamped at zero.
fn principal_variances(scatter: &[f64]) -> Vec<f64> {
    let mut v: Vec<f64> = scatter.iter().map(|&x| x.max(0.0)).collect();
    v.sort_by(|a, b| b.total_cmp(a));
    v
}

fn eigenvalues2(s: &Matrix2<f64>) -> Vec<f64> {
    // Closed form for a symmetric 2×2: (a + c)/2 ± √(((a − c)/2)² + b²).
    let (a, b, c) = (s[(0, 0)], s[(0, 1)], s[(1, 1)]);
    let mean = 0.5 * (a + c);
    let radius = (0.5 * (a - c)).hypot(b);
    principal_variances(&[mean + radius, mean - radius])
}

fn eigenvalues3(s: &Matrix3<f64>) -> Vec<f64> {
    let eig = SymmetricEigen::new(*s);
    principal_variances(eig.eigenvalues.as_slice())
}

fn judge(
    set: &'static str,
    method: &'static str,
    centroid_norm: f64,
    variances: &[f64],
    need: Spread,
) -> Result<(), CalibError> {
    let spread = variances.iter().sum::<f64>().sqrt();
    if spread == 0.0 || spread <= COINCIDENT_RELATIVE * centroid_norm {
        return Err(CalibError::Coincident { set, spread });
    }
    let aspect = |k: usize| (variances.get(k).copied().unwrap_or(0.0) / variances[0]).sqrt();
    match need {
        Spread::Distinct => Ok(()),
        Spread::TwoDirections if aspect(1) < MIN_ASPECT_RATIO => Err(CalibError::Collinear {
            set,
            method,
            aspect_ratio: aspect(1),
        }),
        Spread::ThreeDirections if aspect(1) < MIN_ASPECT_RATIO => Err(CalibError::Collinear {
            set,
            method,
            aspect_ratio: aspect(1),
        }),
        Spread::ThreeDirections if aspect(2) < MIN_ASPECT_RATIO => Err(CalibError::Coplanar {
            set,
            method,
            aspect_ratio: aspect(2),
        }),
        _ => Ok(()),
    }
}

/// Fails when a 2-D set is not spread as `need` says; returns its moments.
pub(crate) fn spread2<S: Space>(
    set: &'static str,
    method: &'static str,
    points: &[Point2<S>],
    w: &[f64],
    need: Spread,
) -> Result<(NVector2<f64>, Matrix2<f64>), CalibError> {
    let (c, s) = moments2(points, w);
    judge(set, method, c.norm(), &eigenvalues2(&s), need)?;
    Ok((c, s))
}

/// Fails when a 3-D set is not spread as `need` says; returns its moments.
pub(crate) fn spread3<S: Space>(
    set: &'static str,
    method: &'static str,
    points: &[Point3<S>],
    w: &[f64],
    need: Spread,
) -> Result<(NVector3<f64>, Matrix3<f64>), CalibError> {
    let (c, s) = moments3(points, w);
    judge(set, method, c.norm(), &eigenvalues3(&s), need)?;
    Ok((c, s))
}
