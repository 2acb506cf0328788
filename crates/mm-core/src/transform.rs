//! Rigid, similarity and affine transforms between typed spaces.
//!
//! # Naming convention
//! A transform that takes coordinates in space `B` to space `A` has type `X<A, B>` and is named
//! `a_from_b`; it reads right to left, and compositions chain by matching inner names:
//!
//! ```
//! use mm_core::{Point2, Px, Um, Similarity2};
//! let robot_from_image = Similarity2::<Um, Px>::new(0.2, 0.1, mm_core::Vector2::new(5.0, -3.0));
//! let tip_in_image = Point2::<Px>::new(640.0, 512.0);
//! let tip_in_robot = robot_from_image * tip_in_image;
//! let image_from_robot = robot_from_image.inverse();
//! let back = image_from_robot * tip_in_robot;
//! assert!(back.distance(&tip_in_image) < 1e-9);
//! ```
//!
//! Every transform maps `p ↦ L·p + t` with `L` a rotation (rigid), a scaled rotation (similarity)
//! or any invertible matrix (affine). Angles are in radians, counter-clockwise in a y-up frame
//! (which is clockwise on screen for the image frame, whose y points down).

use std::marker::PhantomData;
use std::ops::Mul;

use nalgebra::{Matrix2, Matrix3, Rotation3, UnitQuaternion, Vector3 as NVector3};

use crate::error::CoreError;
use crate::units::{Point2, Point3, Space, Vector2, Vector3};

/// Determinants below this magnitude make an affine map non-invertible for our purposes.
const SINGULAR_DETERMINANT: f64 = 1e-12;

/// A rotation and a translation in 2-D: `p ↦ R(θ)·p + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid2<To: Space, Src: Space> {
    /// Rotation angle θ in radians.
    pub rotation_rad: f64,
    /// Translation, in the destination space.
    pub translation: Vector2<To>,
    _from: PhantomData<Src>,
}

/// A uniform scale, a rotation and a translation in 2-D: `p ↦ s·R(θ)·p + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity2<To: Space, Src: Space> {
    /// Scale factor s (destination units per source unit); positive.
    pub scale: f64,
    /// Rotation angle θ in radians.
    pub rotation_rad: f64,
    /// Translation, in the destination space.
    pub translation: Vector2<To>,
    _from: PhantomData<Src>,
}

/// A general invertible linear map and a translation in 2-D: `p ↦ A·p + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine2<To: Space, Src: Space> {
    /// Row-major linear part `[[a00, a01], [a10, a11]]`.
    pub matrix: [[f64; 2]; 2],
    /// Translation, in the destination space.
    pub translation: Vector2<To>,
    _from: PhantomData<Src>,
}

/// A rotation and a translation in 3-D: `p ↦ R·p + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid3<To: Space, Src: Space> {
    /// The rotation as a unit quaternion.
    pub rotation: UnitQuaternion<f64>,
    /// Translation, in the destination space.
    pub translation: Vector3<To>,
    _from: PhantomData<Src>,
}

/// A uniform scale, a rotation and a translation in 3-D: `p ↦ s·R·p + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity3<To: Space, Src: Space> {
    /// Scale factor s; positive.
    pub scale: f64,
    /// The rotation as a unit quaternion.
    pub rotation: UnitQuaternion<f64>,
    /// Translation, in the destination space.
    pub translation: Vector3<To>,
    _from: PhantomData<Src>,
}

/// A general invertible linear map and a translation in 3-D: `p ↦ A·p + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine3<To: Space, Src: Space> {
    /// The linear part.
    pub matrix: Matrix3<f64>,
    /// Translation, in the destination space.
    pub translation: Vector3<To>,
    _from: PhantomData<Src>,
}

#[inline]
fn rotate2(theta: f64, x: f64, y: f64) -> (f64, f64) {
    let (s, c) = theta.sin_cos();
    (c * x - s * y, s * x + c * y)
}

impl<To: Space, Src: Space> Rigid2<To, Src> {
    /// Builds `p ↦ R(rotation_rad)·p + translation`.
    pub fn new(rotation_rad: f64, translation: Vector2<To>) -> Self {
        Self {
            rotation_rad,
            translation,
            _from: PhantomData,
        }
    }
    /// The identity between two spaces that share axes and units.
    pub fn identity() -> Self {
        Self::new(0.0, Vector2::zero())
    }
    /// Maps a point.
    #[inline]
    pub fn transform_point(&self, p: Point2<Src>) -> Point2<To> {
        let (x, y) = rotate2(self.rotation_rad, p.x, p.y);
        Point2::new(x + self.translation.x, y + self.translation.y)
    }
    /// Maps a displacement (rotation only).
    #[inline]
    pub fn transform_vector(&self, v: Vector2<Src>) -> Vector2<To> {
        let (x, y) = rotate2(self.rotation_rad, v.x, v.y);
        Vector2::new(x, y)
    }
    /// The inverse map, `from_to`.
    pub fn inverse(&self) -> Rigid2<Src, To> {
        let (x, y) = rotate2(-self.rotation_rad, self.translation.x, self.translation.y);
        Rigid2::new(-self.rotation_rad, Vector2::new(-x, -y))
    }
}

impl<To: Space, Src: Space> Similarity2<To, Src> {
    /// Builds `p ↦ scale·R(rotation_rad)·p + translation`.
    pub fn new(scale: f64, rotation_rad: f64, translation: Vector2<To>) -> Self {
        Self {
            scale,
            rotation_rad,
            translation,
            _from: PhantomData,
        }
    }
    /// Maps a point.
    #[inline]
    pub fn transform_point(&self, p: Point2<Src>) -> Point2<To> {
        let (x, y) = rotate2(self.rotation_rad, p.x, p.y);
        Point2::new(
            self.scale * x + self.translation.x,
            self.scale * y + self.translation.y,
        )
    }
    /// Maps a displacement (scale and rotation).
    #[inline]
    pub fn transform_vector(&self, v: Vector2<Src>) -> Vector2<To> {
        let (x, y) = rotate2(self.rotation_rad, v.x, v.y);
        Vector2::new(self.scale * x, self.scale * y)
    }
    /// The inverse map. Fails for a zero or non-finite scale.
    pub fn try_inverse(&self) -> Result<Similarity2<Src, To>, CoreError> {
        if !(self.scale.is_finite() && self.scale.abs() > SINGULAR_DETERMINANT) {
            return Err(CoreError::SingularTransform {
                determinant: self.scale * self.scale,
            });
        }
        let inv_scale = 1.0 / self.scale;
        let (x, y) = rotate2(-self.rotation_rad, self.translation.x, self.translation.y);
        Ok(Similarity2::new(
            inv_scale,
            -self.rotation_rad,
            Vector2::new(-x * inv_scale, -y * inv_scale),
        ))
    }
    /// The inverse map.
    ///
    /// # Panics
    /// When the scale is zero or not finite; use [`Self::try_inverse`] on untrusted values.
    pub fn inverse(&self) -> Similarity2<Src, To> {
        match self.try_inverse() {
            Ok(inv) => inv,
            Err(e) => panic!("{e}"),
        }
    }
}

impl<To: Space, Src: Space> Affine2<To, Src> {
    /// Builds `p ↦ matrix·p + translation` (row-major matrix).
    pub fn new(matrix: [[f64; 2]; 2], translation: Vector2<To>) -> Self {
        Self {
            matrix,
            translation,
            _from: PhantomData,
        }
    }
    /// Maps a point.
    #[inline]
    pub fn transform_point(&self, p: Point2<Src>) -> Point2<To> {
        let m = &self.matrix;
        Point2::new(
            m[0][0] * p.x + m[0][1] * p.y + self.translation.x,
            m[1][0] * p.x + m[1][1] * p.y + self.translation.y,
        )
    }
    /// Maps a displacement (linear part only).
    #[inline]
    pub fn transform_vector(&self, v: Vector2<Src>) -> Vector2<To> {
        let m = &self.matrix;
        Vector2::new(m[0][0] * v.x + m[0][1] * v.y, m[1][0] * v.x + m[1][1] * v.y)
    }
    /// Determinant of the linear part.
    pub fn determinant(&self) -> f64 {
        let m = &self.matrix;
        m[0][0] * m[1][1] - m[0][1] * m[1][0]
    }
    /// The inverse map, or an error when the linear part is singular.
    pub fn try_inverse(&self) -> Result<Affine2<Src, To>, CoreError> {
        let det = self.determinant();
        if !(det.is_finite() && det.abs() > SINGULAR_DETERMINANT) {
            return Err(CoreError::SingularTransform { determinant: det });
        }
        let m = Matrix2::new(
            self.matrix[0][0],
            self.matrix[0][1],
            self.matrix[1][0],
            self.matrix[1][1],
        );
        let inv = m
            .try_inverse()
            .ok_or(CoreError::SingularTransform { determinant: det })?;
        let t = inv * nalgebra::Vector2::new(self.translation.x, self.translation.y);
        Ok(Affine2::new(
            [[inv[(0, 0)], inv[(0, 1)]], [inv[(1, 0)], inv[(1, 1)]]],
            Vector2::new(-t.x, -t.y),
        ))
    }
}

impl<To: Space, Src: Space> Rigid3<To, Src> {
    /// Builds `p ↦ rotation·p + translation`.
    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<To>) -> Self {
        Self {
            rotation,
            translation,
            _from: PhantomData,
        }
    }
    /// The identity between two spaces that share axes and units.
    pub fn identity() -> Self {
        Self::new(UnitQuaternion::identity(), Vector3::zero())
    }
    /// Maps a point.
    #[inline]
    pub fn transform_point(&self, p: Point3<Src>) -> Point3<To> {
        let r = self.rotation * NVector3::new(p.x, p.y, p.z);
        Point3::new(
            r.x + self.translation.x,
            r.y + self.translation.y,
            r.z + self.translation.z,
        )
    }
    /// Maps a displacement (rotation only).
    #[inline]
    pub fn transform_vector(&self, v: Vector3<Src>) -> Vector3<To> {
        let r = self.rotation * NVector3::new(v.x, v.y, v.z);
        Vector3::new(r.x, r.y, r.z)
    }
    /// The inverse map.
    pub fn inverse(&self) -> Rigid3<Src, To> {
        let inv = self.rotation.inverse();
        let t = inv * NVector3::new(self.translation.x, self.translation.y, self.translation.z);
        Rigid3::new(inv, Vector3::new(-t.x, -t.y, -t.z))
    }
}

impl<To: Space, Src: Space> Similarity3<To, Src> {
    /// Builds `p ↦ scale·rotation·p + translation`.
    pub fn new(scale: f64, rotation: UnitQuaternion<f64>, translation: Vector3<To>) -> Self {
        Self {
            scale,
            rotation,
            translation,
            _from: PhantomData,
        }
    }
    /// Maps a point.
    #[inline]
    pub fn transform_point(&self, p: Point3<Src>) -> Point3<To> {
        let r = self.rotation * NVector3::new(p.x, p.y, p.z) * self.scale;
        Point3::new(
            r.x + self.translation.x,
            r.y + self.translation.y,
            r.z + self.translation.z,
        )
    }
    /// Maps a displacement (scale and rotation).
    #[inline]
    pub fn transform_vector(&self, v: Vector3<Src>) -> Vector3<To> {
        let r = self.rotation * NVector3::new(v.x, v.y, v.z) * self.scale;
        Vector3::new(r.x, r.y, r.z)
    }
    /// The inverse map. Fails for a zero or non-finite scale.
    pub fn try_inverse(&self) -> Result<Similarity3<Src, To>, CoreError> {
        if !(self.scale.is_finite() && self.scale.abs() > SINGULAR_DETERMINANT) {
            return Err(CoreError::SingularTransform {
                determinant: self.scale.powi(3),
            });
        }
        let inv_rot = self.rotation.inverse();
        let inv_scale = 1.0 / self.scale;
        let t = inv_rot * NVector3::new(self.translation.x, self.translation.y, self.translation.z);
        Ok(Similarity3::new(
            inv_scale,
            inv_rot,
            Vector3::new(-t.x * inv_scale, -t.y * inv_scale, -t.z * inv_scale),
        ))
    }
}

impl<To: Space, Src: Space> Affine3<To, Src> {
    /// Builds `p ↦ matrix·p + translation`.
    pub fn new(matrix: Matrix3<f64>, translation: Vector3<To>) -> Self {
        Self {
            matrix,
            translation,
            _from: PhantomData,
        }
    }
    /// Maps a point.
    #[inline]
    pub fn transform_point(&self, p: Point3<Src>) -> Point3<To> {
        let r = self.matrix * NVector3::new(p.x, p.y, p.z);
        Point3::new(
            r.x + self.translation.x,
            r.y + self.translation.y,
            r.z + self.translation.z,
        )
    }
    /// Maps a displacement (linear part only).
    #[inline]
    pub fn transform_vector(&self, v: Vector3<Src>) -> Vector3<To> {
        let r = self.matrix * NVector3::new(v.x, v.y, v.z);
        Vector3::new(r.x, r.y, r.z)
    }
    /// The inverse map, or an error when the linear part is singular.
    pub fn try_inverse(&self) -> Result<Affine3<Src, To>, CoreError> {
        let det = self.matrix.determinant();
        if !(det.is_finite() && det.abs() > SINGULAR_DETERMINANT) {
            return Err(CoreError::SingularTransform { determinant: det });
        }
        let inv = self
            .matrix
            .try_inverse()
            .ok_or(CoreError::SingularTransform { determinant: det })?;
        let t = inv * NVector3::new(self.translation.x, self.translation.y, self.translation.z);
        Ok(Affine3::new(inv, Vector3::new(-t.x, -t.y, -t.z)))
    }
}

impl<To: Space, Src: Space> From<Rigid2<To, Src>> for Similarity2<To, Src> {
    fn from(r: Rigid2<To, Src>) -> Self {
        Similarity2::new(1.0, r.rotation_rad, r.translation)
    }
}

impl<To: Space, Src: Space> From<Similarity2<To, Src>> for Affine2<To, Src> {
    fn from(s: Similarity2<To, Src>) -> Self {
        let (sin, cos) = s.rotation_rad.sin_cos();
        Affine2::new(
            [[s.scale * cos, -s.scale * sin], [s.scale * sin, s.scale * cos]],
            s.translation,
        )
    }
}

impl<To: Space, Src: Space> From<Rigid2<To, Src>> for Affine2<To, Src> {
    fn from(r: Rigid2<To, Src>) -> Self {
        Similarity2::from(r).into()
    }
}

impl<To: Space, Src: Space> From<Rigid3<To, Src>> for Similarity3<To, Src> {
    fn from(r: Rigid3<To, Src>) -> Self {
        Similarity3::new(1.0, r.rotation, r.translation)
    }
}

impl<To: Space, Src: Space> From<Similarity3<To, Src>> for Affine3<To, Src> {
    fn from(s: Similarity3<To, Src>) -> Self {
        let rot: Rotation3<f64> = s.rotation.to_rotation_matrix();
        Affine3::new(rot.matrix() * s.scale, s.translation)
    }
}

impl<To: Space, Src: Space> From<Rigid3<To, Src>> for Affine3<To, Src> {
    fn from(r: Rigid3<To, Src>) -> Self {
        Similarity3::from(r).into()
    }
}

macro_rules! apply_ops {
    ($t:ident, $point:ident, $vector:ident) => {
        impl<To: Space, Src: Space> Mul<$point<Src>> for $t<To, Src> {
            type Output = $point<To>;
            #[inline]
            fn mul(self, p: $point<Src>) -> $point<To> {
                self.transform_point(p)
            }
        }
        impl<To: Space, Src: Space> Mul<$vector<Src>> for $t<To, Src> {
            type Output = $vector<To>;
            #[inline]
            fn mul(self, v: $vector<Src>) -> $vector<To> {
                self.transform_vector(v)
            }
        }
        impl<To: Space, Src: Space> Mul<$point<Src>> for &$t<To, Src> {
            type Output = $point<To>;
            #[inline]
            fn mul(self, p: $point<Src>) -> $point<To> {
                self.transform_point(p)
            }
        }
    };
}

apply_ops!(Rigid2, Point2, Vector2);
apply_ops!(Similarity2, Point2, Vector2);
apply_ops!(Affine2, Point2, Vector2);
apply_ops!(Rigid3, Point3, Vector3);
apply_ops!(Similarity3, Point3, Vector3);
apply_ops!(Affine3, Point3, Vector3);

// Composition: `a_from_b * b_from_c = a_from_c`. Composing rotations adds their angles, which
// clippy's `suspicious_arithmetic_impl` flags inside a `Mul`; that is the intent here.
#[allow(clippy::suspicious_arithmetic_impl)]
impl<A: Space, B: Space, C: Space> Mul<Rigid2<B, C>> for Rigid2<A, B> {
    type Output = Rigid2<A, C>;
    fn mul(self, rhs: Rigid2<B, C>) -> Rigid2<A, C> {
        let t = self.transform_point(rhs.translation.to_point().cast_space());
        Rigid2::new(self.rotation_rad + rhs.rotation_rad, t.to_vector())
    }
}

#[allow(clippy::suspicious_arithmetic_impl)]
impl<A: Space, B: Space, C: Space> Mul<Similarity2<B, C>> for Similarity2<A, B> {
    type Output = Similarity2<A, C>;
    fn mul(self, rhs: Similarity2<B, C>) -> Similarity2<A, C> {
        let t = self.transform_point(rhs.translation.to_point().cast_space());
        Similarity2::new(
            self.scale * rhs.scale,
            self.rotation_rad + rhs.rotation_rad,
            t.to_vector(),
        )
    }
}

impl<A: Space, B: Space, C: Space> Mul<Affine2<B, C>> for Affine2<A, B> {
    type Output = Affine2<A, C>;
    fn mul(self, rhs: Affine2<B, C>) -> Affine2<A, C> {
        let (a, b) = (&self.matrix, &rhs.matrix);
        let mut m = [[0.0; 2]; 2];
        for (row, out_row) in m.iter_mut().enumerate() {
            for (col, out) in out_row.iter_mut().enumerate() {
                *out = a[row][0] * b[0][col] + a[row][1] * b[1][col];
            }
        }
        let t = self.transform_point(rhs.translation.to_point().cast_space());
        Affine2::new(m, t.to_vector())
    }
}

impl<A: Space, B: Space, C: Space> Mul<Rigid3<B, C>> for Rigid3<A, B> {
    type Output = Rigid3<A, C>;
    fn mul(self, rhs: Rigid3<B, C>) -> Rigid3<A, C> {
        let t = self.transform_point(rhs.translation.to_point().cast_space());
        Rigid3::new(self.rotation * rhs.rotation, t.to_vector())
    }
}

impl<A: Space, B: Space, C: Space> Mul<Affine3<B, C>> for Affine3<A, B> {
    type Output = Affine3<A, C>;
    fn mul(self, rhs: Affine3<B, C>) -> Affine3<A, C> {
        let t = self.transform_point(rhs.translation.to_point().cast_space());
        Affine3::new(self.matrix * rhs.matrix, t.to_vector())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::{Px, Um};
    use proptest::prelude::*;

    fn angle() -> impl Strategy<Value = f64> {
        -std::f64::consts::PI..std::f64::consts::PI
    }
    fn coord() -> impl Strategy<Value = f64> {
        -1e4..1e4f64
    }
    fn close2<S: Space>(a: Point2<S>, b: Point2<S>, tol: f64) -> bool {
        a.distance(&b) <= tol * (1.0 + a.to_vector().norm())
    }
    fn close3<S: Space>(a: Point3<S>, b: Point3<S>, tol: f64) -> bool {
        a.distance(&b) <= tol * (1.0 + a.to_vector().norm())
    }

    proptest! {
        #[test]
        fn rigid2_inverse_roundtrip(th in angle(), tx in coord(), ty in coord(), px in coord(), py in coord()) {
            let robot_from_image = Rigid2::<Um, Px>::new(th, Vector2::new(tx, ty));
            let p = Point2::<Px>::new(px, py);
            let back = robot_from_image.inverse() * (robot_from_image * p);
            prop_assert!(close2(back, p, 1e-12));
            // Distances are preserved.
            let q = Point2::<Px>::new(py, px);
            let d0 = p.distance(&q);
            let d1 = (robot_from_image * p).distance(&(robot_from_image * q));
            prop_assert!((d0 - d1).abs() <= 1e-9 * (1.0 + d0));
        }

        #[test]
        fn similarity2_compose_with_inverse_is_identity(s in 0.01..100.0f64, th in angle(), tx in coord(), ty in coord(), px in coord(), py in coord()) {
            let a_from_b = Similarity2::<Um, Px>::new(s, th, Vector2::new(tx, ty));
            let b_from_a = a_from_b.try_inverse().unwrap();
            let p = Point2::<Px>::new(px, py);
            let identity = b_from_a * a_from_b;
            prop_assert!(close2(identity * p, p, 1e-9));
            prop_assert!((identity.scale - 1.0).abs() < 1e-12);
        }

        #[test]
        fn affine2_matches_similarity_and_inverts(s in 0.01..100.0f64, th in angle(), tx in coord(), ty in coord(), px in coord(), py in coord()) {
            let sim = Similarity2::<Um, Px>::new(s, th, Vector2::new(tx, ty));
            let aff: Affine2<Um, Px> = sim.into();
            let p = Point2::<Px>::new(px, py);
            prop_assert!(close2(aff * p, sim * p, 1e-12));
            let inv = aff.try_inverse().unwrap();
            prop_assert!(close2(inv * (aff * p), p, 1e-9));
        }

        #[test]
        fn affine2_composition_is_associative_with_application(
            m in prop::array::uniform4(-3.0..3.0f64), t in prop::array::uniform2(coord()),
            n in prop::array::uniform4(-3.0..3.0f64), u in prop::array::uniform2(coord()),
            px in coord(), py in coord())
        {
            let a_from_b = Affine2::<Um, Px>::new([[m[0], m[1]], [m[2], m[3]]], Vector2::new(t[0], t[1]));
            let b_from_c = Affine2::<Px, Px>::new([[n[0], n[1]], [n[2], n[3]]], Vector2::new(u[0], u[1]));
            let p = Point2::<Px>::new(px, py);
            let lhs = (a_from_b * b_from_c) * p;
            let rhs = a_from_b * (b_from_c * p);
            prop_assert!(close2(lhs, rhs, 1e-9));
        }

        #[test]
        fn rigid3_inverse_roundtrip(r in prop::array::uniform3(angle()), t in prop::array::uniform3(coord()), p in prop::array::uniform3(coord())) {
            let rot = UnitQuaternion::from_euler_angles(r[0], r[1], r[2]);
            let a_from_b = Rigid3::<Um, Px>::new(rot, Vector3::new(t[0], t[1], t[2]));
            let p = Point3::<Px>::new(p[0], p[1], p[2]);
            let identity = a_from_b.inverse() * a_from_b;
            prop_assert!(close3(identity * p, p, 1e-9));
            let aff: Affine3<Um, Px> = a_from_b.into();
            prop_assert!(close3(aff * p, a_from_b * p, 1e-9));
            prop_assert!(close3(aff.try_inverse().unwrap() * (aff * p), p, 1e-9));
        }

        #[test]
        fn similarity3_inverse_roundtrip(s in 0.01..100.0f64, r in prop::array::uniform3(angle()), t in prop::array::uniform3(coord()), p in prop::array::uniform3(coord())) {
            let rot = UnitQuaternion::from_euler_angles(r[0], r[1], r[2]);
            let a_from_b = Similarity3::<Um, Px>::new(s, rot, Vector3::new(t[0], t[1], t[2]));
            let p = Point3::<Px>::new(p[0], p[1], p[2]);
            let back = a_from_b.try_inverse().unwrap() * (a_from_b * p);
            prop_assert!(close3(back, p, 1e-9));
        }
    }

    #[test]
    fn singular_affine_is_an_error() {
        let a = Affine2::<Um, Px>::new([[1.0, 2.0], [2.0, 4.0]], Vector2::zero());
        assert!(matches!(
            a.try_inverse(),
            Err(CoreError::SingularTransform { .. })
        ));
        let s = Similarity2::<Um, Px>::new(0.0, 0.0, Vector2::zero());
        assert!(s.try_inverse().is_err());
    }

    #[test]
    fn rotation_direction_is_documented_one() {
        // +90° takes +x to +y.
        let r = Rigid2::<Px, Px>::new(std::f64::consts::FRAC_PI_2, Vector2::zero());
        let p = r * Point2::new(1.0, 0.0);
        assert!(close2(p, Point2::new(0.0, 1.0), 1e-12));
    }
}
