//! # mm-core: units, geometry, frames and time for micromanip
//!
//! ## Overview
//! The vocabulary every other micromanip crate speaks: points and vectors tagged with their
//! coordinate space, transforms between spaces, camera frames, and the injected clock.
//!
//! ## Entry points
//! - [`Point2`], [`Vector2`], [`Point3`], [`Vector3`]: coordinates in a [`Space`] such as [`Px`]
//!   (image) or [`Um`] (robot).
//! - [`Rigid2`], [`Similarity2`], [`Affine2`], [`Rigid3`], [`Similarity3`], [`Affine3`]:
//!   transforms `a_from_b` from space `B` to `A`; compose with `*`, invert with `inverse`.
//! - [`Frame`]: an owned camera image (8/16-bit grey or RGB) with index, timestamp and pixel
//!   size; [`ImageView`] borrows a window of it.
//! - [`LabelImage`]: instance masks (0 background, one id per object) from any segmenter.
//! - [`Clock`]: where timestamps come from; [`RealClock`] and [`SimClock`].
//!
//! ## Conventions
//! - Image frame: pixels, x right, y down, origin at the *centre* of the top-left pixel, so the
//!   pixel in column `c`, row `r` covers `[c − 0.5, c + 0.5] × [r − 0.5, r + 0.5]`.
//! - Robot frame: micrometres along the manipulator's own axes.
//! - Transforms are named `a_from_b` and read right to left:
//!   `let tip_in_robot = robot_from_image * tip_in_image;`.
//! - Angles are stored in radians; times as [`Timestamp`] nanoseconds from the clock's epoch.
//!
//! ## Example
//! ```
//! use mm_core::{Frame, PixelFormat, Point2, Px, Rigid2, Um, Vector2};
//!
//! let robot_from_image = Rigid2::<Um, Px>::new(0.0, Vector2::new(100.0, 50.0));
//! let tip = robot_from_image * Point2::<Px>::new(1.0, 2.0);
//! assert_eq!(tip, Point2::<Um>::new(101.0, 52.0));
//!
//! let frame = Frame::new(640, 480, PixelFormat::Gray8).unwrap();
//! let roi = frame.gray8().unwrap().sub(10, 10, 90, 90).unwrap();
//! assert_eq!(roi.width(), 90);
//! ```
#![deny(missing_docs)]

pub mod clock;
pub mod error;
pub mod frame;
pub mod geometry;
pub mod labels;
pub mod raster;
pub mod transform;
pub mod units;

pub use clock::{utc_now_iso8601, Clock, RealClock, SimClock, Timestamp};
pub use error::CoreError;
pub use frame::{Frame, FrameInfo, ImageView, ImageViewMut, PixelFormat, PixelSize, Pixels};
pub use geometry::{distance_to_polygon, distance_to_polyline, distance_to_segment};
pub use labels::{LabelImage, LabelStats};
pub use transform::{Affine2, Affine3, Rigid2, Rigid3, Similarity2, Similarity3};
pub use units::{Point2, Point3, Px, Space, Um, Vector2, Vector3};
