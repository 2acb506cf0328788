//! Least-squares affine fits, 2-D and 3-D.
//!
//! Minimises `Σᵢ wᵢ ‖toᵢ − (A·fromᵢ + t)‖²` over any matrix `A` and translation `t`. Setting the
//! derivative in `t` to zero gives `t = c_to − A·c_from` (weighted centroids); with centred
//! points the normal equations are
//!
//! ```text
//! A · Σᵢ wᵢ f′ᵢ f′ᵢᵀ = Σᵢ wᵢ t′ᵢ f′ᵢᵀ      ⇒      A = C_to,from · C_from,from⁻¹
//! ```
//!
//! (the multivariate linear regression of `to` on `from`; Späth, "Fitting affine and orthogonal
//! transformations between two sets of points", 2004, §2). Centring first keeps the 2×2 (3×3)
//! system well conditioned far from the origin. This is the model the simulator's
//! `stage_from_robot` really is: rotation, tilt and per-axis scale errors restricted to the
//! focal plane.

use mm_core::{Affine2, Affine3, Point2, Point3, Space, Vector2, Vector3};
use nalgebra::{Matrix2, Matrix3, Vector2 as NVector2, Vector3 as NVector3};

use crate::check::{common_checks, finite2, finite3, spread2, spread3, Spread};
use crate::error::CalibError;

/// Minimum points for a 2-D affine fit (and they must not be collinear).
pub const MIN_POINTS_AFFINE2: usize = 3;
/// Minimum points for a 3-D affine fit (and they must not be coplanar).
pub const MIN_POINTS_AFFINE3: usize = 4;

const AFFINE2: &str = "2-D affine fit";
const AFFINE3: &str = "3-D affine fit";

/// Below this |det A| relative to the product of the column norms the fitted map is treated as
/// singular (its inverse would amplify rounding by more than 1e12).
const RELATIVE_SINGULAR: f64 = 1e-12;

fn affine2<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
    weights: Option<&[f64]>,
) -> Result<Affine2<To, Src>, CalibError> {
    let finite = || finite2("to", to).and(finite2("from", from));
    let w = common_checks(AFFINE2, MIN_POINTS_AFFINE2, to.len(), from.len(), finite, weights)?;
    let (c_from, scatter_from) = spread2("from", AFFINE2, from, &w, Spread::TwoDirections)?;
    let (c_to, _) = spread2("to", AFFINE2, to, &w, Spread::TwoDirections)?;
    let total: f64 = w.iter().sum();
    let cross = from
        .iter()
        .zip(to)
        .zip(&w)
        .fold(Matrix2::zeros(), |acc, ((f, t), &wi)| {
            let fc = NVector2::new(f.x, f.y) - c_from;
            let tc = NVector2::new(t.x, t.y) - c_to;
            acc + tc * fc.transpose() * wi
        })
        / total;
    let inv = scatter_from.try_inverse().ok_or(CalibError::Collinear {
        set: "from",
        method: AFFINE2,
        aspect_ratio: 0.0,
    })?;
    let a = cross * inv;
    let det = a.determinant();
    let norms = a.column(0).norm() * a.column(1).norm();
    if !(det.is_finite() && det.abs() > RELATIVE_SINGULAR * norms) {
        return Err(CalibError::SingularFit {
            method: AFFINE2,
            determinant: det,
        });
    }
    let t = c_to - a * c_from;
    Ok(Affine2::new(
        [[a[(0, 0)], a[(0, 1)]], [a[(1, 0)], a[(1, 1)]]],
        Vector2::new(t.x, t.y),
    ))
}

/// The least-squares affine map in the plane, `to_from_from` with `toᵢ ≈ A·fromᵢ + t` (six
/// parameters; `A` may include a reflection). Arguments in the order of the name; the sets may be
/// in different units (`robot_from_image = fit_affine2(&robot_um, &image_px)`). Needs three
/// non-collinear points.
///
/// # Errors
/// [`CalibError::LengthMismatch`], [`CalibError::NonFinitePoint`], [`CalibError::TooFewPoints`],
/// [`CalibError::Coincident`], [`CalibError::Collinear`] (either set),
/// [`CalibError::SingularFit`].
pub fn fit_affine2<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
) -> Result<Affine2<To, Src>, CalibError> {
    affine2(to, from, None)
}

/// [`fit_affine2`] with a non-negative weight per pair.
pub fn fit_affine2_weighted<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
    weights: &[f64],
) -> Result<Affine2<To, Src>, CalibError> {
    affine2(to, from, Some(weights))
}

fn affine3<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
    weights: Option<&[f64]>,
) -> Result<Affine3<To, Src>, CalibError> {
    let finite = || finite3("to", to).and(finite3("from", from));
    let w = common_checks(AFFINE3, MIN_POINTS_AFFINE3, to.len(), from.len(), finite, weights)?;
    let (c_from, scatter_from) = spread3("from", AFFINE3, from, &w, Spread::ThreeDirections)?;
    let (c_to, _) = spread3("to", AFFINE3, to, &w, Spread::ThreeDirections)?;
    let total: f64 = w.iter().sum();
    let cross = from
        .iter()
        .zip(to)
        .zip(&w)
        .fold(Matrix3::zeros(), |acc, ((f, t), &wi)| {
            let fc = NVector3::new(f.x, f.y, f.z) - c_from;
            let tc = NVector3::new(t.x, t.y, t.z) - c_to;
            acc + tc * fc.transpose() * wi
        })
        / total;
    let inv = scatter_from.try_inverse().ok_or(CalibError::Coplanar {
        set: "from",
        method: AFFINE3,
        aspect_ratio: 0.0,
    })?;
    let a = cross * inv;
    let det = a.determinant();
    let norms = a.column(0).norm() * a.column(1).norm() * a.column(2).norm();
    if !(det.is_finite() && det.abs() > RELATIVE_SINGULAR * norms) {
        return Err(CalibError::SingularFit {
            method: AFFINE3,
            determinant: det,
        });
    }
    let t = c_to - a * c_from;
    Ok(Affine3::new(a, Vector3::new(t.x, t.y, t.z)))
}

/// The least-squares affine map in 3-D, `toᵢ ≈ A·fromᵢ + t` (twelve parameters). Needs four
/// points not in one plane: a single calibration plane does not determine how the map acts out
/// of that plane, so collect points at two or more heights.
///
/// # Errors
/// As [`fit_affine2`], with [`CalibError::Coplanar`] for points in one plane.
pub fn fit_affine3<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
) -> Result<Affine3<To, Src>, CalibError> {
    affine3(to, from, None)
}

/// [`fit_affine3`] with a non-negative weight per pair.
pub fn fit_affine3_weighted<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
    weights: &[f64],
) -> Result<Affine3<To, Src>, CalibError> {
    affine3(to, from, Some(weights))
}
