//! The tracking Snake's force field: the gradient of the image energy
//! `E = w_line·G + w_edge·|∇G|` of a lightly blurred 8-bit image `G`, sampled bilinearly.
//!
//! Built on a region of interest with an origin in the frame, so the snake works in frame
//! coordinates while only the ROI is processed. Every buffer is kept and reused.

use mm_core::ImageView;
use mm_vision::filters::{gaussian_blur_5x5_into, sobel_3x3_i16_into, BlurScratch, Plane, SobelScratch};

use super::ExternalForce;
use crate::error::DeformError;

/// `sobel_3x3` of an 8-bit image is `8 · 255 ·` the derivative of the image scaled to `[0, 1]`.
const SOBEL_TO_UNIT_GRADIENT: f32 = 1.0 / (8.0 * 255.0);

/// A gradient field on a grid with its origin in the frame, sampled bilinearly.
#[derive(Clone, Debug, Default)]
pub struct GradientField {
    origin_x: f64,
    origin_y: f64,
    /// `(∂E/∂x, ∂E/∂y)` per pixel, row-major.
    grad: Vec<[f32; 2]>,
    width: usize,
    height: usize,
    blurred: Plane<u8>,
    blurred_again: Plane<u8>,
    energy: Plane<f32>,
    gx: Plane<i16>,
    gy: Plane<i16>,
    blur_scratch: BlurScratch,
    sobel_scratch: SobelScratch,
}

impl GradientField {
    /// An empty field (zero force everywhere) until [`GradientField::compute`].
    pub fn new() -> Self {
        Self::default()
    }

    /// The field of `image` (a ROI whose top-left pixel is at `(origin_x, origin_y)` in the
    /// frame): `image` blurred by `blur_passes` 5×5 binomial passes (σ ≈ 1.1 px each), then
    /// `E = w_line·G + w_edge·|∇G|` with `G` scaled to `[0, 1]`, then `∇E` by central
    /// differences.
    pub fn compute(
        &mut self,
        image: ImageView<'_, u8>,
        origin_x: u32,
        origin_y: u32,
        blur_passes: u32,
        w_line: f64,
        w_edge: f64,
    ) -> Result<(), DeformError> {
        let (w, h) = (image.width(), image.height());
        if w < 3 || h < 3 {
            return Err(DeformError::ImageTooSmall {
                what: "snake force field",
                width: w,
                height: h,
                min_width: 3,
                min_height: 3,
            });
        }
        self.blurred.resize(w, h)?;
        for (y, row) in image.rows().enumerate() {
            self.blurred.row_mut(y as u32).copy_from_slice(row);
        }
        for _ in 0..blur_passes {
            gaussian_blur_5x5_into(
                &self.blurred.view(),
                &mut self.blurred_again,
                &mut self.blur_scratch,
            )?;
            std::mem::swap(&mut self.blurred, &mut self.blurred_again);
        }
        sobel_3x3_i16_into(
            &self.blurred.view(),
            &mut self.gx,
            &mut self.gy,
            &mut self.sobel_scratch,
        )?;
        self.energy.resize(w, h)?;
        let (wl, we) = (w_line as f32, w_edge as f32);
        for y in 0..h {
            let (g, gx, gy) = (self.blurred.row(y), self.gx.row(y), self.gy.row(y));
            for (x, e) in self.energy.row_mut(y).iter_mut().enumerate() {
                let mag = f32::from(gx[x]).hypot(f32::from(gy[x])) * SOBEL_TO_UNIT_GRADIENT;
                *e = wl * f32::from(g[x]) / 255.0 + we * mag;
            }
        }
        let (wu, hu) = (w as usize, h as usize);
        self.grad.resize(wu * hu, [0.0; 2]);
        let e = self.energy.as_slice();
        for y in 0..hu {
            let (up, down) = (y.saturating_sub(1), (y + 1).min(hu - 1));
            let dy_scale = 1.0 / (down - up) as f32;
            for x in 0..wu {
                let (left, right) = (x.saturating_sub(1), (x + 1).min(wu - 1));
                let dx = (e[y * wu + right] - e[y * wu + left]) / (right - left) as f32;
                let dy = (e[down * wu + x] - e[up * wu + x]) * dy_scale;
                self.grad[y * wu + x] = [dx, dy];
            }
        }
        self.width = wu;
        self.height = hu;
        self.origin_x = f64::from(origin_x);
        self.origin_y = f64::from(origin_y);
        Ok(())
    }

    /// The energy `E` of the last [`GradientField::compute`] (ROI coordinates).
    pub fn energy(&self) -> &Plane<f32> {
        &self.energy
    }
}

impl ExternalForce for GradientField {
    /// Bilinear interpolation of `∇E`; points outside the grid take its nearest edge value.
    fn force(&self, x: f64, y: f64) -> (f64, f64) {
        if self.width < 2 || self.height < 2 {
            return (0.0, 0.0);
        }
        let u = (x - self.origin_x).clamp(0.0, (self.width - 1) as f64);
        let v = (y - self.origin_y).clamp(0.0, (self.height - 1) as f64);
        let (x0, y0) = (
            (u as usize).min(self.width - 2),
            (v as usize).min(self.height - 2),
        );
        let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
        let at = |xx: usize, yy: usize| self.grad[yy * self.width + xx];
        let (a, b, c, d) = (at(x0, y0), at(x0 + 1, y0), at(x0, y0 + 1), at(x0 + 1, y0 + 1));
        let lerp = |k: usize| {
            let top = a[k] + (b[k] - a[k]) * fx;
            let bottom = c[k] + (d[k] - c[k]) * fx;
            f64::from(top + (bottom - top) * fy)
        };
        (lerp(0), lerp(1))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn edge_force_points_towards_the_step() {
        // A vertical step at x = 10 (dark left, bright right), ROI at (100, 50).
        let (w, h) = (24u32, 12u32);
        let pixels: Vec<u8> = (0..w * h).map(|i| if i % w < 10 { 0 } else { 255 }).collect();
        let view = ImageView::from_slice(&pixels, w, h, 1).unwrap();
        let mut field = GradientField::new();
        field.compute(view, 100, 50, 1, 0.0, 1.0).unwrap();
        let (left, _) = field.force(100.0 + 7.0, 56.0);
        let (right, _) = field.force(100.0 + 12.0, 56.0);
        assert!(left > 0.0 && right < 0.0, "{left} {right}");
        // Line energy alone climbs the brightness.
        field.compute(view, 100, 50, 1, 1.0, 0.0).unwrap();
        assert!(field.force(109.5, 56.0).0 > 0.0);
        assert_eq!(GradientField::new().force(1.0, 1.0), (0.0, 0.0));
    }
}
