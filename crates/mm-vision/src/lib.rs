//! # mm-vision: seeing the tool
//!
//! ## Overview
//! Image primitives and the vision methods of the papers: template matching (normalised SSD,
//! zero-mean NCC), Harris corners, motion-cue tip detection, and the constant-velocity Kalman
//! filter. Depends on `mm-core` only; it never sees the simulator's ground truth.
//!
//! ## Conventions
//! Images are [`mm_core::ImageView`]s of 8-bit grey samples; positions are
//! [`mm_core::Point2<mm_core::Px>`] in the image frame (x right, y down, origin at the centre of
//! the top-left pixel).
#![deny(missing_docs)]

pub mod detect;
pub mod error;
pub mod filters;
pub mod geometric;
pub mod harris;
pub mod integral;
pub mod kalman;
pub mod matching;
pub mod motion_cue;
pub mod pyramid;
pub mod subpixel;
pub mod tracker;

pub use error::VisionError;
