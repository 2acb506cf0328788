//! Sub-pixel template alignment by Lucas–Kanade (inverse compositional, translation only).
//!
//! A quadratic fit to the 3×3 NCC scores around the peak is biased for sharp features: when
//! the correlation peak is narrower than a pixel it is cone-shaped, and the fit "locks" the
//! estimate towards whole pixels (errors up to half a pixel were measured on the simulator's
//! 5x needle). Here the template is aligned to the image directly instead: starting from the
//! integer peak, Gauss–Newton steps minimise `Σ (Î(x + p) − T̂(x))²` over the shift `p`, where
//! `T̂` and `Î` are the template and the bilinearly resampled image, each normalised to zero
//! mean and unit variance (so, like NCC, gain and offset do not matter). The template's
//! gradients and the Gauss–Newton matrix are computed once (inverse compositional form, Baker &
//! Matthews 2004), so an iteration costs one resampling of the patch.

use mm_core::{ImageView, Point2, Px, Vector2};

use crate::error::VisionError;

/// Iterations stop when a step is smaller than this (px).
const CONVERGED_STEP_PX: f64 = 0.02;
/// At most this many Gauss–Newton iterations.
const MAX_ITERATIONS: usize = 3;
/// The refinement may move the estimate at most this far from its start (px); farther means
/// it diverged, and the start is kept.
const MAX_SHIFT_PX: f64 = 1.5;

/// A template prepared for sub-pixel alignment.
#[derive(Clone, Debug)]
pub struct SubpixelAligner {
    width: usize,
    height: usize,
    grad_x: Vec<f32>,
    grad_y: Vec<f32>,
    /// Inverse of the 2×2 Gauss–Newton matrix Σ ∇T ∇Tᵀ.
    inverse_hessian: [[f64; 2]; 2],
    /// Σ ∂T/∂x and Σ ∂T/∂y.
    gradient_sums: (f64, f64),
    /// Σ T·∂T/∂x and Σ T·∂T/∂y.
    gradient_value_sums: (f64, f64),
}

impl SubpixelAligner {
    /// Prepares `template` (8-bit grey). Fails when it is smaller than 4×4 or has no gradient
    /// (flat), since then no shift can be measured.
    pub fn new(template: ImageView<'_, u8>) -> Result<Self, VisionError> {
        let (tw, th) = (template.width() as usize, template.height() as usize);
        if tw < 4 || th < 4 {
            return Err(VisionError::TemplateTooLarge {
                template_width: 4,
                template_height: 4,
                image_width: tw as u32,
                image_height: th as u32,
            });
        }
        let at = |x: usize, y: usize| template.row(y as u32)[x] as f64;
        let (w, h) = (tw - 2, th - 2);
        let mut raw = Vec::with_capacity(w * h);
        for y in 1..th - 1 {
            for x in 1..tw - 1 {
                raw.push(at(x, y));
            }
        }
        let (mean, sd) = mean_sd(&raw);
        if sd <= 0.0 {
            return Err(VisionError::ConstantTemplate { variance: 0.0 });
        }
        let values: Vec<f64> = raw.iter().map(|v| (v - mean) / sd).collect();
        let (mut grad_x, mut grad_y): (Vec<f64>, Vec<f64>) =
            (Vec::with_capacity(w * h), Vec::with_capacity(w * h));
        for y in 1..th - 1 {
            for x in 1..tw - 1 {
                grad_x.push(0.5 * (at(x + 1, y) - at(x - 1, y)) / sd);
                grad_y.push(0.5 * (at(x, y + 1) - at(x, y - 1)) / sd);
            }
        }
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for (gx, gy) in grad_x.iter().zip(&grad_y) {
            a += gx * gx;
            b += gx * gy;
            c += gy * gy;
        }
        let det = a * c - b * b;
        if !(det.is_finite() && det > 1e-9 * (a + c).powi(2).max(1e-300)) {
            return Err(VisionError::ConstantTemplate { variance: det });
        }
        let gradient_sums = (grad_x.iter().sum(), grad_y.iter().sum());
        let gradient_value_sums = (
            grad_x.iter().zip(&values).map(|(g, v)| g * v).sum(),
            grad_y.iter().zip(&values).map(|(g, v)| g * v).sum(),
        );
        Ok(Self {
            width: w,
            height: h,
            grad_x: grad_x.iter().map(|&g| g as f32).collect(),
            grad_y: grad_y.iter().map(|&g| g as f32).collect(),
            inverse_hessian: [[c / det, -b / det], [-b / det, a / det]],
            gradient_sums,
            gradient_value_sums,
        })
    }

    /// Refines the position of the template's top-left pixel in `frame`, starting from
    /// `top_left` (e.g. the integer NCC peak), and returns the refined sub-pixel top-left.
    /// Falls back to the start when the template would leave the frame or the iteration
    /// diverges.
    pub fn refine(&mut self, frame: ImageView<'_, u8>, top_left: Point2<Px>) -> Point2<Px> {
        let (fw, fh) = (frame.width() as f64, frame.height() as f64);
        let mut p = top_left;
        for _ in 0..MAX_ITERATIONS {
            // Interior sample (x, y) of the template sits at frame (p.x + 1 + x, p.y + 1 + y).
            let (ox, oy) = (p.x + 1.0, p.y + 1.0);
            if ox < 0.0
                || oy < 0.0
                || ox + self.width as f64 >= fw - 1.0
                || oy + self.height as f64 >= fh - 1.0
            {
                return top_left;
            }
            // One pass: the resampled patch's sums and its products with the gradients. With
            // Î = (W − mean)/sd, Σ ∇T·(Î − T) = (Σ ∇T·W − mean·Σ ∇T)/sd − Σ ∇T·T.
            let sums = self.resample_sums(&frame, ox, oy);
            let n = (self.width * self.height) as f64;
            let mean = sums.sum / n;
            let var = sums.sum_sq / n - mean * mean;
            if var <= 0.0 {
                return top_left;
            }
            let sd = var.sqrt();
            let bx = (sums.gx_w - mean * self.gradient_sums.0) / sd - self.gradient_value_sums.0;
            let by = (sums.gy_w - mean * self.gradient_sums.1) / sd - self.gradient_value_sums.1;
            let h = &self.inverse_hessian;
            let step = Vector2::<Px>::new(h[0][0] * bx + h[0][1] * by, h[1][0] * bx + h[1][1] * by);
            // Inverse compositional: the template's warp is inverted into the image's.
            p -= step;
            if p.distance(&top_left) > MAX_SHIFT_PX || !p.is_finite() {
                return top_left;
            }
            if step.norm() < CONVERGED_STEP_PX {
                break;
            }
        }
        p
    }

    /// Bilinearly resamples the frame under the template's interior at offset `(ox, oy)` and
    /// returns the sums an iteration needs (no buffer: the values are consumed as they come).
    fn resample_sums(&self, frame: &ImageView<'_, u8>, ox: f64, oy: f64) -> PatchSums {
        let (x0, y0) = (ox.floor(), oy.floor());
        let (fx, fy) = ((ox - x0) as f32, (oy - y0) as f32);
        let (x0, y0) = (x0 as usize, y0 as u32);
        let weights = BilinearWeights {
            w00: (1.0 - fx) * (1.0 - fy),
            w10: fx * (1.0 - fy),
            w01: (1.0 - fx) * fy,
            w11: fx * fy,
        };
        let mut sums = PatchSums::default();
        for y in 0..self.height {
            let top = &frame.row(y0 + y as u32)[x0..x0 + self.width + 1];
            let bottom = &frame.row(y0 + y as u32 + 1)[x0..x0 + self.width + 1];
            let gx = &self.grad_x[y * self.width..(y + 1) * self.width];
            let gy = &self.grad_y[y * self.width..(y + 1) * self.width];
            let row = row_sums(top, bottom, gx, gy, &weights);
            sums.sum += row[0] as f64;
            sums.sum_sq += row[1] as f64;
            sums.gx_w += row[2] as f64;
            sums.gy_w += row[3] as f64;
        }
        sums
    }
}

/// Bilinear weights of the four neighbours.
#[derive(Clone, Copy, Debug)]
struct BilinearWeights {
    w00: f32,
    w10: f32,
    w01: f32,
    w11: f32,
}

/// Lanes of the row accumulators: independent partial sums let the compiler vectorise the
/// loop (a single running f32 sum cannot be reordered).
const LANES: usize = 8;

/// One row's Σ W, Σ W², Σ ∂T/∂x·W, Σ ∂T/∂y·W, in f32 (at most a few hundred terms of 8-bit
/// values; the totals over rows are kept in f64).
fn row_sums(top: &[u8], bottom: &[u8], gx: &[f32], gy: &[f32], k: &BilinearWeights) -> [f32; 4] {
    let width = gx.len();
    let sample = |x: usize| {
        k.w00 * top[x] as f32
            + k.w10 * top[x + 1] as f32
            + k.w01 * bottom[x] as f32
            + k.w11 * bottom[x + 1] as f32
    };
    let (mut s, mut q, mut a, mut b) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
    let full = width - width % LANES;
    for base in (0..full).step_by(LANES) {
        let (t0, t1) = (&top[base..base + LANES], &top[base + 1..base + LANES + 1]);
        let (b0, b1) = (&bottom[base..base + LANES], &bottom[base + 1..base + LANES + 1]);
        let (gxs, gys) = (&gx[base..base + LANES], &gy[base..base + LANES]);
        for lane in 0..LANES {
            let v = k.w00 * t0[lane] as f32
                + k.w10 * t1[lane] as f32
                + k.w01 * b0[lane] as f32
                + k.w11 * b1[lane] as f32;
            s[lane] += v;
            q[lane] += v * v;
            a[lane] += gxs[lane] * v;
            b[lane] += gys[lane] * v;
        }
    }
    let mut out = [
        s.iter().sum::<f32>(),
        q.iter().sum(),
        a.iter().sum(),
        b.iter().sum(),
    ];
    for x in full..width {
        let v = sample(x);
        out[0] += v;
        out[1] += v * v;
        out[2] += gx[x] * v;
        out[3] += gy[x] * v;
    }
    out
}

/// Sums over a resampled patch `W`: Σ W, Σ W², Σ ∂T/∂x·W, Σ ∂T/∂y·W.
#[derive(Clone, Copy, Debug, Default)]
struct PatchSums {
    sum: f64,
    sum_sq: f64,
    gx_w: f64,
    gy_w: f64,
}

fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blob(cx: f64, cy: f64, w: usize, h: usize) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let r2 = (x - cx).powi(2) + 0.5 * (y - cy).powi(2);
                (30.0 + 200.0 * (-r2 / 8.0).exp()) as u8
            })
            .collect()
    }

    #[test]
    fn recovers_fractional_shifts() {
        let t = blob(12.0, 12.0, 25, 25);
        let tv = ImageView::from_slice(&t, 25, 25, 1).unwrap();
        let mut aligner = SubpixelAligner::new(tv).unwrap();
        for (dx, dy) in [(0.3, -0.2), (-0.45, 0.4), (0.1, 0.05)] {
            let img = blob(40.0 + dx, 30.0 + dy, 80, 60);
            let iv = ImageView::from_slice(&img, 80, 60, 1).unwrap();
            let p = aligner.refine(iv, Point2::new(28.0, 18.0));
            assert!(
                (p.x - (28.0 + dx)).abs() < 0.03 && (p.y - (18.0 + dy)).abs() < 0.03,
                "{p:?} for ({dx}, {dy})"
            );
        }
    }

    #[test]
    fn flat_template_and_frame_edges_are_handled() {
        let flat = vec![9u8; 100];
        assert!(SubpixelAligner::new(ImageView::from_slice(&flat, 10, 10, 1).unwrap()).is_err());
        let t = blob(12.0, 12.0, 25, 25);
        let mut aligner = SubpixelAligner::new(ImageView::from_slice(&t, 25, 25, 1).unwrap()).unwrap();
        let img = blob(12.0, 12.0, 30, 30);
        let start = Point2::new(0.0, 0.0);
        // At the frame's edge it stays put rather than reading outside the frame.
        let p = aligner.refine(ImageView::from_slice(&img, 30, 30, 1).unwrap(), start);
        assert!(p.distance(&start) < 0.05, "{p:?}");
        let p = aligner.refine(
            ImageView::from_slice(&img, 30, 30, 1).unwrap(),
            Point2::new(-3.0, 2.0),
        );
        assert_eq!(p, Point2::new(-3.0, 2.0));
    }
}
