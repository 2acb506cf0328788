//! Errors shared by micromanip's core types.

/// What can go wrong with core types; each variant carries the offending values.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CoreError {
    /// Width or height is zero, or the pixel count does not fit in memory.
    #[error("invalid image dimensions {width}x{height}: both must be at least 1 and their product must fit in memory")]
    InvalidDimensions {
        /// Requested width in pixels.
        width: u32,
        /// Requested height in pixels.
        height: u32,
    },
    /// A buffer handed in does not hold width × height × channels samples.
    #[error(
        "buffer holds {actual} samples but {width}x{height} with {channels} channel(s) needs {expected}"
    )]
    BufferSize {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
        /// Channels per pixel.
        channels: u32,
        /// Samples required.
        expected: usize,
        /// Samples supplied.
        actual: usize,
    },
    /// A region of interest does not lie inside the image.
    #[error(
        "region x={x}, y={y}, {width}x{height} does not fit inside a {image_width}x{image_height} image"
    )]
    RoiOutOfBounds {
        /// Left column of the region.
        x: u32,
        /// Top row of the region.
        y: u32,
        /// Region width.
        width: u32,
        /// Region height.
        height: u32,
        /// Image width.
        image_width: u32,
        /// Image height.
        image_height: u32,
    },
    /// A frame was asked for as one pixel format but holds another.
    #[error("frame holds {actual} pixels, not {expected}")]
    FormatMismatch {
        /// Format asked for.
        expected: crate::frame::PixelFormat,
        /// Format held.
        actual: crate::frame::PixelFormat,
    },
    /// A 16-bit frame's significant bit depth is outside 1..=16.
    #[error("bit depth {bits} is outside 1..=16")]
    InvalidBitDepth {
        /// The depth asked for.
        bits: u8,
    },
    /// The linear part of a transform cannot be inverted.
    #[error("transform is singular (determinant {determinant:e}) and has no inverse")]
    SingularTransform {
        /// Determinant of the linear part.
        determinant: f64,
    },
    /// A time value is negative, NaN or too large.
    #[error("time {seconds} s is not a finite, non-negative number of seconds below 2^64 ns")]
    InvalidTime {
        /// The offending value in seconds.
        seconds: f64,
    },
}
