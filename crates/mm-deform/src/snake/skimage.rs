//! The force field of scikit-image's `active_contour` (0.26), so that [`super::Snake`] with
//! [`SkimageField`] runs the same iteration on the same inputs and can be timed against it.
//!
//! scikit-image builds `E = w_line·I + w_edge·sobel(I)` on the float image (`sobel`: the 3×3
//! kernels `[1, 0, −1] ⊗ [1, 2, 1]/4`, border `reflect`, magnitude `√((gᵣ² + g_c²)/2)`), fits
//! an interpolating tensor-product quadratic spline to it (`RectBivariateSpline(kx = ky = 2,
//! s = 0)`: FITPACK places the interior knots of an even degree half-way between the samples,
//! `0,0,0, 1.5, 2.5, …, m−2.5, m−1,m−1,m−1`) and takes the force as the spline's exact partial
//! derivatives at the points. [`gaussian`] is `skimage.filters.gaussian` (`mode = 'nearest'`,
//! `truncate = 4`), which the benchmark applies first.

use mm_core::ImageView;

use super::ExternalForce;
use crate::error::DeformError;

/// The 8-bit image as scikit-image's `img_as_float`: `value / 255`.
pub fn unit_from_u8(image: ImageView<'_, u8>, out: &mut Vec<f64>) {
    out.clear();
    for row in image.rows() {
        out.extend(row.iter().map(|&v| f64::from(v) / 255.0));
    }
}

/// `skimage.filters.gaussian(image, sigma, mode='nearest', truncate=4.0)` of a row-major
/// `width × height` image: the normalised kernel `exp(−x²/2σ²)` of radius `⌊4σ + 0.5⌋`,
/// rows (axis 0) first, then columns, edges extended.
pub fn gaussian(image: &[f64], width: usize, height: usize, sigma: f64) -> Result<Vec<f64>, DeformError> {
    check_image(image, width, height)?;
    if !(sigma.is_finite() && sigma > 0.0 && sigma < 1e4) {
        return Err(DeformError::InvalidParameter {
            name: "gaussian sigma",
            value: sigma,
            reason: "must be finite and in (0, 1e4)",
        });
    }
    let radius = (4.0 * sigma + 0.5) as usize;
    let mut weights: Vec<f64> = (0..=radius)
        .map(|k| (-0.5 / (sigma * sigma) * (k * k) as f64).exp())
        .collect();
    let total: f64 = weights[0] + 2.0 * weights[1..].iter().sum::<f64>();
    weights.iter_mut().for_each(|w| *w /= total);
    let mut tmp = vec![0.0; image.len()];
    let mut out = vec![0.0; image.len()];
    let mut line = Vec::new();
    // Axis 0: along each column.
    for x in 0..width {
        line.clear();
        line.extend((0..height).map(|y| image[y * width + x]));
        for y in 0..height {
            tmp[y * width + x] = correlate_symmetric_nearest(&line, y, &weights);
        }
    }
    for y in 0..height {
        let row = &tmp[y * width..(y + 1) * width];
        for x in 0..width {
            out[y * width + x] = correlate_symmetric_nearest(row, x, &weights);
        }
    }
    Ok(out)
}

/// SciPy's symmetric `correlate1d` at `i`: centre first, then the pairs, edges extended.
fn correlate_symmetric_nearest(line: &[f64], i: usize, weights: &[f64]) -> f64 {
    let last = line.len() as isize - 1;
    let at = |k: isize| line[k.clamp(0, last) as usize];
    let mut acc = line[i] * weights[0];
    for (j, w) in weights.iter().enumerate().skip(1) {
        acc += (at(i as isize - j as isize) + at(i as isize + j as isize)) * w;
    }
    acc
}

/// `skimage.filters.sobel(image)` (border `reflect`: `d c b a | a b c d`).
pub fn sobel(image: &[f64], width: usize, height: usize) -> Result<Vec<f64>, DeformError> {
    check_image(image, width, height)?;
    let reflect = |k: isize, n: usize| -> usize {
        let n = n as isize;
        let period = 2 * n;
        let m = k.rem_euclid(period);
        (if m < n { m } else { period - 1 - m }) as usize
    };
    let mut out = vec![0.0; image.len()];
    for y in 0..height {
        let (ym, yp) = (reflect(y as isize - 1, height), reflect(y as isize + 1, height));
        for x in 0..width {
            let (xm, xp) = (reflect(x as isize - 1, width), reflect(x as isize + 1, width));
            let p = |xx: usize, yy: usize| image[yy * width + xx];
            let along_rows = (p(xm, ym) + 2.0 * p(x, ym) + p(xp, ym)) * 0.25
                - (p(xm, yp) + 2.0 * p(x, yp) + p(xp, yp)) * 0.25;
            let along_cols = (p(xm, ym) + 2.0 * p(xm, y) + p(xm, yp)) * 0.25
                - (p(xp, ym) + 2.0 * p(xp, y) + p(xp, yp)) * 0.25;
            out[y * width + x] = (along_rows * along_rows + along_cols * along_cols).sqrt() / 2f64.sqrt();
        }
    }
    Ok(out)
}

fn check_image(image: &[f64], width: usize, height: usize) -> Result<(), DeformError> {
    if width < 3 || height < 3 {
        return Err(DeformError::ImageTooSmall {
            what: "scikit-image snake field",
            width: width as u32,
            height: height as u32,
            min_width: 3,
            min_height: 3,
        });
    }
    if image.len() != width * height {
        return Err(DeformError::LengthMismatch {
            what: "image samples",
            expected: width * height,
            actual: image.len(),
        });
    }
    Ok(())
}

/// Knot `j` of FITPACK's interpolating quadratic spline on the samples `0..m`.
#[inline]
fn knot(j: usize, m: usize) -> f64 {
    if j <= 2 {
        0.0
    } else if j >= m {
        (m - 1) as f64
    } else {
        j as f64 - 1.5
    }
}

/// The knot interval `l` (`t_l ≤ u < t_{l+1}`, `2 ≤ l ≤ m − 1`) and the three non-zero
/// quadratic B-splines `B_{l−2}, B_{l−1}, B_l` at `u` with their derivatives (Cox–de Boor).
#[inline]
fn basis(u: f64, m: usize) -> (usize, [f64; 3], [f64; 3]) {
    let u = u.clamp(0.0, (m - 1) as f64);
    let l = ((u + 1.5).floor() as usize).clamp(2, m - 1);
    let (tm1, t0, t1, t2) = (knot(l - 1, m), knot(l, m), knot(l + 1, m), knot(l + 2, m));
    let n_left = (t1 - u) / (t1 - t0);
    let n_right = (u - t0) / (t1 - t0);
    let (span_left, span_right) = (t1 - tm1, t2 - t0);
    let b = [
        n_left * (t1 - u) / span_left,
        n_left * (u - tm1) / span_left + n_right * (t2 - u) / span_right,
        n_right * (u - t0) / span_right,
    ];
    let db = [
        -2.0 * n_left / span_left,
        2.0 * (n_left / span_left - n_right / span_right),
        2.0 * n_right / span_right,
    ];
    (l, b, db)
}

/// Solves the tridiagonal collocation system of one axis (`B_j(i)` for samples `i`) in place.
fn interpolate_line(values: &mut [f64], sub: &[f64], diag: &[f64], sup: &[f64], scratch: &mut [f64]) {
    // Thomas algorithm; the collocation matrix is diagonally dominant.
    let m = values.len();
    scratch[0] = sup[0] / diag[0];
    values[0] /= diag[0];
    for i in 1..m {
        let denom = diag[i] - sub[i] * scratch[i - 1];
        scratch[i] = sup[i] / denom;
        values[i] = (values[i] - sub[i] * values[i - 1]) / denom;
    }
    for i in (0..m - 1).rev() {
        values[i] -= scratch[i] * values[i + 1];
    }
}

/// The collocation matrix rows (`sub`, `diag`, `sup`) of `m` samples.
fn collocation(m: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (mut sub, mut diag, mut sup) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
    for i in 0..m {
        let (l, b, _) = basis(i as f64, m);
        for (k, &value) in b.iter().enumerate() {
            let col = l - 2 + k;
            if col + 1 == i {
                sub[i] = value;
            } else if col == i {
                diag[i] = value;
            } else if col == i + 1 {
                sup[i] = value;
            }
            // Any other column holds a zero at the end samples (B_l(m−1) = 1 alone).
        }
    }
    (sub, diag, sup)
}

/// scikit-image's snake force: the partial derivatives of the interpolating quadratic
/// spline of `E = w_line·I + w_edge·sobel(I)`.
#[derive(Clone, Debug)]
pub struct SkimageField {
    width: usize,
    height: usize,
    /// Spline coefficients `c[j·width + i]` of `B_i(x)·B_j(y)`.
    coeffs: Vec<f64>,
}

impl SkimageField {
    /// The field of a row-major `width × height` float image (scikit-image's `image`).
    pub fn new(
        image: &[f64],
        width: usize,
        height: usize,
        w_line: f64,
        w_edge: f64,
    ) -> Result<Self, DeformError> {
        check_image(image, width, height)?;
        let mut coeffs: Vec<f64> = if w_edge != 0.0 {
            let edge = sobel(image, width, height)?;
            image
                .iter()
                .zip(&edge)
                .map(|(&i, &e)| w_line * i + w_edge * e)
                .collect()
        } else {
            image.iter().map(|&i| w_line * i).collect()
        };
        let (sub, diag, sup) = collocation(width);
        let mut scratch = vec![0.0; width.max(height)];
        for row in coeffs.chunks_exact_mut(width) {
            interpolate_line(row, &sub, &diag, &sup, &mut scratch);
        }
        let (sub, diag, sup) = collocation(height);
        let mut column = vec![0.0; height];
        for x in 0..width {
            for (y, c) in column.iter_mut().enumerate() {
                *c = coeffs[y * width + x];
            }
            interpolate_line(&mut column, &sub, &diag, &sup, &mut scratch);
            for (y, c) in column.iter().enumerate() {
                coeffs[y * width + x] = *c;
            }
        }
        Ok(Self {
            width,
            height,
            coeffs,
        })
    }

    /// The spline's value at column `x`, row `y` (equals `E` on the samples).
    pub fn value(&self, x: f64, y: f64) -> f64 {
        let (lx, bx, _) = basis(x, self.width);
        let (ly, by, _) = basis(y, self.height);
        self.combine(lx, &bx, ly, &by)
    }

    fn combine(&self, lx: usize, wx: &[f64; 3], ly: usize, wy: &[f64; 3]) -> f64 {
        let mut acc = 0.0;
        for (j, wyj) in wy.iter().enumerate() {
            let row = &self.coeffs[(ly - 2 + j) * self.width + lx - 2..];
            acc += wyj * (row[0] * wx[0] + row[1] * wx[1] + row[2] * wx[2]);
        }
        acc
    }
}

impl ExternalForce for SkimageField {
    /// `(∂s/∂x, ∂s/∂y)` of the spline, points clamped into the image's domain.
    fn force(&self, x: f64, y: f64) -> (f64, f64) {
        let (lx, bx, dbx) = basis(x, self.width);
        let (ly, by, dby) = basis(y, self.height);
        (self.combine(lx, &dbx, ly, &by), self.combine(lx, &bx, ly, &dby))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn spline_interpolates_and_reproduces_quadratics() {
        let (w, h) = (9, 7);
        let f = |x: f64, y: f64| 0.3 * x * x - 0.2 * x * y + 0.5 * y * y + x - 2.0 * y + 1.0;
        let img: Vec<f64> = (0..w * h).map(|i| f((i % w) as f64, (i / w) as f64)).collect();
        let field = SkimageField::new(&img, w, h, 1.0, 0.0).unwrap();
        for (i, &v) in img.iter().enumerate() {
            assert!((field.value((i % w) as f64, (i / w) as f64) - v).abs() < 1e-12);
        }
        // A quadratic spline reproduces a quadratic exactly, derivatives included.
        for (x, y) in [(0.3, 0.2), (2.5, 3.7), (7.9, 6.0), (4.0, 1.5)] {
            let (fx, fy) = field.force(x, y);
            assert!((fx - (0.6 * x - 0.2 * y + 1.0)).abs() < 1e-10, "{x} {y}");
            assert!((fy - (-0.2 * x + y - 2.0)).abs() < 1e-10);
        }
    }

    #[test]
    fn sobel_and_gaussian_follow_skimage_conventions() {
        let (w, h) = (6, 5);
        let step: Vec<f64> = (0..w * h).map(|i| if i % w >= 3 { 1.0 } else { 0.0 }).collect();
        let s = sobel(&step, w, h).unwrap();
        // Beside the step the column difference is 1 (smoothing weights sum to 1): 1/√2.
        assert!((s[2 * w + 2] - 1.0 / 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(s[2 * w], 0.0, "reflect border repeats the edge sample");
        let flat = gaussian(&vec![0.25; w * h], w, h, 2.0).unwrap();
        assert!(flat.iter().all(|v| (v - 0.25).abs() < 1e-15), "edges extended");
        let (bw, bh) = (21, 21);
        let mut delta = vec![0.0; bw * bh];
        delta[10 * bw + 10] = 1.0;
        let g = gaussian(&delta, bw, bh, 1.5).unwrap();
        assert!(
            (g.iter().sum::<f64>() - 1.0).abs() < 1e-12,
            "radius 6 fits inside"
        );
        assert!((g[10 * bw + 9] - g[9 * bw + 10]).abs() < 1e-15);
        assert!(gaussian(&step, w, h, f64::NAN).is_err());
        assert!(SkimageField::new(&step, w, h + 1, 0.0, 1.0).is_err());
    }
}
