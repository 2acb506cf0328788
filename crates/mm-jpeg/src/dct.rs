//! The forward DCT and quantisation of eight blocks at once.
//!
//! A [`Batch`] holds eight blocks side by side: `batch[p][lane]` is sample (or coefficient)
//! `p` (natural order, `row * 8 + column`) of block `lane`. Every step is then the same
//! arithmetic on eight lanes, which the compiler turns into SIMD instructions of the baseline
//! target (two SSE2 registers a lane vector) with no transposes and no `unsafe`.
//!
//! The transform is the scaled 1-D DCT of Arai, Agui and Nakajima (1988), applied to the rows
//! and then the columns: 5 multiplications and 29 additions per 8 points, with outputs scaled by
//! known per-frequency factors. Those factors, the 2-D DCT's normalisation (T.81 A.3.3) and the
//! quantisation step (A.3.4) fold into one multiplier per coefficient ([`Quantiser`]).

use crate::tables::{BLOCK_LEN, ZIGZAG};

/// Blocks transformed together.
pub const LANES: usize = 8;

/// One value of each of the eight blocks.
pub type Lanes = [f32; LANES];

/// Eight blocks, `[row][column][lane]`.
pub type Batch = [[Lanes; 8]; 8];

/// Eight quantised blocks, `[k][lane]`, `k` in zigzag order.
pub type QuantBatch = [[i16; LANES]; BLOCK_LEN];

/// Which coefficients of a [`QuantBatch`] are nonzero, 1 or 0 in the same layout.
pub type NonzeroBatch = [[u8; LANES]; BLOCK_LEN];

/// cos(4π/16) = 1/√2.
const C4: f32 = std::f32::consts::FRAC_1_SQRT_2;
/// cos(6π/16).
const C6: f32 = 0.382_683_43;
/// cos(2π/16) − cos(6π/16).
const C2_MINUS_C6: f32 = 0.541_196_1;
/// cos(2π/16) + cos(6π/16).
const C2_PLUS_C6: f32 = 1.306_563;

/// The AAN 8-point DCT along `x[0..8]`, for each of `N` independent positions `i`
/// (`x[n][i]` is sample `n` of transform `i`). Output `k` is `2√2 · aan_divisor(k) · F(k)`,
/// where `F(k) = ½ C(k) Σ_n x[n] cos((2n+1)kπ/16)` is the 1-D DCT normalised as in T.81
/// A.3.3 (`C(0) = 1/√2`, else 1): the plain sum for `k = 0`.
///
/// Even part: the 4-point DCT of the sums `x[n] + x[7−n]`; odd part: the rotation network on
/// the differences, sharing the product `(d34 + d25 − d16 − d07)·cos(6π/16)` between two
/// rotations (AAN's flow graph). The loop over `i` runs over contiguous memory in each of the
/// eight arrays, so it vectorises.
#[inline(always)]
fn aan_1d<const N: usize>(x: [&mut [f32; N]; 8]) {
    let [x0, x1, x2, x3, x4, x5, x6, x7] = x;
    for i in 0..N {
        let s07 = x0[i] + x7[i];
        let d07 = x0[i] - x7[i];
        let s16 = x1[i] + x6[i];
        let d16 = x1[i] - x6[i];
        let s25 = x2[i] + x5[i];
        let d25 = x2[i] - x5[i];
        let s34 = x3[i] + x4[i];
        let d34 = x3[i] - x4[i];

        // Even part.
        let e0 = s07 + s34;
        let e3 = s07 - s34;
        let e1 = s16 + s25;
        let e2 = s16 - s25;
        let rotated = (e2 + e3) * C4;
        x0[i] = e0 + e1;
        x4[i] = e0 - e1;
        x2[i] = e3 + rotated;
        x6[i] = e3 - rotated;

        // Odd part.
        let o4 = d34 + d25;
        let o5 = d25 + d16;
        let o6 = d16 + d07;
        let shared = (o4 - o6) * C6;
        let r4 = o4 * C2_MINUS_C6 + shared;
        let r6 = o6 * C2_PLUS_C6 + shared;
        let r5 = o5 * C4;
        let upper = d07 + r5;
        let lower = d07 - r5;
        x5[i] = lower + r4;
        x3[i] = lower - r4;
        x1[i] = upper + r6;
        x7[i] = upper - r6;
    }
}

/// The per-frequency factor of [`aan_1d`]'s outputs beyond the DCT's own normalisation:
/// 1 for `k = 0`, `√2 cos(kπ/16)` otherwise (what the quantiser divides by).
fn aan_divisor(k: usize) -> f64 {
    if k == 0 {
        1.0
    } else {
        std::f64::consts::SQRT_2 * (k as f64 * std::f64::consts::PI / 16.0).cos()
    }
}

/// In-place 2-D DCT of the eight blocks of `batch`: rows, then columns. Output `(v, u)`
/// (vertical frequency `v`, horizontal `u`) is `8 · aan_divisor(v) · aan_divisor(u) · F(v, u)`
/// with `F` as in T.81 A.3.3.
///
/// The row pass combines a row's eight columns, each a vector of eight lanes; the column pass
/// combines the eight rows, each a vector of 64 (columns × lanes).
#[inline(never)]
pub fn forward_dct(batch: &mut Batch) {
    for row in batch.iter_mut() {
        aan_1d(row.each_mut());
    }
    let rows = batch.each_mut().map(|row| {
        let Ok(flat) = <&mut [f32; 64]>::try_from(row.as_flattened_mut()) else {
            unreachable!("8 x 8 lanes are 64 floats")
        };
        flat
    });
    aan_1d(rows);
}

/// Added to a float of magnitude below 2^22, this constant (1.5 · 2^23) leaves the value
/// rounded to the nearest integer (ties to even) in the low mantissa bits: rounding without a
/// call and without SSE4.1's `roundps`, in a form that vectorises.
const ROUNDING_BIAS: f32 = 12_582_912.0;
/// The bit pattern of [`ROUNDING_BIAS`], subtracted to leave the integer.
const ROUNDING_BIAS_BITS: i32 = 0x4B40_0000;

/// One multiplier per coefficient, in zigzag order, that turns the scaled DCT output into
/// quantised values: `1 / (8 · aan_divisor(v) · aan_divisor(u) · Q(v, u))`.
#[derive(Debug, Clone)]
pub struct Quantiser {
    multipliers: [f32; BLOCK_LEN],
}

impl Quantiser {
    /// The quantiser of the table `quant` (natural order).
    pub fn new(quant: &[u16; BLOCK_LEN]) -> Self {
        let multipliers = std::array::from_fn(|k| {
            let p = usize::from(ZIGZAG[k]);
            let (v, u) = (p / 8, p % 8);
            (1.0 / (8.0 * aan_divisor(v) * aan_divisor(u) * f64::from(quant[p]))) as f32
        });
        Self { multipliers }
    }

    /// Quantises the transformed `batch` (T.81 A.3.4: round to nearest) into `out` in zigzag
    /// order, and marks in `nonzero` (1 or 0, same layout) which coefficients are not zero.
    ///
    /// The level shift (T.81 A.3.1) happens here: the samples went in as 0..=255, not
    /// −128..=127, and a constant 128 adds `64 · 128` to the scaled DC only. It is removed
    /// before the multiplication: folded into [`ROUNDING_BIAS`] (whose float spacing is 1) it
    /// would lose its fraction.
    #[inline(never)]
    pub fn quantise(&self, batch: &Batch, out: &mut QuantBatch, nonzero: &mut NonzeroBatch) {
        for (k, (quantised, marks)) in out.iter_mut().zip(nonzero.iter_mut()).enumerate() {
            let p = usize::from(ZIGZAG[k]);
            let coefficients = &batch[p / 8][p % 8];
            let multiplier = self.multipliers[k];
            let shift = if k == 0 { LEVEL_SHIFT_DC } else { 0.0 };
            for lane in 0..LANES {
                let biased = (coefficients[lane] - shift) * multiplier + ROUNDING_BIAS;
                quantised[lane] = (biased.to_bits() as i32 - ROUNDING_BIAS_BITS) as i16;
            }
            for lane in 0..LANES {
                marks[lane] = u8::from(quantised[lane] != 0);
            }
        }
    }
}

/// What the level shift of 128 (T.81 A.3.1) contributes to the scaled DC output: 64 samples,
/// each counted once by the two passes.
const LEVEL_SHIFT_DC: f32 = 64.0 * 128.0;

#[cfg(test)]
mod tests {
    use super::*;

    /// T.81 A.3.3 evaluated directly: `F(v,u) = ¼ C(u) C(v) Σ_y Σ_x s(y,x) cos((2x+1)uπ/16)
    /// cos((2y+1)vπ/16)`.
    fn reference_dct(samples: &[f64; 64]) -> [f64; 64] {
        let c = |k: usize| {
            if k == 0 {
                std::f64::consts::FRAC_1_SQRT_2
            } else {
                1.0
            }
        };
        std::array::from_fn(|p| {
            let (v, u) = (p / 8, p % 8);
            let mut sum = 0.0;
            for y in 0..8 {
                for x in 0..8 {
                    sum += samples[y * 8 + x]
                        * ((2 * x + 1) as f64 * u as f64 * std::f64::consts::PI / 16.0).cos()
                        * ((2 * y + 1) as f64 * v as f64 * std::f64::consts::PI / 16.0).cos();
                }
            }
            0.25 * c(u) * c(v) * sum
        })
    }

    fn pseudo_random(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 33) % 256) as f64
    }

    #[test]
    fn the_scaled_dct_matches_the_definition_in_every_lane() {
        let mut seed = 1;
        let blocks: Vec<[f64; 64]> = (0..LANES)
            .map(|_| std::array::from_fn(|_| pseudo_random(&mut seed) - 128.0))
            .collect();
        let mut batch: Batch = std::array::from_fn(|r| {
            std::array::from_fn(|c| std::array::from_fn(|lane| blocks[lane][r * 8 + c] as f32))
        });
        forward_dct(&mut batch);
        for (lane, block) in blocks.iter().enumerate() {
            let expected = reference_dct(block);
            for (p, want) in expected.iter().enumerate() {
                let (v, u) = (p / 8, p % 8);
                let got = f64::from(batch[v][u][lane]) / (8.0 * aan_divisor(v) * aan_divisor(u));
                assert!(
                    (got - want).abs() < 2e-3,
                    "lane {lane} coefficient ({v},{u}): {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn quantisation_rounds_to_nearest_and_removes_the_level_shift() {
        let mut seed = 9;
        let quant: [u16; 64] = std::array::from_fn(|p| 1 + (p as u16 * 7) % 40);
        let quantiser = Quantiser::new(&quant);
        let blocks: Vec<[f64; 64]> = (0..LANES)
            .map(|_| std::array::from_fn(|_| pseudo_random(&mut seed)))
            .collect();
        let mut batch: Batch = std::array::from_fn(|r| {
            std::array::from_fn(|c| std::array::from_fn(|lane| blocks[lane][r * 8 + c] as f32))
        });
        forward_dct(&mut batch);
        let mut out = [[0i16; LANES]; 64];
        let mut nonzero = [[0u8; LANES]; 64];
        quantiser.quantise(&batch, &mut out, &mut nonzero);
        for (lane, block) in blocks.iter().enumerate() {
            let shifted = block.map(|s| s - 128.0);
            let expected = reference_dct(&shifted);
            for k in 0..64 {
                let p = usize::from(ZIGZAG[k]);
                let exact = expected[p] / f64::from(quant[p]);
                // Rounding of the float transform can flip only values within a hair of .5.
                if (exact.fract().abs() - 0.5).abs() > 1e-3 {
                    assert_eq!(
                        f64::from(out[k][lane]),
                        exact.round(),
                        "lane {lane} p {p}: {exact}"
                    );
                }
                assert_eq!(nonzero[k][lane], u8::from(out[k][lane] != 0));
            }
        }
    }

    #[test]
    fn a_flat_block_has_only_a_dc_term() {
        let mut batch: Batch = [[[200.0; LANES]; 8]; 8];
        forward_dct(&mut batch);
        let mut out = [[0i16; LANES]; 64];
        Quantiser::new(&[1; 64]).quantise(&batch, &mut out, &mut [[0; LANES]; 64]);
        // F(0,0) of a flat 72 (200 − 128) is 8 · 72.
        assert_eq!(out[0], [576; LANES]);
        assert!(out[1..].iter().all(|lanes| lanes == &[0; LANES]));
    }
}
