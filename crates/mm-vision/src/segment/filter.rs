//! Floating-point filters on row-major `f32` planes: separable Gaussian blur, the
//! scale-normalised Laplacian of Gaussian, the Hessian, and an oriented line (ridge) detector.
//!
//! Borders repeat the edge sample (`aaaa|abcd|dddd`, scikit-image's `mode="nearest"`).

/// Gaussian kernels reach this many standard deviations (scikit-image's `truncate=4`).
const TRUNCATE_SIGMAS: f64 = 4.0;

/// A normalised 1-D Gaussian of standard deviation `sigma`, radius `⌈4σ⌉`.
pub(super) fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    let radius = (TRUNCATE_SIGMAS * sigma).ceil().max(1.0) as i64;
    let w: Vec<f64> = (-radius..=radius)
        .map(|x| (-0.5 * (x as f64 / sigma).powi(2)).exp())
        .collect();
    let sum: f64 = w.iter().sum();
    w.iter().map(|v| (v / sum) as f32).collect()
}

/// The second derivative of the Gaussian, `g''(x) = g(x)·(x² − σ²)/σ⁴`, with its mean removed so
/// that it sums to zero (a constant image has no curvature).
fn gaussian_second_derivative_kernel(sigma: f64) -> Vec<f32> {
    let radius = (TRUNCATE_SIGMAS * sigma).ceil().max(1.0) as i64;
    let g: Vec<f64> = (-radius..=radius)
        .map(|x| (-0.5 * (x as f64 / sigma).powi(2)).exp())
        .collect();
    let norm: f64 = g.iter().sum();
    let s2 = sigma * sigma;
    let d2: Vec<f64> = (-radius..=radius)
        .zip(&g)
        .map(|(x, gx)| gx / norm * ((x * x) as f64 - s2) / (s2 * s2))
        .collect();
    let mean = d2.iter().sum::<f64>() / d2.len() as f64;
    d2.iter().map(|v| (v - mean) as f32).collect()
}

/// Convolves every row of `src` (`width` wide) with the symmetric odd `kernel` into `dst`.
fn convolve_rows(src: &[f32], width: usize, kernel: &[f32], dst: &mut [f32]) {
    let r = kernel.len() / 2;
    let mut padded = vec![0.0f32; width + 2 * r];
    for (row, out) in src.chunks_exact(width).zip(dst.chunks_exact_mut(width)) {
        padded[..r].fill(row[0]);
        padded[r..r + width].copy_from_slice(row);
        padded[r + width..].fill(row[width - 1]);
        out.fill(0.0);
        for (k, &weight) in kernel.iter().enumerate() {
            for (o, &v) in out.iter_mut().zip(&padded[k..k + width]) {
                *o += weight * v;
            }
        }
    }
}

/// Convolves every column of `src` (`width` wide) with the symmetric odd `kernel` into `dst`,
/// as whole-row operations.
fn convolve_columns(src: &[f32], width: usize, kernel: &[f32], dst: &mut [f32]) {
    let height = src.len() / width;
    let r = kernel.len() as i64 / 2;
    for (y, out) in dst.chunks_exact_mut(width).enumerate() {
        out.fill(0.0);
        for (k, &weight) in kernel.iter().enumerate() {
            let sy = (y as i64 + k as i64 - r).clamp(0, height as i64 - 1) as usize;
            for (o, &v) in out.iter_mut().zip(&src[sy * width..(sy + 1) * width]) {
                *o += weight * v;
            }
        }
    }
}

/// Separable convolution: `row_kernel` along x, then `column_kernel` along y.
fn separable(src: &[f32], width: usize, row_kernel: &[f32], column_kernel: &[f32]) -> Vec<f32> {
    let mut tmp = vec![0.0f32; src.len()];
    let mut out = vec![0.0f32; src.len()];
    convolve_rows(src, width, row_kernel, &mut tmp);
    convolve_columns(&tmp, width, column_kernel, &mut out);
    out
}

/// Gaussian blur of standard deviation `sigma` px; `sigma ≤ 0` copies.
pub(super) fn gaussian_blur(src: &[f32], width: usize, sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 {
        return src.to_vec();
    }
    let k = gaussian_kernel(sigma);
    separable(src, width, &k, &k)
}

/// Scale-normalised Laplacian of Gaussian with the sign flipped, `−σ²·∇²(G_σ * I)`: a bright
/// blob of radius `≈ σ√2` gives a positive peak at its centre (Lindeberg, "Feature detection
/// with automatic scale selection", *Int. J. Comput. Vis.* 30:79, 1998; γ = 1).
pub(super) fn negative_normalised_log(src: &[f32], width: usize, sigma: f64) -> Vec<f32> {
    let g = gaussian_kernel(sigma);
    let d2 = gaussian_second_derivative_kernel(sigma);
    let xx = separable(src, width, &d2, &g);
    let yy = separable(src, width, &g, &d2);
    let scale = -(sigma * sigma) as f32;
    xx.iter().zip(&yy).map(|(a, b)| scale * (a + b)).collect()
}

/// Hessian of the image blurred by `sigma`: `(I_xx, I_xy, I_yy)` by central differences.
fn hessian(src: &[f32], width: usize, sigma: f64) -> [Vec<f32>; 3] {
    let s = gaussian_blur(src, width, sigma);
    let height = src.len() / width;
    let n = src.len();
    let (mut xx, mut xy, mut yy) = (vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]);
    let at = |x: i64, y: i64| {
        s[y.clamp(0, height as i64 - 1) as usize * width + x.clamp(0, width as i64 - 1) as usize]
    };
    for y in 0..height as i64 {
        for x in 0..width as i64 {
            let i = y as usize * width + x as usize;
            let c = s[i];
            xx[i] = at(x - 1, y) - 2.0 * c + at(x + 1, y);
            yy[i] = at(x, y - 1) - 2.0 * c + at(x, y + 1);
            xy[i] = 0.25 * (at(x + 1, y + 1) - at(x + 1, y - 1) - at(x - 1, y + 1) + at(x - 1, y - 1));
        }
    }
    [xx, xy, yy]
}

/// Adds `weight · src` shifted by (`dx`, `dy`) (with edge repetition) to `dst`:
/// `dst[y][x] += weight · src[y + dy][x + dx]`.
fn add_shifted(dst: &mut [f32], src: &[f32], width: usize, dx: i64, dy: i64, weight: f32) {
    let height = src.len() / width;
    let w = width as i64;
    // Columns whose source x + dx is inside the row: [x0, x1).
    let x0 = (-dx).clamp(0, w) as usize;
    let x1 = (w - dx).clamp(0, w) as usize;
    for (y, out) in dst.chunks_exact_mut(width).enumerate() {
        let sy = (y as i64 + dy).clamp(0, height as i64 - 1) as usize;
        let row = &src[sy * width..(sy + 1) * width];
        if x0 < x1 {
            let s0 = (x0 as i64 + dx) as usize;
            for (o, &v) in out[x0..x1].iter_mut().zip(&row[s0..s0 + (x1 - x0)]) {
                *o += weight * v;
            }
        }
        let (first, last) = (row[0], row[width - 1]);
        for o in &mut out[..x0.min(x1)] {
            *o += weight * first;
        }
        for o in &mut out[x1.max(x0)..] {
            *o += weight * last;
        }
    }
}

/// Bright-line strength: the largest, over `orientations` directions θ, of the curvature across
/// the line, `−σ²·nᵀHn` with `n = (−sin θ, cos θ)`, averaged along the line by a 1-D Gaussian of
/// `length_sigma` px; negative responses are clipped to 0.
///
/// A steerable second-derivative detector (Freeman & Adelson, *IEEE PAMI* 13:891, 1991) made
/// elongated by smoothing along its own direction, which favours straight membranes over the
/// short random streaks of cytoplasm texture. The along-line average samples the plane at
/// `(x + s cos θ, y + s sin θ)` with linear interpolation across the major axis, so it is a sum
/// of whole-image shifts.
pub(super) fn oriented_ridge(
    src: &[f32],
    width: usize,
    sigma: f64,
    length_sigma: f64,
    orientations: usize,
) -> Vec<f32> {
    let [xx, xy, yy] = hessian(src, width, sigma);
    let n = src.len();
    let scale = (sigma * sigma) as f32;
    let mut best = vec![0.0f32; n];
    let mut across = vec![0.0f32; n];
    let mut along = vec![0.0f32; n];
    let reach = (TRUNCATE_SIGMAS * length_sigma).ceil() as i64;
    for k in 0..orientations {
        let theta = std::f64::consts::PI * k as f64 / orientations as f64;
        let (c, s) = (theta.cos(), theta.sin());
        // Normal n = (nx, ny) = (−s, c): nᵀHn = nx²·Ixx + 2·nx·ny·Ixy + ny²·Iyy.
        let (a, b, d) = ((s * s) as f32, (-2.0 * s * c) as f32, (c * c) as f32);
        for (((o, &hxx), &hxy), &hyy) in across.iter_mut().zip(&xx).zip(&xy).zip(&yy) {
            *o = -scale * (a * hxx + b * hxy + d * hyy);
        }
        if length_sigma <= 0.0 {
            along.copy_from_slice(&across);
        } else {
            along.fill(0.0);
            // Step one pixel along the major axis, interpolate across it.
            let x_major = c.abs() >= s.abs();
            let mut taps: Vec<(i64, i64, f32)> = Vec::new();
            let mut total = 0.0f64;
            for step in -reach..=reach {
                let (t, minor) = if x_major {
                    (step as f64 / c, step as f64 * s / c)
                } else {
                    (step as f64 / s, step as f64 * c / s)
                };
                let weight = (-0.5 * (t / length_sigma).powi(2)).exp();
                if t.abs() > TRUNCATE_SIGMAS * length_sigma {
                    continue;
                }
                let lo = minor.floor();
                let frac = minor - lo;
                for (offset, w) in [(lo as i64, 1.0 - frac), (lo as i64 + 1, frac)] {
                    if w > 1e-6 {
                        let (dx, dy) = if x_major { (step, offset) } else { (offset, step) };
                        taps.push((dx, dy, (weight * w) as f32));
                    }
                }
                total += weight;
            }
            for (dx, dy, w) in taps {
                add_shifted(&mut along, &across, width, dx, dy, w / total as f32);
            }
        }
        for (b, &v) in best.iter_mut().zip(&along) {
            *b = b.max(v);
        }
    }
    best
}

/// Mean over `factor × factor` blocks of each channel of an interleaved `channels`-sample
/// image; partial blocks at the right and bottom edges are averaged over the pixels they hold.
/// Returns one plane per channel and the new size.
pub(super) fn downsample_mean(
    rows: impl Iterator<Item = Vec<f32>>,
    width: usize,
    height: usize,
    channels: usize,
    factor: usize,
) -> (Vec<Vec<f32>>, usize, usize) {
    let (w, h) = (width.div_ceil(factor), height.div_ceil(factor));
    let mut planes = vec![vec![0.0f32; w * h]; channels];
    let mut counts = vec![0u32; w * h];
    for (y, row) in rows.enumerate().take(height) {
        let base = (y / factor) * w;
        for x in 0..width {
            let i = base + x / factor;
            counts[i] += 1;
            for (c, plane) in planes.iter_mut().enumerate() {
                plane[i] += row[x * channels + c];
            }
        }
    }
    for plane in &mut planes {
        for (v, &n) in plane.iter_mut().zip(&counts) {
            *v /= n.max(1) as f32;
        }
    }
    (planes, w, h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_keeps_constants_and_spreads_an_impulse() {
        let flat = vec![3.0f32; 7 * 5];
        assert!(gaussian_blur(&flat, 7, 1.5)
            .iter()
            .all(|v| (v - 3.0).abs() < 1e-5));
        let mut impulse = vec![0.0f32; 9 * 9];
        impulse[4 * 9 + 4] = 1.0;
        let b = gaussian_blur(&impulse, 9, 1.0);
        let sum: f32 = b.iter().sum();
        assert!((sum - 1.0).abs() < 1e-4);
        assert!(b[4 * 9 + 4] > b[4 * 9 + 5] && (b[4 * 9 + 5] - b[5 * 9 + 4]).abs() < 1e-7);
    }

    #[test]
    fn log_peaks_at_the_centre_of_a_matching_blob() {
        let (w, r) = (41usize, 6.0f64);
        let disk: Vec<f32> = (0..w * w)
            .map(|i| {
                let (x, y) = ((i % w) as f64 - 20.0, (i / w) as f64 - 20.0);
                f32::from(x.hypot(y) <= r)
            })
            .collect();
        let response = |s: f64| negative_normalised_log(&disk, w, s)[20 * w + 20];
        let best = [2.0, 3.0, r / 2f64.sqrt(), 6.0, 8.0]
            .into_iter()
            .max_by(|a, b| response(*a).total_cmp(&response(*b)))
            .unwrap();
        assert!((best - r / 2f64.sqrt()).abs() < 1.1, "best sigma {best}");
        assert!(response(4.0) > 0.0);
    }

    #[test]
    fn ridge_responds_to_a_line_in_any_direction() {
        let w = 40usize;
        for angle in [0.0f64, 0.4, 1.0, std::f64::consts::FRAC_PI_2] {
            let (c, s) = (angle.cos(), angle.sin());
            let line: Vec<f32> = (0..w * w)
                .map(|i| {
                    let (x, y) = ((i % w) as f64 - 20.0, (i / w) as f64 - 20.0);
                    f32::from((-s * x + c * y).abs() < 1.0)
                })
                .collect();
            let r = oriented_ridge(&line, w, 1.0, 3.0, 8);
            let on = r[20 * w + 20];
            let off = r[(20 + (6.0 * c) as usize) * w + 20 - (6.0 * s) as usize];
            assert!(on > 0.2 && off < 0.2 * on, "angle {angle}: on {on}, off {off}");
        }
    }

    #[test]
    fn downsampling_averages_blocks() {
        // 3x2 RGB... one channel, values 1..6; factor 2 → 2x1.
        let rows = vec![vec![1.0f32, 2.0, 3.0], vec![4.0, 5.0, 6.0]];
        let (planes, w, h) = downsample_mean(rows.into_iter(), 3, 2, 1, 2);
        assert_eq!((w, h), (2, 1));
        assert_eq!(planes[0], vec![3.0, 4.5]);
    }
}
