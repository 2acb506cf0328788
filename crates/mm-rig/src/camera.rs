//! The camera trait.

use mm_core::{Frame, PixelFormat};

use crate::error::DeviceError;

/// What a camera delivers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraFormat {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Pixel format.
    pub pixel_format: PixelFormat,
    /// Significant bits per sample.
    pub bit_depth: u8,
    /// Nominal frames per second.
    pub fps: f64,
}

/// A source of frames: a real camera, a recording, or the simulator.
pub trait Camera {
    /// The driver's error.
    type Error: DeviceError;

    /// What [`Camera::grab`] will deliver.
    fn format(&self) -> CameraFormat;

    /// Waits for the next frame and writes it into `frame`, a caller-owned buffer that is
    /// reshaped only when the format changes (so a loop that reuses it does not allocate).
    /// Sets the frame's index, timestamp, pixel size and bit depth.
    fn grab(&mut self, frame: &mut Frame) -> Result<(), Self::Error>;
}
