//! Seeded procedural noise shared by the specimen generators: value noise and its fractal sum,
//! smooth fields sampled coarsely and upsampled, and periodic texture tiles.
//!
//! Everything here draws its randomness from a [`SimRng`] at construction and is a pure function
//! of position afterwards, so a generator's output depends only on the order of construction.

use crate::rng::SimRng;

/// Side of a [`Tile`], pixels; a power of two so that wrap-around is a mask.
pub(super) const TILE_SIZE: usize = 512;
const TILE_MASK: usize = TILE_SIZE - 1;

/// Hermite interpolation: 0 below `edge0`, 1 above `edge1`, `3t² - 2t³` between.
pub(super) fn smoothstep(edge0: f64, edge1: f64, x: f64) -> f64 {
    let t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Smooth value noise on a periodic lattice of `nx × ny` nodes `spacing_px` apart, in `[0, 1]`.
pub(super) struct ValueNoise {
    values: Vec<f32>,
    nx: usize,
    ny: usize,
    inv_spacing: f64,
}

impl ValueNoise {
    pub(super) fn new(rng: &mut SimRng, nx: usize, ny: usize, spacing_px: f64) -> Self {
        let (nx, ny) = (nx.max(1), ny.max(1));
        let values = (0..nx * ny).map(|_| rng.uniform() as f32).collect();
        Self {
            values,
            nx,
            ny,
            inv_spacing: 1.0 / spacing_px,
        }
    }

    pub(super) fn sample(&self, x: f64, y: f64) -> f64 {
        let (fx, fy) = (x * self.inv_spacing, y * self.inv_spacing);
        let (x0, y0) = (fx.floor(), fy.floor());
        let (tx, ty) = (smoothstep(0.0, 1.0, fx - x0), smoothstep(0.0, 1.0, fy - y0));
        let ix = (x0 as i64).rem_euclid(self.nx as i64) as usize;
        let iy = (y0 as i64).rem_euclid(self.ny as i64) as usize;
        let (ix1, iy1) = ((ix + 1) % self.nx, (iy + 1) % self.ny);
        let at = |i: usize, j: usize| f64::from(self.values[j * self.nx + i]);
        let top = at(ix, iy) + (at(ix1, iy) - at(ix, iy)) * tx;
        let bottom = at(ix, iy1) + (at(ix1, iy1) - at(ix, iy1)) * tx;
        top + (bottom - top) * ty
    }
}

/// Fractal sum of value noise: octaves twice as fine at half the amplitude, in `[0, 1]`.
pub(super) struct Fbm {
    octaves: Vec<ValueNoise>,
}

impl Fbm {
    /// Noise with its coarsest nodes `spacing_px` apart, not repeating over `extent_px`.
    pub(super) fn new(rng: &mut SimRng, extent_px: f64, spacing_px: f64, octaves: usize) -> Self {
        let octaves = (0..octaves)
            .map(|k| {
                let spacing = (spacing_px / f64::from(1u32 << k)).max(1.0);
                let nodes = (extent_px / spacing).ceil() as usize + 2;
                ValueNoise::new(rng, nodes, nodes, spacing)
            })
            .collect();
        Self { octaves }
    }

    pub(super) fn sample(&self, x: f64, y: f64) -> f64 {
        let (mut sum, mut norm, mut amplitude) = (0.0, 0.0, 1.0);
        for octave in &self.octaves {
            sum += amplitude * octave.sample(x, y);
            norm += amplitude;
            amplitude *= 0.5;
        }
        sum / norm.max(f64::MIN_POSITIVE)
    }
}

/// A smooth field sampled every `step_px` over `[0, width] × [0, height]` and upsampled
/// bilinearly, so the per-pixel cost does not depend on how expensive the field is.
pub(super) struct CoarseField {
    values: Vec<f32>,
    nx: usize,
    ny: usize,
    inv_step: f64,
}

impl CoarseField {
    pub(super) fn new(width: f64, height: f64, step_px: f64, mut f: impl FnMut(f64, f64) -> f64) -> Self {
        let nx = (width / step_px).ceil() as usize + 2;
        let ny = (height / step_px).ceil() as usize + 2;
        let mut values = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                values.push(f(i as f64 * step_px, j as f64 * step_px) as f32);
            }
        }
        Self {
            values,
            nx,
            ny,
            inv_step: 1.0 / step_px,
        }
    }

    /// The field at every pixel of a `width × height` image, row-major.
    pub(super) fn upsample(&self, width: usize, height: usize) -> Vec<f32> {
        let limit = |n: usize| (n - 1) as f64 - 1e-6;
        let columns: Vec<(usize, f32)> = (0..width)
            .map(|x| {
                let fx = (x as f64 * self.inv_step).clamp(0.0, limit(self.nx));
                (fx as usize, (fx - fx.floor()) as f32)
            })
            .collect();
        let mut out = Vec::with_capacity(width * height);
        for y in 0..height {
            let fy = (y as f64 * self.inv_step).clamp(0.0, limit(self.ny));
            let (j, ty) = (fy as usize, (fy - fy.floor()) as f32);
            let (top, bottom) = (&self.values[j * self.nx..], &self.values[(j + 1) * self.nx..]);
            out.extend(columns.iter().map(|&(i, tx)| {
                let a = top[i] + (top[i + 1] - top[i]) * tx;
                let b = bottom[i] + (bottom[i + 1] - bottom[i]) * tx;
                a + (b - a) * ty
            }));
        }
        out
    }

    /// The value below which a fraction `q` of the samples lie (`-∞` for `q ≤ 0`).
    pub(super) fn quantile(&self, q: f64) -> f64 {
        if q <= 0.0 {
            return f64::NEG_INFINITY;
        }
        let mut sorted = self.values.clone();
        sorted.sort_by(f32::total_cmp);
        let rank = ((q * sorted.len() as f64) as usize).min(sorted.len() - 1);
        f64::from(sorted[rank]) + if q >= 1.0 { 1.0 } else { 0.0 }
    }
}

/// A periodic `TILE_SIZE²` texture, zero mean and unit variance, read at integer pixels with
/// wrap-around: cheap fine texture without per-pixel noise evaluation.
pub(super) struct Tile {
    values: Vec<f32>,
}

impl Tile {
    /// Fractal noise with grain `grain_px` (the coarsest octave's node spacing).
    pub(super) fn new(rng: &mut SimRng, grain_px: f64, octaves: u32) -> Self {
        let mut values = vec![0.0f64; TILE_SIZE * TILE_SIZE];
        let mut amplitude = 1.0;
        for k in 0..octaves {
            // A whole number of nodes across the tile keeps it periodic.
            let nodes = (TILE_SIZE as f64 / grain_px * f64::from(1u32 << k))
                .round()
                .clamp(1.0, TILE_SIZE as f64) as usize;
            let noise = ValueNoise::new(rng, nodes, nodes, TILE_SIZE as f64 / nodes as f64);
            // Lattice cell and smoothed fraction per column, computed once per octave.
            let axis: Vec<(usize, usize, f64)> = (0..TILE_SIZE)
                .map(|i| {
                    let f = i as f64 * noise.inv_spacing;
                    let cell = f as usize % nodes;
                    (cell, (cell + 1) % nodes, smoothstep(0.0, 1.0, f - f.floor()))
                })
                .collect();
            for (y, row) in values.chunks_mut(TILE_SIZE).enumerate() {
                let (j0, j1, ty) = axis[y];
                let (top, bottom) = (&noise.values[j0 * nodes..], &noise.values[j1 * nodes..]);
                for (v, &(i0, i1, tx)) in row.iter_mut().zip(&axis) {
                    let a = f64::from(top[i0]) + f64::from(top[i1] - top[i0]) * tx;
                    let b = f64::from(bottom[i0]) + f64::from(bottom[i1] - bottom[i0]) * tx;
                    *v += amplitude * (a + (b - a) * ty);
                }
            }
            amplitude *= 0.5;
            if nodes == TILE_SIZE {
                break;
            }
        }
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64;
        let inv_sd = 1.0 / var.sqrt().max(1e-12);
        Self {
            values: values.iter().map(|v| ((v - mean) * inv_sd) as f32).collect(),
        }
    }

    /// The texture at a real position, bilinear between pixels: for lookups through a scaled
    /// or stretched coordinate, where [`Tile::at`] would show steps.
    pub(super) fn sample(&self, x: f64, y: f64) -> f64 {
        let (x0, y0) = (x.floor(), y.floor());
        let (tx, ty) = (x - x0, y - y0);
        let (ix, iy) = (x0 as i64, y0 as i64);
        let at = |i: i64, j: i64| f64::from(self.at(i, j));
        let top = at(ix, iy) + (at(ix + 1, iy) - at(ix, iy)) * tx;
        let bottom = at(ix, iy + 1) + (at(ix + 1, iy + 1) - at(ix, iy + 1)) * tx;
        top + (bottom - top) * ty
    }

    #[inline]
    pub(super) fn at(&self, x: i64, y: i64) -> f32 {
        // Two's complement wrap: negative coordinates repeat the tile too.
        self.values[(y as usize & TILE_MASK) * TILE_SIZE + (x as usize & TILE_MASK)]
    }
}
