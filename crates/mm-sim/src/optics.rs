//! Image formation: pixel scale, defocus blur, depth of field, and the blur filter.
//!
//! Defocus is modelled geometrically: a point `dz` µm from the focal plane images to a disc of
//! radius `|dz|·tan(asin NA)`, reduced by the condenser (`defocus_blur_factor`), which we
//! approximate by a Gaussian of half that radius, added in quadrature to the diffraction spot
//! (σ ≈ 0.21 λ/NA). The blur therefore grows linearly with distance from focus, which is what
//! makes a tilted needle sharp only near the focal plane.

use crate::config::SimConfig;

/// Optical constants of one configuration, precomputed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Optics {
    /// Micrometres per pixel.
    pub um_per_px: f64,
    /// Diffraction-limited Gaussian sigma, µm.
    pub diffraction_sigma_um: f64,
    /// Gaussian sigma added per µm of defocus (dimensionless).
    pub blur_per_um: f64,
    /// Blur of the whole image regardless of focus, px.
    pub extra_blur_px: f64,
    /// Gaussian sigma per µm of defocus of the refraction pattern of a phase object (set by
    /// the condenser aperture, not the objective's).
    pub phase_blur_per_um: f64,
    /// Depth of field, µm (Shillaber: λ/NA² + e/(M·NA)).
    pub depth_of_field_um: f64,
}

/// Diffraction spot as a Gaussian: σ ≈ 0.21 λ / NA (0.42 λ/NA is the Airy FWHM-matched width).
const DIFFRACTION_SIGMA_PER_LAMBDA_OVER_NA: f64 = 0.21;

impl Optics {
    /// From a validated configuration.
    pub fn new(config: &SimConfig) -> Self {
        let o = &config.optics;
        let um_per_px = config.um_per_px();
        let na = o.numerical_aperture;
        let half_angle_tan = na / (1.0 - na * na).max(1e-6).sqrt();
        Self {
            um_per_px,
            diffraction_sigma_um: DIFFRACTION_SIGMA_PER_LAMBDA_OVER_NA * o.wavelength_um / na,
            blur_per_um: 0.5 * half_angle_tan * o.defocus_blur_factor,
            extra_blur_px: o.extra_blur_px,
            phase_blur_per_um: 0.5 * o.condenser_na
                / (1.0 - o.condenser_na * o.condenser_na).max(1e-6).sqrt(),
            depth_of_field_um: config.depth_of_field_um(),
        }
    }

    /// Gaussian sigma in pixels of a point `dz_um` from the focal plane.
    #[inline]
    pub fn blur_sigma_px(&self, dz_um: f64) -> f64 {
        let defocus = self.blur_per_um * dz_um;
        let sigma_um2 = self.diffraction_sigma_um * self.diffraction_sigma_um + defocus * defocus;
        (sigma_um2 / (self.um_per_px * self.um_per_px) + self.extra_blur_px * self.extra_blur_px).sqrt()
    }
}

/// Blurs are skipped below this sigma (px): the result would differ by less than a grey level.
pub const NEGLIGIBLE_SIGMA_PX: f64 = 0.3;
/// Above this sigma a three-pass box blur replaces the exact Gaussian kernel (O(1) per pixel).
const BOX_BLUR_FROM_SIGMA_PX: f64 = 4.0;

/// Reusable buffers for [`blur`].
#[derive(Debug, Default, Clone)]
pub struct BlurScratch {
    a: Vec<f32>,
    line: Vec<f32>,
    kernel: Vec<f32>,
    /// `a` holds the row pass of the last [`blur`]'s source with this kernel (the Gaussian
    /// path only), so [`reblur_region`] can redo a changed part.
    row_pass: Option<RowPass>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct RowPass {
    sigma_px: f64,
    width: usize,
    height: usize,
    channels: usize,
}

/// A rectangle of pixels, `x0..x1` by `y0..y1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// First column.
    pub x0: usize,
    /// First row.
    pub y0: usize,
    /// One past the last column.
    pub x1: usize,
    /// One past the last row.
    pub y1: usize,
}

/// After `src` changed inside `changed` only, brings `dst` (the last [`blur`] of `src` at
/// `sigma_px`, with this `scratch`) up to date by redoing the Gaussian passes where they can
/// have changed: the same sums in the same order, so the result is bit-identical to a full
/// [`blur`]. Returns the rectangle of `dst` it rewrote, or `None` when it cannot (box-blur
/// sigmas, another image or sigma since): the caller blurs in full. A groove cut while the
/// tool moves changes a few hundred pixels a frame; a full blur was a fifth of a dissection's
/// time.
pub fn reblur_region(
    src: &[f32],
    dst: &mut [f32],
    size: (usize, usize, usize),
    sigma_px: f64,
    changed: PixelRect,
    scratch: &mut BlurScratch,
) -> Option<PixelRect> {
    let (width, height, channels) = size;
    let expected = RowPass {
        sigma_px,
        width,
        height,
        channels,
    };
    if scratch.row_pass != Some(expected)
        || src.len() != width * height * channels
        || dst.len() != src.len()
        || scratch.a.len() != src.len()
    {
        return None;
    }
    let radius = scratch.kernel.len() / 2;
    let x0 = changed.x0.min(width);
    let x1 = changed.x1.min(width);
    let y0 = changed.y0.min(height);
    let y1 = changed.y1.min(height);
    if x0 >= x1 || y0 >= y1 {
        return Some(PixelRect {
            x0,
            y0,
            x1: x0,
            y1: y0,
        });
    }
    // The row pass changes in the changed rows, within a radius of the changed columns...
    let (ax0, ax1) = (x0.saturating_sub(radius), (x1 + radius).min(width));
    let row_len = width * channels;
    for y in y0..y1 {
        let row = &src[y * row_len..(y + 1) * row_len];
        pad_line(row, width, channels, radius, &mut scratch.line);
        let out = &mut scratch.a[y * row_len + ax0 * channels..y * row_len + ax1 * channels];
        out.fill(0.0);
        for (k, &w) in scratch.kernel.iter().enumerate() {
            let start = (ax0 + k) * channels;
            let shifted = &scratch.line[start..start + out.len()];
            for (o, &s) in out.iter_mut().zip(shifted) {
                *o += w * s;
            }
        }
    }
    // ...and the column pass within a radius of those rows.
    let (dy0, dy1) = (y0.saturating_sub(radius), (y1 + radius).min(height));
    for y in dy0..dy1 {
        let span = y * row_len + ax0 * channels..y * row_len + ax1 * channels;
        let out = &mut dst[span];
        out.fill(0.0);
        for (k, &w) in scratch.kernel.iter().enumerate() {
            let sy = (y + k).saturating_sub(radius).min(height - 1);
            let row = &scratch.a[sy * row_len + ax0 * channels..sy * row_len + ax1 * channels];
            for (o, &s) in out.iter_mut().zip(row) {
                *o += w * s;
            }
        }
    }
    Some(PixelRect {
        x0: ax0,
        y0: dy0,
        x1: ax1,
        y1: dy1,
    })
}

/// Blurs an interleaved image of `channels` samples per pixel with a Gaussian of `sigma_px`,
/// edges replicated. `dst` is resized to `src`'s length.
pub fn blur(
    src: &[f32],
    dst: &mut Vec<f32>,
    width: usize,
    height: usize,
    channels: usize,
    sigma_px: f64,
    scratch: &mut BlurScratch,
) {
    dst.resize(src.len(), 0.0);
    scratch.row_pass = None;
    if sigma_px < NEGLIGIBLE_SIGMA_PX {
        dst.copy_from_slice(src);
        return;
    }
    if sigma_px < BOX_BLUR_FROM_SIGMA_PX {
        let radius = (3.0 * sigma_px).ceil() as usize;
        scratch.kernel.clear();
        let inv = -0.5 / (sigma_px * sigma_px);
        scratch.kernel.extend((0..=2 * radius).map(|i| {
            let d = i as f64 - radius as f64;
            (d * d * inv).exp() as f32
        }));
        let sum: f32 = scratch.kernel.iter().sum();
        scratch.kernel.iter_mut().for_each(|k| *k /= sum);
        let kernel = std::mem::take(&mut scratch.kernel);
        scratch.a.resize(src.len(), 0.0);
        convolve_rows(
            src,
            &mut scratch.a,
            width,
            height,
            channels,
            &kernel,
            &mut scratch.line,
        );
        convolve_columns(&scratch.a, dst, width, height, channels, &kernel);
        scratch.kernel = kernel;
        scratch.row_pass = Some(RowPass {
            sigma_px,
            width,
            height,
            channels,
        });
    } else {
        // Three box passes of sizes chosen to match sigma (Kovesi, "Fast almost-Gaussian
        // filtering", 2010).
        let sizes = box_sizes(sigma_px, 3);
        scratch.a.resize(src.len(), 0.0);
        dst.copy_from_slice(src);
        for radius in sizes.map(|s| s / 2) {
            box_rows(
                dst,
                &mut scratch.a,
                width,
                height,
                channels,
                radius,
                &mut scratch.line,
            );
            box_columns(&scratch.a, dst, width, height, channels, radius);
        }
    }
}

fn box_sizes(sigma: f64, passes: usize) -> [usize; 3] {
    let n = passes as f64;
    let ideal = (12.0 * sigma * sigma / n + 1.0).sqrt();
    let mut lower = ideal.floor() as i64;
    if lower % 2 == 0 {
        lower -= 1;
    }
    let lower = lower.max(1);
    let wl = lower as f64;
    let m =
        ((12.0 * sigma * sigma - n * wl * wl - 4.0 * n * wl - 3.0 * n) / (-4.0 * wl - 4.0)).round() as i64;
    let mut sizes = [0usize; 3];
    for (i, s) in sizes.iter_mut().enumerate() {
        *s = if (i as i64) < m {
            lower as usize
        } else {
            lower as usize + 2
        };
    }
    sizes
}

/// Horizontal convolution, one row at a time through a padded line buffer.
fn convolve_rows(
    src: &[f32],
    dst: &mut [f32],
    width: usize,
    height: usize,
    channels: usize,
    kernel: &[f32],
    line: &mut Vec<f32>,
) {
    let radius = kernel.len() / 2;
    let row_len = width * channels;
    for y in 0..height {
        let row = &src[y * row_len..(y + 1) * row_len];
        pad_line(row, width, channels, radius, line);
        let out = &mut dst[y * row_len..(y + 1) * row_len];
        out.fill(0.0);
        for (k, &w) in kernel.iter().enumerate() {
            let shifted = &line[k * channels..k * channels + row_len];
            for (o, &s) in out.iter_mut().zip(shifted) {
                *o += w * s;
            }
        }
    }
}

/// Vertical convolution: each output row is a weighted sum of input rows (vectorises).
fn convolve_columns(
    src: &[f32],
    dst: &mut [f32],
    width: usize,
    height: usize,
    channels: usize,
    kernel: &[f32],
) {
    let radius = kernel.len() / 2;
    let row_len = width * channels;
    for y in 0..height {
        let out = &mut dst[y * row_len..(y + 1) * row_len];
        out.fill(0.0);
        for (k, &w) in kernel.iter().enumerate() {
            let sy = (y + k).saturating_sub(radius).min(height - 1);
            let row = &src[sy * row_len..(sy + 1) * row_len];
            for (o, &s) in out.iter_mut().zip(row) {
                *o += w * s;
            }
        }
    }
}

fn pad_line(row: &[f32], width: usize, channels: usize, radius: usize, line: &mut Vec<f32>) {
    line.clear();
    for _ in 0..radius {
        line.extend_from_slice(&row[..channels]);
    }
    line.extend_from_slice(row);
    for _ in 0..radius {
        line.extend_from_slice(&row[(width - 1) * channels..]);
    }
}

/// Horizontal box filter of half-width `radius` by running sums.
fn box_rows(
    src: &[f32],
    dst: &mut [f32],
    width: usize,
    height: usize,
    channels: usize,
    radius: usize,
    line: &mut Vec<f32>,
) {
    let row_len = width * channels;
    let norm = 1.0 / (2 * radius + 1) as f32;
    for y in 0..height {
        let row = &src[y * row_len..(y + 1) * row_len];
        pad_line(row, width, channels, radius + 1, line);
        let out = &mut dst[y * row_len..(y + 1) * row_len];
        for c in 0..channels {
            // Window over padded indices [x, x + 2r] for output x, padded offset r + 1.
            let mut acc: f32 = (1..=2 * radius + 1).map(|i| line[i * channels + c]).sum();
            out[c] = acc * norm;
            for x in 1..width {
                acc += line[(x + 2 * radius + 1) * channels + c] - line[x * channels + c];
                out[x * channels + c] = acc * norm;
            }
        }
    }
}

/// Vertical box filter by a running sum of rows (vectorises across the row).
fn box_columns(src: &[f32], dst: &mut [f32], width: usize, height: usize, channels: usize, radius: usize) {
    let row_len = width * channels;
    let norm = 1.0 / (2 * radius + 1) as f32;
    let row = |y: isize| {
        let yy = y.clamp(0, height as isize - 1) as usize;
        &src[yy * row_len..(yy + 1) * row_len]
    };
    let mut acc = vec![0.0f32; row_len];
    for dy in -(radius as isize)..=(radius as isize) {
        for (a, &s) in acc.iter_mut().zip(row(dy)) {
            *a += s;
        }
    }
    for y in 0..height {
        let out = &mut dst[y * row_len..(y + 1) * row_len];
        for (o, &a) in out.iter_mut().zip(&acc) {
            *o = a * norm;
        }
        let add = row(y as isize + radius as isize + 1);
        let sub = row(y as isize - radius as isize);
        for ((a, &p), &m) in acc.iter_mut().zip(add).zip(sub) {
            *a += p - m;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Scene;

    fn variance_of_blurred_impulse(sigma: f64) -> f64 {
        let (w, h) = (121, 121);
        let mut src = vec![0.0f32; w * h];
        src[60 * w + 60] = 1.0;
        let mut dst = Vec::new();
        blur(&src, &mut dst, w, h, 1, sigma, &mut BlurScratch::default());
        let total: f64 = dst.iter().map(|&v| v as f64).sum();
        assert!((total - 1.0).abs() < 1e-3, "mass {total}");
        let mut var = 0.0;
        for y in 0..h {
            for x in 0..w {
                let d = (x as f64 - 60.0).powi(2);
                var += d * dst[y * w + x] as f64;
            }
        }
        var
    }

    #[test]
    fn blur_has_the_asked_sigma() {
        for sigma in [1.0, 2.5, 6.0, 12.0] {
            let var = variance_of_blurred_impulse(sigma);
            let got = var.sqrt();
            assert!(
                (got - sigma).abs() < 0.06 * sigma + 0.05,
                "asked {sigma}, got {got}"
            );
        }
    }

    #[test]
    fn a_region_reblur_is_bit_identical_to_a_full_blur() {
        let (w, h, ch) = (97, 61, 3);
        let mut rng = crate::rng::SimRng::new(5, 0);
        let mut src: Vec<f32> = (0..w * h * ch).map(|_| rng.uniform() as f32).collect();
        for sigma in [0.8, 1.7, 3.6] {
            let mut scratch = BlurScratch::default();
            let mut dst = Vec::new();
            blur(&src, &mut dst, w, h, ch, sigma, &mut scratch);
            // Rectangles inside, on the edges and corners, and one beyond the image.
            for rect in [
                (40, 20, 45, 26),
                (0, 0, 3, 2),
                (90, 55, 97, 61),
                (10, 58, 200, 300),
            ] {
                let changed = PixelRect {
                    x0: rect.0,
                    y0: rect.1,
                    x1: rect.2,
                    y1: rect.3,
                };
                for y in rect.1..rect.3.min(h) {
                    for x in rect.0..rect.2.min(w) {
                        for c in 0..ch {
                            src[(y * w + x) * ch + c] = rng.uniform() as f32;
                        }
                    }
                }
                let done = reblur_region(&src, &mut dst, (w, h, ch), sigma, changed, &mut scratch);
                assert!(done.is_some(), "sigma {sigma}");
                let mut full = Vec::new();
                blur(&src, &mut full, w, h, ch, sigma, &mut BlurScratch::default());
                assert!(
                    dst.iter().zip(&full).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "sigma {sigma}, rect {rect:?}"
                );
            }
        }
        // A box-blur sigma or another sigma: not done, the caller blurs in full.
        let mut scratch = BlurScratch::default();
        let mut dst = Vec::new();
        blur(&src, &mut dst, w, h, ch, 6.0, &mut scratch);
        let any = PixelRect {
            x0: 1,
            y0: 1,
            x1: 2,
            y1: 2,
        };
        assert!(reblur_region(&src, &mut dst, (w, h, ch), 6.0, any, &mut scratch).is_none());
        blur(&src, &mut dst, w, h, ch, 1.0, &mut scratch);
        assert!(reblur_region(&src, &mut dst, (w, h, ch), 1.1, any, &mut scratch).is_none());
    }

    #[test]
    fn blur_keeps_constant_images_and_channels_apart() {
        let (w, h) = (20, 10);
        let src: Vec<f32> = (0..w * h).flat_map(|_| [0.2f32, 0.5, 0.9]).collect();
        let mut dst = Vec::new();
        for sigma in [0.1, 1.5, 8.0] {
            blur(&src, &mut dst, w, h, 3, sigma, &mut BlurScratch::default());
            for (a, b) in dst.iter().zip(&src) {
                assert!((a - b).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn defocus_blur_grows_with_distance_and_dof_is_plausible() {
        let o = Optics::new(&SimConfig::for_scene(Scene::Tissue));
        assert!(o.blur_sigma_px(0.0) < 1.5);
        assert!(o.blur_sigma_px(10.0) > o.blur_sigma_px(5.0));
        assert_eq!(o.blur_sigma_px(-4.0), o.blur_sigma_px(4.0));
        // 40x/0.65: about 1.3 µm (+ camera term).
        assert!(
            o.depth_of_field_um > 1.0 && o.depth_of_field_um < 3.0,
            "{}",
            o.depth_of_field_um
        );
        let dfts = Optics::new(&SimConfig::for_scene(Scene::Dfts));
        // 5x/0.12: tens of µm.
        assert!(
            dfts.depth_of_field_um > 30.0 && dfts.depth_of_field_um < 120.0,
            "{}",
            dfts.depth_of_field_um
        );
    }
}
