//! The metric image space, the typed pixel → micrometre step, and a trait over the transforms.

use mm_core::{
    Affine2, Affine3, Point2, Point3, Px, Rigid2, Rigid3, Similarity2, Similarity3, Space, Vector2,
};

use crate::error::CalibError;

/// The image frame in micrometres: image axes (x right, y down, origin at the centre of the
/// top-left pixel) with coordinates multiplied by the nominal pixel size on the specimen
/// ([`PixelScale`]). In 3-D its z is the focus drive position (µm) at which the tip is sharp.
///
/// A rigid fit needs both sides in the same unit: robot µm against image µm. The nominal µm/px
/// comes from the optics (camera pitch / magnification); whatever error it carries shows up in
/// the rigid fit's residuals, which is how a rigid fit reveals a scale error.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct ImageUm;
impl Space for ImageUm {
    const FRAME: &'static str = "image";
    const UNIT: &'static str = "um";
}

/// The nominal size of a pixel on the specimen: the one typed step from [`Px`] to [`ImageUm`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelScale {
    um_per_px: f64,
}

impl PixelScale {
    /// A pixel of `um_per_px` micrometres on the specimen; must be finite and positive.
    pub fn new(um_per_px: f64) -> Result<Self, CalibError> {
        if !(um_per_px.is_finite() && um_per_px > 0.0) {
            return Err(CalibError::InvalidParameter {
                name: "um_per_px",
                value: um_per_px,
                reason: "must be finite and positive",
            });
        }
        Ok(Self { um_per_px })
    }

    /// Micrometres per pixel.
    pub fn um_per_px(&self) -> f64 {
        self.um_per_px
    }

    /// The map `p_um = um_per_px · p_px` (no rotation, no offset).
    pub fn image_um_from_px(&self) -> Similarity2<ImageUm, Px> {
        Similarity2::new(self.um_per_px, 0.0, Vector2::zero())
    }

    /// The inverse map, `p_px = p_um / um_per_px`.
    pub fn px_from_image_um(&self) -> Similarity2<Px, ImageUm> {
        Similarity2::new(1.0 / self.um_per_px, 0.0, Vector2::zero())
    }

    /// A detection in metric image coordinates.
    pub fn to_image_um(&self, p: Point2<Px>) -> Point2<ImageUm> {
        self.image_um_from_px() * p
    }

    /// A detection in 3-D metric image coordinates: x, y scaled, z the focus position (µm) at
    /// which the tip was sharp.
    pub fn to_image_um3(&self, p: Point2<Px>, focus_z_um: f64) -> Point3<ImageUm> {
        self.to_image_um(p).with_z(focus_z_um)
    }
}

/// A 2-D map from `From` to `To` that the solvers, residuals and RANSAC can apply generically.
pub trait PointTransform2<To: Space, Src: Space> {
    /// Maps a point.
    fn apply(&self, p: Point2<Src>) -> Point2<To>;
}

/// A 3-D map from `From` to `To`.
pub trait PointTransform3<To: Space, Src: Space> {
    /// Maps a point.
    fn apply(&self, p: Point3<Src>) -> Point3<To>;
}

macro_rules! impl_transform {
    ($trait:ident, $point:ident: $($t:ident),+) => {
        $(
            impl<To: Space, Src: Space> $trait<To, Src> for $t<To, Src> {
                #[inline]
                fn apply(&self, p: $point<Src>) -> $point<To> {
                    self.transform_point(p)
                }
            }
        )+
    };
}

impl_transform!(PointTransform2, Point2: Rigid2, Similarity2, Affine2);
impl_transform!(PointTransform3, Point3: Rigid3, Similarity3, Affine3);

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn pixel_scale_is_typed_and_invertible() {
        let scale = PixelScale::new(0.25).unwrap();
        let p = Point2::<Px>::new(100.0, -40.0);
        let um = scale.to_image_um(p);
        assert_eq!(um, Point2::<ImageUm>::new(25.0, -10.0));
        assert!((scale.px_from_image_um() * um).distance(&p) < 1e-12);
        assert_eq!(scale.to_image_um3(p, 7.0).z, 7.0);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                PixelScale::new(bad),
                Err(CalibError::InvalidParameter {
                    name: "um_per_px",
                    ..
                })
            ));
        }
    }
}
