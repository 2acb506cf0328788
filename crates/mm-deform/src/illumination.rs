//! The illumination estimate of the enhancement (paper Fig. 2's non-uniform background): a
//! high quantile of each block of the frame (objects are darker than the medium), a grey
//! closing of the block grid (fills the blocks the embryo or the holding pipette covers),
//! bilinear interpolation to every pixel, kept as the gain that flattens the background.

use mm_core::ImageView;

use crate::enhance::EnhanceParams;
use crate::error::DeformError;

/// Fixed-point shift of the illumination gain (`gain · 2⁸`).
pub(crate) const GAIN_SHIFT: u32 = 8;

/// The illumination of a frame: the gain that flattens its background to `flat_level`.
#[derive(Clone, Debug)]
pub struct Illumination {
    pub(crate) width: u32,
    pub(crate) height: u32,
    /// `flat_level / background · 2⁸` per pixel.
    pub(crate) gain: Vec<u16>,
}

impl Illumination {
    /// Estimates the background of `frame` (see the module docs).
    pub fn estimate(frame: ImageView<'_, u8>, params: &EnhanceParams) -> Result<Self, DeformError> {
        params.validate()?;
        let (w, h) = (frame.width() as usize, frame.height() as usize);
        let block = params.background_block_px as usize;
        let (gw, gh) = (w.div_ceil(block), h.div_ceil(block));
        let mut grid = vec![0.0f64; gw * gh];
        let mut hist = [0u32; 256];
        for by in 0..gh {
            for bx in 0..gw {
                hist.fill(0);
                let (x0, y0) = (bx * block, by * block);
                let (x1, y1) = ((x0 + block).min(w), (y0 + block).min(h));
                for y in y0..y1 {
                    for &v in &frame.row(y as u32)[x0..x1] {
                        hist[v as usize] += 1;
                    }
                }
                let rank = (params.background_quantile * ((x1 - x0) * (y1 - y0) - 1) as f64).round() as u32;
                let mut seen = 0u32;
                let level = hist.iter().position(|&c| {
                    seen += c;
                    seen > rank
                });
                grid[by * gw + bx] = level.unwrap_or(255).max(1) as f64;
            }
        }
        let k = params.background_fill_blocks as usize;
        let grid = grey_filter(&grey_filter(&grid, gw, gh, k, f64::max), gw, gh, k, f64::min);
        let mut gain = vec![0u16; w * h];
        let scale = params.flat_level * f64::from(1u32 << GAIN_SHIFT);
        for y in 0..h {
            // Grid values sit at block centres; bilinear between them, clamped at the edges.
            let gy = ((y as f64 + 0.5) / block as f64 - 0.5).clamp(0.0, (gh - 1) as f64);
            let (y0, fy) = ((gy as usize).min(gh.saturating_sub(2)), 0.0);
            let fy = if gh > 1 { gy - y0 as f64 } else { fy };
            let y1 = (y0 + 1).min(gh - 1);
            for x in 0..w {
                let gx = ((x as f64 + 0.5) / block as f64 - 0.5).clamp(0.0, (gw - 1) as f64);
                let x0 = (gx as usize).min(gw.saturating_sub(2));
                let fx = if gw > 1 { gx - x0 as f64 } else { 0.0 };
                let x1 = (x0 + 1).min(gw - 1);
                let top = grid[y0 * gw + x0] * (1.0 - fx) + grid[y0 * gw + x1] * fx;
                let bottom = grid[y1 * gw + x0] * (1.0 - fx) + grid[y1 * gw + x1] * fx;
                let background = top * (1.0 - fy) + bottom * fy;
                gain[y * w + x] = (scale / background).round().min(f64::from(u16::MAX)) as u16;
            }
        }
        Ok(Self {
            width: frame.width(),
            height: frame.height(),
            gain,
        })
    }

    /// The estimated background grey level at pixel `(x, y)`, for a given `flat_level`.
    pub fn background_at(&self, x: u32, y: u32, flat_level: f64) -> Option<f64> {
        (x < self.width && y < self.height).then(|| {
            let g = f64::from(self.gain[y as usize * self.width as usize + x as usize]);
            flat_level * f64::from(1u32 << GAIN_SHIFT) / g.max(1.0)
        })
    }
}

/// Max or min over the `(2k + 1)²` square of a small grid (edges clamped).
fn grey_filter(grid: &[f64], gw: usize, gh: usize, k: usize, pick: fn(f64, f64) -> f64) -> Vec<f64> {
    let mut out = vec![0.0; grid.len()];
    for y in 0..gh {
        for x in 0..gw {
            let mut acc = grid[y * gw + x];
            for yy in y.saturating_sub(k)..=(y + k).min(gh - 1) {
                for xx in x.saturating_sub(k)..=(x + k).min(gw - 1) {
                    acc = pick(acc, grid[yy * gw + xx]);
                }
            }
            out[y * gw + x] = acc;
        }
    }
    out
}
