//! Rigid fits from point correspondences: Arun's SVD (the paper's SVDT) and Horn's unit
//! quaternion (QT), in 2-D and 3-D. Also the orthogonal-Procrustes core shared with Umeyama's
//! similarity ([`crate::solve_similarity`]).
//!
//! Every solver minimises, over rotations `R` (det +1) and translations `t`,
//!
//! ```text
//! Σᵢ wᵢ ‖toᵢ − (R·fromᵢ + t)‖²                                              (Arun eq. 2, Horn eq. 1)
//! ```
//!
//! which is the paper's §III-B objective with `to` the robot positions `A'` and `from` the
//! camera positions `B`. Both methods first remove the centroids (the optimal `t` maps the
//! weighted centroid of `from` onto that of `to`: `t = c_to − R·c_from`), then find `R` from the
//! cross-covariance of the centred points. They are two closed forms of the same optimum and
//! agree to rounding.

use mm_core::{Point2, Point3, Rigid2, Rigid3, Space, Vector2, Vector3};
use nalgebra::{Matrix2, Matrix3, Matrix4, Quaternion, Rotation3, SymmetricEigen, UnitQuaternion};
use nalgebra::{Vector2 as NVector2, Vector3 as NVector3};

use crate::check::{common_checks, finite2, finite3, spread2, spread3, Spread};
use crate::error::CalibError;

/// Minimum points for a 2-D rigid or similarity fit.
pub const MIN_POINTS_RIGID2: usize = 2;
/// Minimum points for a 3-D rigid or similarity fit (and they must not be collinear).
pub const MIN_POINTS_RIGID3: usize = 3;

const ARUN2: &str = "2-D rigid fit (Arun SVD)";
const HORN2: &str = "2-D rigid fit (Horn quaternion)";
const ARUN3: &str = "3-D rigid fit (Arun SVD)";
const HORN3: &str = "3-D rigid fit (Horn quaternion)";

/// The solution of an orthogonal Procrustes problem, `to ≈ s·R·from + t`: the rotation, the
/// least-squares scale (Umeyama eq. 42; rigid fits ignore it) and the two weighted centroids,
/// from which `t = c_to − s·R·c_from`.
pub(crate) struct Procrustes<M, V> {
    pub rotation: M,
    pub scale: f64,
    pub c_to: V,
    pub c_from: V,
}

/// `D = diag(1, …, 1, d)` with `d = sign det(V·Uᵀ)` placed at the smallest singular value:
/// the reflection fix of Umeyama (1991, eq. 39–40). Arun et al. (1987, §IV) flip the sign of the
/// column of V belonging to a zero singular value (coplanar points) and declare failure
/// otherwise; Umeyama's rule is the same in that case and returns the best proper rotation in
/// every case.
fn reflection_fix<const D: usize>(singular: &[f64], det_sign: f64) -> [f64; D] {
    let mut d = [1.0; D];
    if det_sign < 0.0 {
        let smallest = (0..D)
            .min_by(|&a, &b| singular[a].total_cmp(&singular[b]))
            .unwrap_or(D - 1);
        d[smallest] = -1.0;
    }
    d
}

/// 2-D orthogonal Procrustes: Arun's SVD with Umeyama's reflection fix.
pub(crate) fn procrustes2<To: Space, Src: Space>(
    method: &'static str,
    to: &[Point2<To>],
    from: &[Point2<Src>],
    w: &[f64],
) -> Result<Procrustes<Matrix2<f64>, NVector2<f64>>, CalibError> {
    let (c_from, scatter_from) = spread2("from", method, from, w, Spread::Distinct)?;
    let (c_to, _) = spread2("to", method, to, w, Spread::Distinct)?;
    let total: f64 = w.iter().sum();
    // Arun's H = Σ qᵢ q′ᵢᵀ (centred source times centred target transposed), weighted.
    let h = from
        .iter()
        .zip(to)
        .zip(w)
        .fold(Matrix2::zeros(), |acc, ((f, t), &wi)| {
            let q = NVector2::new(f.x, f.y) - c_from;
            let q_prime = NVector2::new(t.x, t.y) - c_to;
            acc + q * q_prime.transpose() * wi
        })
        / total;
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(CalibError::Numerical {
            method,
            decomposition: "SVD",
        });
    };
    let v = v_t.transpose();
    let det_sign = (v * u.transpose()).determinant().signum();
    let d = reflection_fix::<2>(svd.singular_values.as_slice(), det_sign);
    let rotation = v * Matrix2::from_diagonal(&NVector2::new(d[0], d[1])) * u.transpose();
    // Umeyama eq. 42: s = tr(D·Σ) / σ²_from, with σ²_from the (weighted) variance of `from`.
    let trace_ds: f64 = (0..2).map(|k| d[k] * svd.singular_values[k]).sum();
    Ok(Procrustes {
        rotation,
        scale: trace_ds / scatter_from.trace(),
        c_to,
        c_from,
    })
}

/// 3-D orthogonal Procrustes: Arun's SVD with Umeyama's reflection fix.
pub(crate) fn procrustes3<To: Space, Src: Space>(
    method: &'static str,
    to: &[Point3<To>],
    from: &[Point3<Src>],
    w: &[f64],
) -> Result<Procrustes<Matrix3<f64>, NVector3<f64>>, CalibError> {
    let (c_from, scatter_from) = spread3("from", method, from, w, Spread::TwoDirections)?;
    let (c_to, _) = spread3("to", method, to, w, Spread::TwoDirections)?;
    let total: f64 = w.iter().sum();
    let h = from
        .iter()
        .zip(to)
        .zip(w)
        .fold(Matrix3::zeros(), |acc, ((f, t), &wi)| {
            let q = NVector3::new(f.x, f.y, f.z) - c_from;
            let q_prime = NVector3::new(t.x, t.y, t.z) - c_to;
            acc + q * q_prime.transpose() * wi
        })
        / total;
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(CalibError::Numerical {
            method,
            decomposition: "SVD",
        });
    };
    let v = v_t.transpose();
    let det_sign = (v * u.transpose()).determinant().signum();
    let d = reflection_fix::<3>(svd.singular_values.as_slice(), det_sign);
    let rotation = v * Matrix3::from_diagonal(&NVector3::new(d[0], d[1], d[2])) * u.transpose();
    let trace_ds: f64 = (0..3).map(|k| d[k] * svd.singular_values[k]).sum();
    Ok(Procrustes {
        rotation,
        scale: trace_ds / scatter_from.trace(),
        c_to,
        c_from,
    })
}

fn rigid2_svd<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
    weights: Option<&[f64]>,
) -> Result<Rigid2<To, Src>, CalibError> {
    let finite = || finite2("to", to).and(finite2("from", from));
    let w = common_checks(ARUN2, MIN_POINTS_RIGID2, to.len(), from.len(), finite, weights)?;
    let p = procrustes2(ARUN2, to, from, &w)?;
    let angle = p.rotation[(1, 0)].atan2(p.rotation[(0, 0)]);
    let t = p.c_to - p.rotation * p.c_from;
    Ok(Rigid2::new(angle, Vector2::new(t.x, t.y)))
}

/// Arun, Huang & Blostein (1987), "Least-squares fitting of two 3-D point sets" (the paper's
/// ref. 25, SVDT), in the plane: the rigid map `to_from_from` with `toᵢ ≈ R(θ)·fromᵢ + t`.
///
/// With centred points `qᵢ = fromᵢ − c_from`, `q′ᵢ = toᵢ − c_to` and `H = Σ qᵢ q′ᵢᵀ = U Λ Vᵀ`,
/// `R = V·D·Uᵀ` (Arun eq. 9–12), where `D` fixes a reflection: `D = diag(1, sign det(V Uᵀ))`
/// at the smaller singular value (Umeyama 1991, eq. 39). Then `t = c_to − R·c_from`.
///
/// Arguments in the order of the name: `robot_from_image = fit_rigid2_svd(&robot, &image_um)`.
/// Both sets must be in the same unit (see [`crate::ImageUm`]). Needs two distinct points.
///
/// # Errors
/// [`CalibError::LengthMismatch`], [`CalibError::NonFinitePoint`], [`CalibError::TooFewPoints`],
/// [`CalibError::Coincident`] (either set all in one place).
pub fn fit_rigid2_svd<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
) -> Result<Rigid2<To, Src>, CalibError> {
    rigid2_svd(to, from, None)
}

/// [`fit_rigid2_svd`] with a non-negative weight per pair (for IRLS).
pub fn fit_rigid2_svd_weighted<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
    weights: &[f64],
) -> Result<Rigid2<To, Src>, CalibError> {
    rigid2_svd(to, from, Some(weights))
}

fn rigid2_horn<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
    weights: Option<&[f64]>,
) -> Result<Rigid2<To, Src>, CalibError> {
    let finite = || finite2("to", to).and(finite2("from", from));
    let w = common_checks(HORN2, MIN_POINTS_RIGID2, to.len(), from.len(), finite, weights)?;
    let (c_from, _) = spread2("from", HORN2, from, &w, Spread::Distinct)?;
    let (c_to, _) = spread2("to", HORN2, to, &w, Spread::Distinct)?;
    // Horn's sums S_ab = Σ wᵢ a(fromᵢ) b(toᵢ) over centred points; only the combinations that
    // enter the quaternion block for rotations about z are needed.
    let (mut dot, mut cross) = (0.0, 0.0);
    for ((f, t), &wi) in from.iter().zip(to).zip(&w) {
        let (fx, fy) = (f.x - c_from.x, f.y - c_from.y);
        let (tx, ty) = (t.x - c_to.x, t.y - c_to.y);
        dot += wi * (fx * tx + fy * ty); // S_xx + S_yy
        cross += wi * (fx * ty - fy * tx); // S_xy − S_yx
    }
    if dot == 0.0 && cross == 0.0 {
        return Err(CalibError::Numerical {
            method: HORN2,
            decomposition: "quaternion eigenproblem",
        });
    }
    // For q = (cos θ/2, 0, 0, sin θ/2) Horn's N reduces to the block
    // [[S_xx + S_yy, S_xy − S_yx], [S_xy − S_yx, −(S_xx + S_yy)]] (S_zz = 0 in the plane), whose
    // top eigenvector is (cos θ/2, sin θ/2) with θ = atan2(S_xy − S_yx, S_xx + S_yy).
    let angle = cross.atan2(dot);
    let (s, c) = angle.sin_cos();
    let t = Vector2::new(
        c_to.x - (c * c_from.x - s * c_from.y),
        c_to.y - (s * c_from.x + c * c_from.y),
    );
    Ok(Rigid2::new(angle, t))
}

/// Horn (1987), "Closed-form solution of absolute orientation using unit quaternions" (the
/// paper's ref. 26, QT), restricted to rotations about the optical axis: the rigid map
/// `to_from_from` with `toᵢ ≈ R(θ)·fromᵢ + t`.
///
/// Horn's rotation is the unit quaternion maximising `qᵀ N q` (Horn §4, eq. in §4.A), `N` built
/// from the sums `S_ab = Σ a′_from b′_to` of the centred points. For a rotation about z,
/// `q = (cos θ/2, 0, 0, sin θ/2)` and in the plane (`S_zz = 0`) the problem reduces to the 2×2
/// block `[[S_xx+S_yy, S_xy−S_yx], [S_xy−S_yx, −(S_xx+S_yy)]]`, whose top eigenvector gives
/// `θ = atan2(S_xy − S_yx, S_xx + S_yy)`; then `t = c_to − R·c_from` (Horn §2.C).
///
/// Arguments in the order of the name; same units on both sides; two distinct points.
///
/// # Errors
/// As [`fit_rigid2_svd`].
pub fn fit_rigid2_horn<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
) -> Result<Rigid2<To, Src>, CalibError> {
    rigid2_horn(to, from, None)
}

/// [`fit_rigid2_horn`] with a non-negative weight per pair.
pub fn fit_rigid2_horn_weighted<To: Space, Src: Space>(
    to: &[Point2<To>],
    from: &[Point2<Src>],
    weights: &[f64],
) -> Result<Rigid2<To, Src>, CalibError> {
    rigid2_horn(to, from, Some(weights))
}

fn rigid3_svd<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
    weights: Option<&[f64]>,
) -> Result<Rigid3<To, Src>, CalibError> {
    let finite = || finite3("to", to).and(finite3("from", from));
    let w = common_checks(ARUN3, MIN_POINTS_RIGID3, to.len(), from.len(), finite, weights)?;
    let p = procrustes3(ARUN3, to, from, &w)?;
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(p.rotation));
    let t = p.c_to - p.rotation * p.c_from;
    Ok(Rigid3::new(rotation, Vector3::new(t.x, t.y, t.z)))
}

/// Arun, Huang & Blostein (1987) in 3-D (SVDT): `toᵢ ≈ R·fromᵢ + t`, `R = V·D·Uᵀ` from the SVD
/// of `H = Σ qᵢ q′ᵢᵀ` (Arun eq. 9–12) with the reflection fix `D` (Umeyama eq. 39), which also
/// covers Arun's coplanar case (a zero singular value): the calibration trajectory lies in one
/// plane, and the fit is still unique as long as the points are not collinear.
///
/// # Errors
/// As [`fit_rigid2_svd`], and [`CalibError::Collinear`] (rotation about the line undetermined);
/// needs three points.
pub fn fit_rigid3_svd<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
) -> Result<Rigid3<To, Src>, CalibError> {
    rigid3_svd(to, from, None)
}

/// [`fit_rigid3_svd`] with a non-negative weight per pair.
pub fn fit_rigid3_svd_weighted<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
    weights: &[f64],
) -> Result<Rigid3<To, Src>, CalibError> {
    rigid3_svd(to, from, Some(weights))
}

fn rigid3_horn<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
    weights: Option<&[f64]>,
) -> Result<Rigid3<To, Src>, CalibError> {
    let finite = || finite3("to", to).and(finite3("from", from));
    let w = common_checks(HORN3, MIN_POINTS_RIGID3, to.len(), from.len(), finite, weights)?;
    let (c_from, _) = spread3("from", HORN3, from, &w, Spread::TwoDirections)?;
    let (c_to, _) = spread3("to", HORN3, to, &w, Spread::TwoDirections)?;
    // M = Σ wᵢ r′_from r′_toᵀ, so M[(a, b)] = S_ab of Horn §4.A.
    let m = from
        .iter()
        .zip(to)
        .zip(&w)
        .fold(Matrix3::zeros(), |acc, ((f, t), &wi)| {
            let a = NVector3::new(f.x, f.y, f.z) - c_from;
            let b = NVector3::new(t.x, t.y, t.z) - c_to;
            acc + a * b.transpose() * wi
        });
    let s = |a: usize, b: usize| m[(a, b)];
    let (sxx, sxy, sxz) = (s(0, 0), s(0, 1), s(0, 2));
    let (syx, syy, syz) = (s(1, 0), s(1, 1), s(1, 2));
    let (szx, szy, szz) = (s(2, 0), s(2, 1), s(2, 2));
    // Horn's symmetric 4×4 N (§4.A); the rotation is its top eigenvector.
    #[rustfmt::skip]
    let n = Matrix4::new(
        sxx + syy + szz, syz - szy,       szx - sxz,        sxy - syx,
        syz - szy,       sxx - syy - szz, sxy + syx,        szx + sxz,
        szx - sxz,       sxy + syx,       -sxx + syy - szz, syz + szy,
        sxy - syx,       szx + sxz,       syz + szy,        -sxx - syy + szz,
    );
    let eig = SymmetricEigen::new(n);
    let top = eig
        .eigenvalues
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(k, _)| k)
        .ok_or(CalibError::Numerical {
            method: HORN3,
            decomposition: "quaternion eigenproblem",
        })?;
    let q = eig.eigenvectors.column(top);
    if !q.iter().all(|v| v.is_finite()) || q.norm() == 0.0 {
        return Err(CalibError::Numerical {
            method: HORN3,
            decomposition: "quaternion eigenproblem",
        });
    }
    let rotation = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    let t = c_to - rotation * c_from;
    Ok(Rigid3::new(rotation, Vector3::new(t.x, t.y, t.z)))
}

/// Horn (1987) in 3-D (QT): `toᵢ ≈ R·fromᵢ + t` with `R` the unit quaternion that is the
/// eigenvector of the largest eigenvalue of Horn's symmetric 4×4 matrix `N` (§4.A), built from
/// `S_ab = Σ a′_from b′_to` over centred points; `t = c_to − R·c_from` (§2.C).
///
/// # Errors
/// As [`fit_rigid3_svd`].
pub fn fit_rigid3_horn<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
) -> Result<Rigid3<To, Src>, CalibError> {
    rigid3_horn(to, from, None)
}

/// [`fit_rigid3_horn`] with a non-negative weight per pair.
pub fn fit_rigid3_horn_weighted<To: Space, Src: Space>(
    to: &[Point3<To>],
    from: &[Point3<Src>],
    weights: &[f64],
) -> Result<Rigid3<To, Src>, CalibError> {
    rigid3_horn(to, from, Some(weights))
}
