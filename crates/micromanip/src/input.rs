//! Reading images given on the command line into frames.

use std::path::Path;

use anyhow::{bail, Context, Result};
use image::DynamicImage;
use mm_core::{Frame, Pixels};

/// Reads a PNG, TIFF or JPEG file as a frame: 8-bit grey, 16-bit grey or 8-bit RGB (alpha is
/// dropped; other pixel types are refused, naming the file).
pub fn read_frame(path: &Path) -> Result<Frame> {
    let image = image::ImageReader::open(path)
        .with_context(|| format!("cannot open image {}", path.display()))?
        .with_guessed_format()
        .with_context(|| format!("cannot read image {}", path.display()))?
        .decode()
        .with_context(|| format!("cannot decode image {}", path.display()))?;
    let (w, h) = (image.width(), image.height());
    let pixels = match image {
        DynamicImage::ImageLuma8(i) => Pixels::Gray8(i.into_raw()),
        DynamicImage::ImageLumaA8(_) => Pixels::Gray8(image.to_luma8().into_raw()),
        DynamicImage::ImageLuma16(i) => Pixels::Gray16(i.into_raw()),
        DynamicImage::ImageLumaA16(_) => Pixels::Gray16(image.to_luma16().into_raw()),
        DynamicImage::ImageRgb8(i) => Pixels::Rgb8(i.into_raw()),
        DynamicImage::ImageRgba8(_) => Pixels::Rgb8(image.to_rgb8().into_raw()),
        other => bail!(
            "unsupported pixel type {:?} (expected 8/16-bit grey or 8-bit RGB): {}",
            other.color(),
            path.display()
        ),
    };
    Frame::from_pixels(w, h, pixels).with_context(|| format!("image size: {}", path.display()))
}
