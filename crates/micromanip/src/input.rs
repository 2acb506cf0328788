//! Reading images given on the command line into frames.

use std::path::Path;

use anyhow::{bail, Context, Result};
use image::DynamicImage;
use mm_core::{Frame, LabelImage, Pixels};

/// Largest image read, pixels (as `mm_rig`'s replay camera).
pub const MAX_IMAGE_PIXELS: u64 = mm_rig::replay::MAX_FRAME_PIXELS;

/// Opens `path` and refuses, from its header alone, an image of more than
/// [`MAX_IMAGE_PIXELS`], so a corrupt or huge file fails before it is decoded.
fn open_checked(path: &Path, what: &str) -> Result<image::ImageReader<std::io::BufReader<std::fs::File>>> {
    let open = || -> Result<_> {
        image::ImageReader::open(path)
            .with_context(|| format!("cannot open {what} {}", path.display()))?
            .with_guessed_format()
            .with_context(|| format!("cannot read {what} {}", path.display()))
    };
    let (w, h) = open()?
        .into_dimensions()
        .with_context(|| format!("cannot decode {what} {}", path.display()))?;
    let pixels = u64::from(w) * u64::from(h);
    if pixels > MAX_IMAGE_PIXELS {
        bail!(
            "{what} is {w}x{h} pixels ({:.0} Mpx), more than the {} Mpx limit: {}",
            pixels as f64 / 1e6,
            MAX_IMAGE_PIXELS / 1_000_000,
            path.display()
        );
    }
    open()
}

/// Reads a PNG, TIFF or JPEG file as a frame: 8-bit grey, 16-bit grey or 8-bit RGB (alpha is
/// dropped; other pixel types are refused, naming the file).
pub fn read_frame(path: &Path) -> Result<Frame> {
    let image = open_checked(path, "image")?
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

/// Reads an instance label image (0 = background, one id per object) from an 8- or 16-bit
/// single-channel PNG or TIFF, as Cellpose (`--save_png`/`--save_tif`) and StarDist write them.
/// Colour, alpha or floating-point images are refused, naming the file: they are not labels.
pub fn read_labels(path: &Path) -> Result<LabelImage> {
    let image = open_checked(path, "label image")?
        .decode()
        .with_context(|| format!("cannot decode label image {}", path.display()))?;
    let (w, h) = (image.width(), image.height());
    let labels: Vec<u32> = match image {
        DynamicImage::ImageLuma8(i) => i.into_raw().into_iter().map(u32::from).collect(),
        DynamicImage::ImageLuma16(i) => i.into_raw().into_iter().map(u32::from).collect(),
        other => bail!(
            "not a label image: pixel type {:?}, but labels must be one integer channel \
             (8- or 16-bit grey, 0 = background): {}",
            other.color(),
            path.display()
        ),
    };
    LabelImage::from_vec(w, h, labels).with_context(|| format!("label image size: {}", path.display()))
}

/// Checks that a label image fits the image it segments and holds at least one object.
pub fn check_labels_fit(labels: &LabelImage, width: u32, height: u32, path: &Path) -> Result<()> {
    if (labels.width(), labels.height()) != (width, height) {
        bail!(
            "label image is {}x{} but the image it segments is {width}x{height}: {}",
            labels.width(),
            labels.height(),
            path.display()
        );
    }
    if labels.max_label() == 0 {
        bail!(
            "label image is empty (every pixel is background 0): {}",
            path.display()
        );
    }
    Ok(())
}
