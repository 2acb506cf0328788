//! Writing outputs without losing data already written.

use std::fs;
use std::path::Path;

use anyhow::{bail, Context, Result};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use mm_core::{Frame, LabelImage, Pixels};

/// Refuses to replace an existing file unless `overwrite`.
pub fn check_file(path: &Path, overwrite: bool) -> Result<()> {
    if path.exists() && !overwrite {
        bail!(
            "output file exists (pass --overwrite to replace it): {}",
            path.display()
        );
    }
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).with_context(|| format!("cannot create folder {}", parent.display()))?;
    }
    Ok(())
}

/// Refuses an output file that is one of `inputs` (with `--overwrite` it would replace it).
pub fn check_not_input(out: &Path, inputs: &[&Path]) -> Result<()> {
    let canonical = |p: &Path| fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let out_canonical = canonical(out);
    for input in inputs {
        if canonical(input) == out_canonical {
            bail!(
                "--out is an input of the command ({}); choose another output file",
                input.display()
            );
        }
    }
    Ok(())
}

/// Writes a frame as PNG (8-bit grey, 16-bit grey or RGB), fast compression.
pub fn write_png(frame: &Frame, path: &Path) -> Result<()> {
    let file = fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let writer = std::io::BufWriter::new(file);
    let encoder = PngEncoder::new_with_quality(writer, CompressionType::Fast, FilterType::Sub);
    let (w, h) = (frame.width(), frame.height());
    let result = match frame.pixels() {
        Pixels::Gray8(v) => encoder.write_image(v, w, h, ExtendedColorType::L8),
        Pixels::Rgb8(v) => encoder.write_image(v, w, h, ExtendedColorType::Rgb8),
        Pixels::Gray16(v) => {
            // The encoder takes native-endian samples and writes PNG's big-endian itself.
            let bytes: Vec<u8> = v.iter().flat_map(|s| s.to_ne_bytes()).collect();
            encoder.write_image(&bytes, w, h, ExtendedColorType::L16)
        }
    };
    result.with_context(|| format!("cannot write PNG {}", path.display()))
}

/// Writes a label image as 16-bit grey PNG (0 = background), as Cellpose and StarDist do.
pub fn write_labels_png(labels: &LabelImage, path: &Path) -> Result<()> {
    let max = labels.max_label();
    if max > u16::MAX as u32 {
        bail!("{max} labels do not fit a 16-bit PNG: {}", path.display());
    }
    let pixels = Pixels::Gray16(labels.as_slice().iter().map(|&l| l as u16).collect());
    let frame = Frame::from_pixels(labels.width(), labels.height(), pixels)
        .with_context(|| format!("label image size: {}", path.display()))?;
    write_png(&frame, path)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::input::read_labels;

    #[test]
    fn sixteen_bit_labels_survive_a_round_trip() {
        // The decoder follows the PNG standard (OpenCV reads the same values), so a writer
        // that swapped the bytes fails here: 0x0102 would come back as 0x0201.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("labels.png");
        let labels = LabelImage::from_vec(3, 1, vec![0, 0x0102, 300]).unwrap();
        write_labels_png(&labels, &path).unwrap();
        assert_eq!(read_labels(&path).unwrap().as_slice(), labels.as_slice());
    }
}
