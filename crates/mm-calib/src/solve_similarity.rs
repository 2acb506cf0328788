//! Umeyama's similarity fit: rotation, uniform scale and translation, in 2-D and 3-D.
//!
//! Umeyama (1991), "Least-squares estimation of transformation parameters between two point
//! patterns", minimises `Σᵢ wᵢ ‖toᵢ − (s·R·fromᵢ + t)‖²` (eq. 1). With the centroids removed and
//! `Σ_xy = Σᵢ wᵢ (toᵢ − c_to)(fromᵢ − c_from)ᵀ / Σ wᵢ = U D Vᵀ` (eq. 38), the optimum is
//!
//! ```text
//! R = U S Vᵀ,   S = diag(1, …, 1, sign det(U Vᵀ))                            (eq. 39–40)
//! s = tr(D S) / σ²_from                                                      (eq. 42)
//! t = c_to − s·R·c_from                                                      (eq. 41)
//! ```
//!
//! (`Σ_xy` is the transpose of Arun's `H`, so the rotation is the one of [`crate::fit_rigid2_svd`].)
//! Fitted from robot µm to image px, `s` is the measured µm per pixel; the residual reveals what a
//! uniform scale cannot explain (per-axis scale error, shear).

use mm_core::{Point2, Point3, Similarity2, Similarity3, Space, Vector2, Vector3};
use nalgebra::{Rotation3, UnitQuaternion};

use crate::check::{common_checks, finite2, finite3};
use crate::error::CalibError;
use crate::solve_rigid::{procrustes2, procrustes3, MIN_POINTS_RIGID2, MIN_POINTS_RIGID3};

const UMEYAMA2: &str = "2-D similarity fit (Umeyama)";
const UMEYAMA3: &str = "3-D similarity fit (Umeyama)";

fn check_scale(method: &'static str, scale: f64, dims: i32) -> Result<(), CalibError> {
    if scale.is_finite() && scale > 0.0 {
        Ok(())
    } else {
        Err(CalibError::SingularFit {
            method,
            determinant: scale.powi(dims),
        })
    }
}

fn similarity2<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
    weights: Option<&[f64]>,
) -> Result<Similarity2<To, Src>, CalibError> {
    let finite = || finite2("to", to).and(finite2("from", from));
    let w = common_checks(UMEYAMA2, MIN_POINTS_RIGID2, to.len(), from.len(), finite, weights)?;
    let p = procrustes2(UMEYAMA2, to, from, &w)?;
    check_scale(UMEYAMA2, p.scale, 2)?;
    let angle = p.rotation[(1, 0)].atan2(p.rotation[(0, 0)]);
    let t = p.c_to - p.rotation * p.c_from * p.scale;
    Ok(Similarity2::new(p.scale, angle, Vector2::new(t.x, t.y)))
}

/// Umeyama's similarity in the plane: `to_from_from` with `toᵢ ≈ s·R(θ)·fromᵢ + t` (eq. 39–42
/// in 2-D). Arguments in the order of the name; the two sets may be in different units (image px
/// against robot µm: `s` is then µm/px). Needs two distinct points (collinear points are fine in
/// 2-D: two points fix a similarity).
///
/// # Errors
/// [`CalibError::LengthMismatch`], [`CalibError::NonFinitePoint`], [`CalibError::TooFewPoints`],
/// [`CalibError::Coincident`], [`CalibError::SingularFit`] (a zero scale: no proper similarity
/// fits at all, e.g. mirrored points of a symmetric pattern).
pub fn fit_similarity2_umeyama<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
) -> Result<Similarity2<To, Src>, CalibError> {
    similarity2(to, from, None)
}

/// [`fit_similarity2_umeyama`] with a non-negative weight per pair.
pub fn fit_similarity2_umeyama_weighted<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
    weights: &[f64],
) -> Result<Similarity2<To, Src>, CalibError> {
    similarity2(to, from, Some(weights))
}

fn similarity3<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
    weights: Option<&[f64]>,
) -> Result<Similarity3<To, Src>, CalibError> {
    let finite = || finite3("to", to).and(finite3("from", from));
    let w = common_checks(UMEYAMA3, MIN_POINTS_RIGID3, to.len(), from.len(), finite, weights)?;
    let p = procrustes3(UMEYAMA3, to, from, &w)?;
    check_scale(UMEYAMA3, p.scale, 3)?;
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(p.rotation));
    let t = p.c_to - p.rotation * p.c_from * p.scale;
    Ok(Similarity3::new(p.scale, rotation, Vector3::new(t.x, t.y, t.z)))
}

/// Umeyama's similarity in 3-D: `toᵢ ≈ s·R·fromᵢ + t` (eq. 39–42). Needs three non-collinear
/// points; coplanar points (one calibration plane) are fine.
///
/// # Errors
/// As [`fit_similarity2_umeyama`], and [`CalibError::Collinear`].
pub fn fit_similarity3_umeyama<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
) -> Result<Similarity3<To, Src>, CalibError> {
    similarity3(to, from, None)
}

/// [`fit_similarity3_umeyama`] with a non-negative weight per pair.
pub fn fit_similarity3_umeyama_weighted<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
    weights: &[f64],
) -> Result<Similarity3<To, Src>, CalibError> {
    similarity3(to, from, Some(weights))
}
