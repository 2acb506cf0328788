//! Points and vectors tagged with the coordinate space they live in.
//!
//! A [`Point2<Px>`] is in the image frame (pixels: x right, y down, origin at the centre of the
//! top-left pixel); a [`Point2<Um>`] or [`Point3<Um>`] is in the robot frame (micrometres, the
//! manipulator's own axes). Mixing them is a type error; crossing between them takes a transform
//! named `a_from_b` (see [`crate::transform`]). Other crates may define further spaces by
//! implementing [`Space`] on a zero-sized marker type.

use std::fmt;
use std::marker::PhantomData;
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// A coordinate space: a frame of reference together with its unit.
pub trait Space: Copy + Clone + fmt::Debug + PartialEq + Default + Send + Sync + 'static {
    /// Name of the frame, used in messages and file headers (`"image"`, `"robot"`).
    const FRAME: &'static str;
    /// Unit symbol of lengths in this space (`"px"`, `"um"`).
    const UNIT: &'static str;
}

/// The image frame, in pixels: x right, y down, origin at the centre of the top-left pixel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Px;
impl Space for Px {
    const FRAME: &'static str = "image";
    const UNIT: &'static str = "px";
}

/// The robot (manipulator) frame, in micrometres, along the manipulator's own axes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Um;
impl Space for Um {
    const FRAME: &'static str = "robot";
    const UNIT: &'static str = "um";
}

macro_rules! tagged {
    ($(#[$doc:meta])* $name:ident { $($field:ident),+ }) => {
        $(#[$doc])*
        #[derive(Clone, Copy, PartialEq)]
        pub struct $name<S: Space> {
            $(
                #[doc = concat!("The ", stringify!($field), " coordinate.")]
                pub $field: f64,
            )+
            _space: PhantomData<S>,
        }

        impl<S: Space> $name<S> {
            /// Builds it from its coordinates in space `S`.
            #[inline]
            pub const fn new($($field: f64),+) -> Self {
                Self { $($field,)+ _space: PhantomData }
            }

            /// All coordinates zero.
            #[inline]
            pub const fn zero() -> Self {
                Self { $($field: 0.0,)+ _space: PhantomData }
            }

            /// True when every coordinate is finite (no NaN or infinity).
            #[inline]
            pub fn is_finite(&self) -> bool {
                true $(&& self.$field.is_finite())+
            }

            /// Reinterprets the same numbers in another space. The name says what it does: use it
            /// only at a boundary where the numbers really are in `T` (e.g. a file header says so).
            #[inline]
            pub const fn cast_space<T: Space>(self) -> $name<T> {
                $name::<T> { $($field: self.$field,)+ _space: PhantomData }
            }
        }

        impl<S: Space> Default for $name<S> {
            fn default() -> Self {
                Self::zero()
            }
        }

        /// Serialised as the array of its coordinates, `[x, y]` or `[x, y, z]` (the space is the
        /// reader's to know, as in a file header).
        impl<S: Space> serde::Serialize for $name<S> {
            fn serialize<Ser: serde::Serializer>(&self, serializer: Ser) -> Result<Ser::Ok, Ser::Error> {
                [$(self.$field),+].serialize(serializer)
            }
        }

        impl<'de, S: Space> serde::Deserialize<'de> for $name<S> {
            fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
                let [$($field),+] = <[f64; [$(stringify!($field)),+].len()]>::deserialize(deserializer)?;
                Ok(Self::new($($field),+))
            }
        }

        impl<S: Space> fmt::Debug for $name<S> {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "{}(", stringify!($name))?;
                let mut first = true;
                $(
                    if !first { write!(f, ", ")?; }
                    first = false;
                    write!(f, "{}", self.$field)?;
                )+
                let _ = first;
                write!(f, " {} {})", S::UNIT, S::FRAME)
            }
        }
    };
}

tagged!(
    /// A position in 2-D space `S`.
    Point2 { x, y }
);
tagged!(
    /// A displacement in 2-D space `S`.
    Vector2 { x, y }
);
tagged!(
    /// A position in 3-D space `S`.
    Point3 { x, y, z }
);
tagged!(
    /// A displacement in 3-D space `S`.
    Vector3 { x, y, z }
);

impl<S: Space> Point2<S> {
    /// Euclidean distance to `other`, in the unit of `S`.
    #[inline]
    pub fn distance(&self, other: &Self) -> f64 {
        (*self - *other).norm()
    }
    /// The displacement from the origin to this point.
    #[inline]
    pub fn to_vector(self) -> Vector2<S> {
        Vector2::new(self.x, self.y)
    }
    /// Lifts the point into 3-D with the given z.
    #[inline]
    pub fn with_z(self, z: f64) -> Point3<S> {
        Point3::new(self.x, self.y, z)
    }
}

impl<S: Space> Vector2<S> {
    /// Euclidean length.
    #[inline]
    pub fn norm(&self) -> f64 {
        self.x.hypot(self.y)
    }
    /// Dot product.
    #[inline]
    pub fn dot(&self, other: &Self) -> f64 {
        self.x * other.x + self.y * other.y
    }
    /// z component of the 3-D cross product: positive when `other` is clockwise of `self` in the
    /// image frame (y down), counter-clockwise in a y-up frame.
    #[inline]
    pub fn cross(&self, other: &Self) -> f64 {
        self.x * other.y - self.y * other.x
    }
    /// The vector scaled to unit length, or `None` for a zero or non-finite vector.
    pub fn normalized(&self) -> Option<Self> {
        let n = self.norm();
        (n > 0.0 && n.is_finite()).then(|| *self / n)
    }
    /// The position reached from the origin by this displacement.
    #[inline]
    pub fn to_point(self) -> Point2<S> {
        Point2::new(self.x, self.y)
    }
}

impl<S: Space> Point3<S> {
    /// Euclidean distance to `other`.
    #[inline]
    pub fn distance(&self, other: &Self) -> f64 {
        (*self - *other).norm()
    }
    /// The x, y part.
    #[inline]
    pub fn xy(&self) -> Point2<S> {
        Point2::new(self.x, self.y)
    }
    /// The displacement from the origin to this point.
    #[inline]
    pub fn to_vector(self) -> Vector3<S> {
        Vector3::new(self.x, self.y, self.z)
    }
    /// Coordinates as an array `[x, y, z]`.
    #[inline]
    pub fn to_array(self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }
}

impl<S: Space> Vector3<S> {
    /// Euclidean length.
    #[inline]
    pub fn norm(&self) -> f64 {
        (self.x * self.x + self.y * self.y + self.z * self.z).sqrt()
    }
    /// Dot product.
    #[inline]
    pub fn dot(&self, other: &Self) -> f64 {
        self.x * other.x + self.y * other.y + self.z * other.z
    }
    /// The x, y part.
    #[inline]
    pub fn xy(&self) -> Vector2<S> {
        Vector2::new(self.x, self.y)
    }
    /// Coordinates as an array `[x, y, z]`.
    #[inline]
    pub fn to_array(self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }
    /// The position reached from the origin by this displacement.
    #[inline]
    pub fn to_point(self) -> Point3<S> {
        Point3::new(self.x, self.y, self.z)
    }
}

macro_rules! affine_ops {
    ($point:ident, $vector:ident { $($field:ident),+ }) => {
        impl<S: Space> Sub for $point<S> {
            type Output = $vector<S>;
            #[inline]
            fn sub(self, rhs: Self) -> $vector<S> { $vector::new($(self.$field - rhs.$field),+) }
        }
        impl<S: Space> Add<$vector<S>> for $point<S> {
            type Output = Self;
            #[inline]
            fn add(self, rhs: $vector<S>) -> Self { Self::new($(self.$field + rhs.$field),+) }
        }
        impl<S: Space> Sub<$vector<S>> for $point<S> {
            type Output = Self;
            #[inline]
            fn sub(self, rhs: $vector<S>) -> Self { Self::new($(self.$field - rhs.$field),+) }
        }
        impl<S: Space> AddAssign<$vector<S>> for $point<S> {
            #[inline]
            fn add_assign(&mut self, rhs: $vector<S>) { $(self.$field += rhs.$field;)+ }
        }
        impl<S: Space> SubAssign<$vector<S>> for $point<S> {
            #[inline]
            fn sub_assign(&mut self, rhs: $vector<S>) { $(self.$field -= rhs.$field;)+ }
        }
        impl<S: Space> Add for $vector<S> {
            type Output = Self;
            #[inline]
            fn add(self, rhs: Self) -> Self { Self::new($(self.$field + rhs.$field),+) }
        }
        impl<S: Space> Sub for $vector<S> {
            type Output = Self;
            #[inline]
            fn sub(self, rhs: Self) -> Self { Self::new($(self.$field - rhs.$field),+) }
        }
        impl<S: Space> AddAssign for $vector<S> {
            #[inline]
            fn add_assign(&mut self, rhs: Self) { $(self.$field += rhs.$field;)+ }
        }
        impl<S: Space> SubAssign for $vector<S> {
            #[inline]
            fn sub_assign(&mut self, rhs: Self) { $(self.$field -= rhs.$field;)+ }
        }
        impl<S: Space> Neg for $vector<S> {
            type Output = Self;
            #[inline]
            fn neg(self) -> Self { Self::new($(-self.$field),+) }
        }
        impl<S: Space> Mul<f64> for $vector<S> {
            type Output = Self;
            #[inline]
            fn mul(self, k: f64) -> Self { Self::new($(self.$field * k),+) }
        }
        impl<S: Space> Mul<$vector<S>> for f64 {
            type Output = $vector<S>;
            #[inline]
            fn mul(self, v: $vector<S>) -> $vector<S> { v * self }
        }
        impl<S: Space> Div<f64> for $vector<S> {
            type Output = Self;
            #[inline]
            fn div(self, k: f64) -> Self { Self::new($(self.$field / k),+) }
        }
    };
}

affine_ops!(Point2, Vector2 { x, y });
affine_ops!(Point3, Vector3 { x, y, z });

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_serialise_as_coordinate_arrays_and_back() {
        let p = Point3::<Um>::new(1.5, -2.0, 3.25);
        let text = serde_json::to_string(&p).unwrap();
        assert_eq!(text, "[1.5,-2.0,3.25]");
        assert_eq!(serde_json::from_str::<Point3<Um>>(&text).unwrap(), p);
        assert!(serde_json::from_str::<Point2<Px>>("[1.0,2.0,3.0]").is_err());
    }

    #[test]
    fn point_minus_point_is_vector_and_back() {
        let a = Point2::<Px>::new(3.0, 4.0);
        let b = Point2::<Px>::new(1.0, 1.0);
        let d = a - b;
        assert_eq!(d, Vector2::new(2.0, 3.0));
        assert_eq!(b + d, a);
        assert_eq!(Point2::<Px>::zero().distance(&Point2::new(3.0, 4.0)), 5.0);
    }

    #[test]
    fn debug_names_unit_and_frame() {
        let p = Point3::<Um>::new(1.0, 2.0, 3.0);
        assert_eq!(format!("{p:?}"), "Point3(1, 2, 3 um robot)");
    }

    #[test]
    fn normalized_rejects_zero() {
        assert!(Vector2::<Px>::zero().normalized().is_none());
        let n = Vector2::<Px>::new(0.0, 2.0).normalized().unwrap();
        assert_eq!(n, Vector2::new(0.0, 1.0));
    }
}
