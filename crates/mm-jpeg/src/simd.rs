//! The two places where the encoder uses `unsafe` (micromanip's one exception to
//! `unsafe_code = "deny"`), each for a measured gain and each checked by a test against the
//! safe code it replaces:
//!
//! - [`rgb_strip`]: the colour conversion compiled a second time for AVX2, chosen at run
//!   time. Calling a `#[target_feature(enable = "avx2")]` function is `unsafe` (undefined
//!   behaviour on a CPU without AVX2), so the call sits behind
//!   `is_x86_feature_detected!("avx2")`. Its body is the same safe code as the baseline path
//!   ([`planes::rgb_strip`], inlined): the baseline x86-64 target has no byte shuffle (SSSE3),
//!   so splitting RGB into R, G and B rows stays a byte-at-a-time loop there, while with AVX2
//!   the compiler turns it into shuffles. Only the colour conversion gained: the whole
//!   encoder compiled for AVX2 was slower on this Zen 1 CPU, whose 256-bit instructions run
//!   as two 128-bit halves.
//! - [`gather_row`]: the 8x8 transposition of a batch row with SSE2 unpack instructions
//!   (SSE2 is part of x86-64, so no detection), 76 instructions where the compiler made 256
//!   from the plain loop, which it could not vectorise.
//!
//! The figures (2-core EPYC VM, 1280x1024 frames at q80): `docs/benchmarks.md`, "Web UI".
#![allow(unsafe_code)]

use crate::planes::{self, Plane, RgbRows, Rows};

/// Whether this CPU runs AVX2 code.
pub fn avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// [`planes::rgb_strip`], compiled for AVX2 when `avx2` is true, which the caller may set only
/// from [`avx2_available`].
pub fn rgb_strip(
    avx2: bool,
    rows: &Rows<'_, u8>,
    y0: usize,
    subsampled: bool,
    scratch: &mut RgbRows,
    planes: [&mut Plane; 3],
) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: `avx2` is true only when `avx2_available()` found AVX2 on this CPU (the
        // encoder sets it once, from there), which is the one requirement of a
        // `#[target_feature(enable = "avx2")]` function.
        unsafe { rgb_strip_avx2(rows, y0, subsampled, scratch, planes) };
        return;
    }
    let _ = avx2;
    planes::rgb_strip(rows, y0, subsampled, scratch, planes);
}

/// # Safety
/// The CPU must support AVX2 ([`avx2_available`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rgb_strip_avx2(
    rows: &Rows<'_, u8>,
    y0: usize,
    subsampled: bool,
    scratch: &mut RgbRows,
    planes: [&mut Plane; 3],
) {
    planes::rgb_strip(rows, y0, subsampled, scratch, planes);
}

/// Row `row` of a batch (`[column][lane]`) from that row's 64 samples (eight blocks of eight
/// columns), as floats: the scalar definition, and the oracle of the SSE2 version's test.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
pub fn gather_row_scalar(samples: &[u8; 64], out: &mut [[f32; 8]; 8]) {
    for (lane, block_samples) in samples.chunks_exact(8).enumerate() {
        for (column, &sample) in block_samples.iter().enumerate() {
            out[column][lane] = f32::from(sample);
        }
    }
}

/// [`gather_row_scalar`] with SSE2: the eight blocks' rows (8 bytes each) interleaved by 8,
/// 16 and 32 bits, which leaves two columns (eight lanes each) in each register, then widened
/// to 32 bits and converted.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub fn gather_row(samples: &[u8; 64], out: &mut [[f32; 8]; 8]) {
    use std::arch::x86_64::{
        __m128i, _mm_cvtepi32_ps, _mm_loadl_epi64, _mm_setzero_si128, _mm_storeu_ps, _mm_unpackhi_epi16,
        _mm_unpackhi_epi32, _mm_unpackhi_epi8, _mm_unpacklo_epi16, _mm_unpacklo_epi32, _mm_unpacklo_epi8,
    };
    // SAFETY: SSE2 is part of the x86-64 baseline, so every intrinsic here is available. The
    // eight loads read bytes 8l..8l + 8 (l < 8) of the 64-byte array `samples`; the sixteen
    // stores write floats 0..4 and 4..8 of the 8-float arrays `out[c]` (c < 8). All unaligned
    // (`loadl`, `storeu`), so no alignment is assumed.
    unsafe {
        let base = samples.as_ptr();
        let rows: [__m128i; 8] = std::array::from_fn(|lane| _mm_loadl_epi64(base.add(8 * lane).cast()));
        let bytes = [
            _mm_unpacklo_epi8(rows[0], rows[1]),
            _mm_unpacklo_epi8(rows[2], rows[3]),
            _mm_unpacklo_epi8(rows[4], rows[5]),
            _mm_unpacklo_epi8(rows[6], rows[7]),
        ];
        // Columns 0..=3 (4..=7 for `high`) of lanes 0..=3 (`[0]`) and 4..=7 (`[1]`).
        let low = [
            _mm_unpacklo_epi16(bytes[0], bytes[1]),
            _mm_unpacklo_epi16(bytes[2], bytes[3]),
        ];
        let high = [
            _mm_unpackhi_epi16(bytes[0], bytes[1]),
            _mm_unpackhi_epi16(bytes[2], bytes[3]),
        ];
        let column_pairs = [
            _mm_unpacklo_epi32(low[0], low[1]),
            _mm_unpackhi_epi32(low[0], low[1]),
            _mm_unpacklo_epi32(high[0], high[1]),
            _mm_unpackhi_epi32(high[0], high[1]),
        ];
        let zero = _mm_setzero_si128();
        for (pair, &two_columns) in column_pairs.iter().enumerate() {
            let halves = [
                _mm_unpacklo_epi8(two_columns, zero),
                _mm_unpackhi_epi8(two_columns, zero),
            ];
            for (half, column) in halves.into_iter().enumerate() {
                let out = out[2 * pair + half].as_mut_ptr();
                _mm_storeu_ps(out, _mm_cvtepi32_ps(_mm_unpacklo_epi16(column, zero)));
                _mm_storeu_ps(out.add(4), _mm_cvtepi32_ps(_mm_unpackhi_epi16(column, zero)));
            }
        }
    }
}

/// Elsewhere, the scalar loop.
#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
pub fn gather_row(samples: &[u8; 64], out: &mut [[f32; 8]; 8]) {
    gather_row_scalar(samples, out);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sse2_gather_is_the_scalar_transposition() {
        let mut seed = 12345u64;
        for _ in 0..200 {
            let samples: [u8; 64] = std::array::from_fn(|_| {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (seed >> 56) as u8
            });
            let (mut fast, mut scalar) = ([[-1.0; 8]; 8], [[-2.0; 8]; 8]);
            gather_row(&samples, &mut fast);
            gather_row_scalar(&samples, &mut scalar);
            assert_eq!(fast, scalar);
        }
        // Every position lands where the definition says: sample 8·lane + column.
        let samples: [u8; 64] = std::array::from_fn(|i| i as u8);
        let mut out = [[0.0; 8]; 8];
        gather_row(&samples, &mut out);
        for (column, lanes) in out.iter().enumerate() {
            for (lane, &v) in lanes.iter().enumerate() {
                assert_eq!(v, (8 * lane + column) as f32);
            }
        }
    }
}
