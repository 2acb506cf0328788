//! Gradient Hough transform for one circle (the undeformed embryo on the first frame, paper
//! §3.2), which initialises the Snake.
//!
//! As OpenCV's `HOUGH_GRADIENT`: every edge pixel (Sobel magnitude above a share of the
//! largest) votes for centres along its gradient line, both ways, at the radii of the range;
//! the most voted centre (3×3 sums) wins; the radius is the peak of the histogram of the
//! edge pixels' distances from it. Both are then refined by an algebraic least-squares circle
//! (Kåsa) through the edge pixels within `inlier_px` of the circle found.

use mm_core::{ImageView, Point2, Px};
use mm_vision::filters::{gaussian_blur_5x5_into, sobel_3x3_i16_into, BlurScratch, Plane, SobelScratch};
use nalgebra::{Matrix3, Vector3};

use crate::error::{check_range, DeformError};

/// Parameters of the circle search.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HoughParams {
    /// Smallest radius searched, px.
    pub min_radius_px: f64,
    /// Largest radius searched, px.
    pub max_radius_px: f64,
    /// Edge pixels: Sobel magnitude at least this share of the largest.
    pub edge_fraction: f64,
    /// Edge pixels within this distance of the voted circle refine it, px.
    pub inlier_px: f64,
}

impl Default for HoughParams {
    fn default() -> Self {
        Self {
            min_radius_px: 40.0,
            max_radius_px: 130.0,
            edge_fraction: 0.3,
            inlier_px: 3.0,
        }
    }
}

impl HoughParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), DeformError> {
        check_range("hough.min_radius_px", self.min_radius_px, 1.0, 1e4)?;
        check_range("hough.max_radius_px", self.max_radius_px, self.min_radius_px, 1e4)?;
        check_range("hough.edge_fraction", self.edge_fraction, 0.0, 1.0)?;
        check_range("hough.inlier_px", self.inlier_px, 0.1, 100.0)
    }
}

/// A circle in the frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Circle {
    /// Centre, px.
    pub centre_px: Point2<Px>,
    /// Radius, px.
    pub radius_px: f64,
    /// Votes of the centre (3×3 sum).
    pub votes: u32,
}

/// The Hough transform with its buffers.
#[derive(Clone, Debug, Default)]
pub struct HoughCircles {
    blurred: Plane<u8>,
    gx: Plane<i16>,
    gy: Plane<i16>,
    accumulator: Vec<u32>,
    edges: Vec<(f64, f64, f64, f64)>,
    histogram: Vec<f64>,
    blur: BlurScratch,
    sobel: SobelScratch,
}

impl HoughCircles {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// The best circle in `image` (a ROI whose top-left pixel is `(origin_x, origin_y)`).
    pub fn find(
        &mut self,
        image: ImageView<'_, u8>,
        origin_x: u32,
        origin_y: u32,
        params: &HoughParams,
    ) -> Result<Circle, DeformError> {
        params.validate()?;
        let (w, h) = (image.width() as usize, image.height() as usize);
        gaussian_blur_5x5_into(&image, &mut self.blurred, &mut self.blur)?;
        sobel_3x3_i16_into(&self.blurred.view(), &mut self.gx, &mut self.gy, &mut self.sobel)?;
        let (gx, gy) = (self.gx.as_slice(), self.gy.as_slice());
        let magnitude = |i: usize| f64::from(gx[i]).hypot(f64::from(gy[i]));
        let largest = (0..w * h).map(magnitude).fold(0.0, f64::max);
        let none = DeformError::NoCircle {
            min_radius_px: params.min_radius_px,
            max_radius_px: params.max_radius_px,
            votes: 0,
        };
        if largest <= 0.0 {
            return Err(none);
        }
        self.edges.clear();
        for i in 0..w * h {
            let m = magnitude(i);
            if m >= params.edge_fraction * largest && m > 0.0 {
                let (ux, uy) = (f64::from(gx[i]) / m, f64::from(gy[i]) / m);
                self.edges.push(((i % w) as f64, (i / w) as f64, ux, uy));
            }
        }
        self.accumulator.clear();
        self.accumulator.resize(w * h, 0);
        let (r0, r1) = (
            params.min_radius_px.round() as i64,
            params.max_radius_px.round() as i64,
        );
        for &(x, y, ux, uy) in &self.edges {
            for sign in [-1.0, 1.0] {
                for r in r0..=r1 {
                    let cx = (x + sign * ux * r as f64).round();
                    let cy = (y + sign * uy * r as f64).round();
                    if cx >= 0.0 && cy >= 0.0 && cx < w as f64 && cy < h as f64 {
                        self.accumulator[cy as usize * w + cx as usize] += 1;
                    }
                }
            }
        }
        let (mut best, mut best_at) = (0u32, (0usize, 0usize));
        for y in 1..h.saturating_sub(1) {
            for x in 1..w.saturating_sub(1) {
                let mut sum = 0;
                for yy in y - 1..=y + 1 {
                    sum += self.accumulator[yy * w + x - 1..=yy * w + x + 1]
                        .iter()
                        .sum::<u32>();
                }
                if sum > best {
                    best = sum;
                    best_at = (x, y);
                }
            }
        }
        if best == 0 {
            return Err(none);
        }
        let (cx, cy) = (best_at.0 as f64, best_at.1 as f64);
        // Radius histogram, 1 px bins.
        self.histogram.clear();
        self.histogram.resize((r1 - r0 + 1) as usize, 0.0);
        for &(x, y, _, _) in &self.edges {
            let d = (x - cx).hypot(y - cy).round() as i64;
            if (r0..=r1).contains(&d) {
                self.histogram[(d - r0) as usize] += 1.0;
            }
        }
        let smoothed = |k: usize| {
            let lo = k.saturating_sub(1);
            let hi = (k + 1).min(self.histogram.len() - 1);
            self.histogram[lo..=hi].iter().sum::<f64>()
        };
        let peak = (0..self.histogram.len())
            .max_by(|&a, &b| smoothed(a).total_cmp(&smoothed(b)))
            .unwrap_or(0);
        let radius = (r0 + peak as i64) as f64;
        let refined = self
            .refine(cx, cy, radius, params.inlier_px)
            .unwrap_or((cx, cy, radius));
        Ok(Circle {
            centre_px: Point2::new(refined.0 + f64::from(origin_x), refined.1 + f64::from(origin_y)),
            radius_px: refined.2,
            votes: best,
        })
    }

    /// Kåsa fit `x² + y² + D·x + E·y + F = 0` through the edge pixels near the circle.
    fn refine(&self, cx: f64, cy: f64, radius: f64, inlier_px: f64) -> Option<(f64, f64, f64)> {
        let mut ata = Matrix3::<f64>::zeros();
        let mut atb = Vector3::<f64>::zeros();
        let mut count = 0usize;
        for &(x, y, _, _) in &self.edges {
            if ((x - cx).hypot(y - cy) - radius).abs() > inlier_px {
                continue;
            }
            // Centred coordinates keep the normal equations well conditioned.
            let (u, v) = (x - cx, y - cy);
            let row = Vector3::new(u, v, 1.0);
            ata += row * row.transpose();
            atb += row * -(u * u + v * v);
            count += 1;
        }
        if count < 8 {
            return None;
        }
        let sol = ata.lu().solve(&atb)?;
        let (a, b) = (-sol[0] / 2.0, -sol[1] / 2.0);
        let r2 = a * a + b * b - sol[2];
        (r2 > 0.0).then(|| (cx + a, cy + b, r2.sqrt()))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn finds_a_disk_with_sub_pixel_centre_and_radius() {
        let (w, h) = (200u32, 160u32);
        let (cx, cy, r) = (93.4, 81.7, 52.3);
        let pixels: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = (f64::from(i % w), f64::from(i / w));
                let d = (x - cx).hypot(y - cy) - r;
                (255.0 * (0.5 - d).clamp(0.0, 1.0)) as u8
            })
            .collect();
        let view = ImageView::from_slice(&pixels, w, h, 1).unwrap();
        let mut hough = HoughCircles::new();
        let params = HoughParams {
            min_radius_px: 30.0,
            max_radius_px: 80.0,
            ..HoughParams::default()
        };
        let c = hough.find(view, 10, 20, &params).unwrap();
        assert!((c.centre_px.x - (cx + 10.0)).abs() < 0.3, "{c:?}");
        assert!((c.centre_px.y - (cy + 20.0)).abs() < 0.3);
        assert!((c.radius_px - r).abs() < 0.6);
        let flat = vec![0u8; (w * h) as usize];
        let view = ImageView::from_slice(&flat, w, h, 1).unwrap();
        assert!(matches!(
            hough.find(view, 0, 0, &params),
            Err(DeformError::NoCircle { .. })
        ));
    }
}
