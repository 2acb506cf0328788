//! Errors of segmentation and mask scoring; each variant carries the offending values.

use mm_core::{CoreError, PixelFormat};

/// What can go wrong in [`crate::segment`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SegmentError {
    /// The predicted and the true label image differ in size.
    #[error(
        "label images differ in size: prediction {pred_width}x{pred_height}, truth {truth_width}x{truth_height}"
    )]
    SizeMismatch {
        /// Width of the prediction.
        pred_width: u32,
        /// Height of the prediction.
        pred_height: u32,
        /// Width of the truth.
        truth_width: u32,
        /// Height of the truth.
        truth_height: u32,
    },
    /// A parameter is NaN, infinite or outside its range.
    #[error("parameter {name} = {value} is invalid: must be {allowed}")]
    InvalidParameter {
        /// The parameter, as named in its struct.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What is allowed.
        allowed: String,
    },
    /// The method needs colour (stain separation) but the frame is grey.
    #[error("segmenting {target} needs an 8-bit RGB frame (to separate the stains), got {format}")]
    NeedsColour {
        /// What was to be segmented.
        target: &'static str,
        /// The frame's format.
        format: PixelFormat,
    },
    /// The image is smaller than the method can work on.
    #[error(
        "image {width}x{height} is too small: the method works on at least {min_side}x{min_side} pixels"
    )]
    ImageTooSmall {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Smallest side allowed (after downsampling).
        min_side: u32,
    },
    /// A core type refused the input.
    #[error(transparent)]
    Core(#[from] CoreError),
}
