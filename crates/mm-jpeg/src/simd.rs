//! The colour conversion compiled a second time for AVX2, chosen at run time.
//!
//! The one exception in micromanip to `unsafe_code = "deny"`: calling a function compiled with
//! `#[target_feature(enable = "avx2")]` is `unsafe` (it would be undefined behaviour on a CPU
//! without AVX2), so the call sits behind `is_x86_feature_detected!("avx2")`. The function's
//! body is the same safe code as the baseline path ([`planes::rgb_strip`], inlined), so the
//! two give the same bytes; a test in `lib.rs` checks that they do.
//!
//! Why: the baseline x86-64 target has SSE2 but not SSSE3's byte shuffle, so splitting RGB
//! into R, G and B rows stays a byte-at-a-time loop there; with AVX2 the compiler turns it
//! into shuffles. Measured on the 2-core EPYC (Zen 1) VM, a 1280x1024 RGB frame at q80
//! 4:2:0: `docs/benchmarks.md`, "Web UI" (the encode with and without AVX2). Only the colour
//! conversion gained: the block transform compiled for AVX2 was no faster on this CPU, whose
//! 256-bit instructions run as two 128-bit halves.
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
