//! Exact scores from integer sums: the score formulas and the direct sums they take.

use mm_core::ImageView;

use super::template::{TemplateLevel, TemplateStats};
use super::Method;

/// Samples summed in `u32` before moving to `u64`: 16384 · 255² < 2³².
const ROW_CHUNK: usize = 16_384;

/// Lanes of the direct dot-product kernel: eight 16-bit products fill one SSE2 register.
const LANES: usize = 8;

/// Products an `i32` lane holds without overflow: ⌊(2³¹ − 1) / 255²⌋.
const LANE_PRODUCTS: usize = i32::MAX as usize / (255 * 255);

/// OpenCV's flatness guard for a window: `Σ (I − Ī)²/n ≤ min(0.5, 10·FLT_EPSILON·Σ I²)`.
const FLAT_ABSOLUTE: f64 = 0.5;
/// See [`FLAT_ABSOLUTE`].
const FLAT_RELATIVE: f64 = 10.0 * f32::EPSILON as f64;

/// `TM_CCOEFF_NORMED` from exact sums (DFTS eq. 4): `(n·C − A·S) / √((n·B − A²)(n·Q − S²))`,
/// 0 for a flat window, clamped to `[−1, 1]`. Branch-free so the map loop vectorises; the scalar
/// and vector forms round identically.
#[inline(always)]
fn ccoeff_normed(t: &TemplateStats, s: f64, q: f64, c: f64) -> f64 {
    let spread = t.count * q - s * s;
    let numerator = t.count * c - t.sum * s;
    let flat = spread <= t.count * FLAT_ABSOLUTE.min(FLAT_RELATIVE * q);
    let ratio = (numerator / (spread * t.spread).sqrt()).clamp(-1.0, 1.0);
    if flat {
        0.0
    } else {
        ratio
    }
}

/// `TM_SQDIFF_NORMED` from exact sums (injection paper eq. 1): `(Q − 2C + B) / √(Q·B)`, 1 where
/// that reaches 1 or the window is black.
#[inline(always)]
fn sqdiff_normed(t: &TemplateStats, q: f64, c: f64) -> f64 {
    let numerator = (q - 2.0 * c + t.sum_sq).max(0.0);
    let denominator = (q * t.sum_sq).sqrt();
    let ratio = numerator / denominator;
    if numerator < denominator {
        ratio
    } else {
        1.0
    }
}

#[inline(always)]
pub(super) fn score_from_sums(method: Method, t: &TemplateStats, s: f64, q: f64, c: f64) -> f64 {
    match method {
        Method::CcoeffNormed => ccoeff_normed(t, s, q, c),
        Method::SqdiffNormed => sqdiff_normed(t, q, c),
    }
}

/// Scores one row of positions from its window sums and correlations.
pub(super) fn score_row(
    method: Method,
    t: &TemplateStats,
    sums: &[f64],
    sums_sq: &[f64],
    corr: &[f64],
    out: &mut [f32],
) {
    let rows = out.iter_mut().zip(sums).zip(sums_sq).zip(corr);
    match method {
        Method::CcoeffNormed => {
            for (((o, &s), &q), &c) in rows {
                *o = ccoeff_normed(t, s, q, c) as f32;
            }
        }
        Method::SqdiffNormed => {
            for (((o, _), &q), &c) in rows {
                *o = sqdiff_normed(t, q, c) as f32;
            }
        }
    }
}

/// `(Σ I, Σ I², Σ T·I)` of the window of `image` with top-left `(x, y)`, summed directly in
/// exact integers (`u32` per run of [`ROW_CHUNK`] samples, then `u64`).
pub(super) fn window_correlation(
    image: &ImageView<'_, u8>,
    tpl: &TemplateLevel,
    x: u32,
    y: u32,
) -> (f64, f64, f64) {
    let tw = tpl.width as usize;
    let x = x as usize;
    let (mut s, mut q, mut c) = (0u64, 0u64, 0u64);
    for (dy, t_row) in tpl.pixels.chunks_exact(tw).enumerate() {
        let i_row = &image.row(y + dy as u32)[x..x + tw];
        for (t_chunk, i_chunk) in t_row.chunks(ROW_CHUNK).zip(i_row.chunks(ROW_CHUNK)) {
            let (mut cs, mut cq, mut cc) = (0u32, 0u32, 0u32);
            for (&a, &b) in t_chunk.iter().zip(i_chunk) {
                let (a, b) = (u32::from(a), u32::from(b));
                cs += b;
                cq += b * b;
                cc += a * b;
            }
            s += u64::from(cs);
            q += u64::from(cq);
            c += u64::from(cc);
        }
    }
    (s as f64, q as f64, c as f64)
}

/// Exact score of the template level at top-left `(x, y)` of `image` (which must fit).
pub(super) fn exact_score(
    method: Method,
    image: &ImageView<'_, u8>,
    tpl: &TemplateLevel,
    x: u32,
    y: u32,
) -> f64 {
    let (s, q, c) = window_correlation(image, tpl, x, y);
    score_from_sums(method, &tpl.stats, s, q, c)
}

/// Adds eight-lane products of a template row and an image row (`i16 × u8`, lengths multiples
/// of [`LANES`]). Written so the compiler emits `pmaddwd` (eight 16-bit products, summed in
/// pairs, per instruction) on baseline x86-64: twice as fast as a loop that also sums `I` and
/// `I²`, which is why [`score_block`] takes those from column sums instead.
///
/// [`score_block`]: super::search::score_block
#[inline]
fn dot_lanes(t: &[i16], i: &[u8], lanes: &mut [i32; LANES]) {
    for (a, b) in t.chunks_exact(LANES).zip(i.chunks_exact(LANES)) {
        for k in 0..LANES {
            lanes[k] += i32::from(a[k]) * i32::from(i16::from(b[k]));
        }
    }
}

/// `Σ T·I` of the window of `image` with top-left `(x, y)`, exact.
pub(super) fn window_dot(image: &ImageView<'_, u8>, tpl: &TemplateLevel, x: u32, y: u32) -> u64 {
    let tw = tpl.width as usize;
    let th = tpl.height as usize;
    let x = x as usize;
    let main = tw - tw % LANES;
    // Rows whose products a lane can take before it is drained into the total.
    let rows_per_drain = (LANE_PRODUCTS / (main / LANES).max(1)).max(1);
    let mut total = 0u64;
    let mut first = 0;
    while first < th {
        let last = th.min(first + rows_per_drain);
        let mut lanes = [0i32; LANES];
        for r in first..last {
            let i_row = &image.row(y + r as u32)[x..x + main];
            dot_lanes(&tpl.wide[r * tw..r * tw + main], i_row, &mut lanes);
        }
        // Sums of products of non-negative samples.
        total += lanes.iter().map(|&v| i64::from(v)).sum::<i64>() as u64;
        first = last;
    }
    if main < tw {
        for r in 0..th {
            let i_row = &image.row(y + r as u32)[x + main..x + tw];
            for (&a, &b) in tpl.pixels[r * tw + main..(r + 1) * tw].iter().zip(i_row) {
                total += u64::from(a) * u64::from(b);
            }
        }
    }
    total
}
