//! Test helper: previews of generated specimens, written by the `#[ignore]`d `preview` tests.

use super::SpecimenImage;

/// Writes a binary PPM of the transmittance ×255 (the preview).
pub(crate) fn write_ppm(path: &str, image: &SpecimenImage) {
    let mut bytes = format!("P6\n{} {}\n255\n", image.width, image.height).into_bytes();
    bytes.extend(
        image
            .transmittance_rgb
            .iter()
            .map(|t| (t.clamp(0.0, 1.0) * 255.0).round() as u8),
    );
    std::fs::write(path, bytes).unwrap();
}

/// Writes a PNG of the transmittance ×255 (the preview).
pub(crate) fn write_png(path: &str, image: &SpecimenImage) {
    let bytes: Vec<u8> = image
        .transmittance_rgb
        .iter()
        .map(|t| (t.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    image::RgbImage::from_raw(image.width as u32, image.height as u32, bytes)
        .unwrap()
        .save(path)
        .unwrap();
}
