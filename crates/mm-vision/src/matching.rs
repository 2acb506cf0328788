//! Template matching: zero-mean normalised cross-correlation and normalised SSD, exactly as
//! OpenCV's `TM_CCOEFF_NORMED` and `TM_SQDIFF_NORMED` define them, fast enough for the per-frame
//! loop.
//!
//! # Scores
//! For a `w × h` template `T` with `n = w·h` pixels and the window `I` of the image whose
//! top-left pixel is `(u, v)`:
//!
//! - [`Method::CcoeffNormed`], DFTS paper eq. 4 (zero-mean NCC):
//!   `R(u, v) = Σ (T − T̄)(I − Ī) / √(Σ (T − T̄)² · Σ (I − Ī)²)`, in `[−1, 1]`, 1 is a perfect match.
//! - [`Method::SqdiffNormed`], injection paper eq. 1 (normalised SSD):
//!   `R(u, v) = Σ (T − I)² / √(Σ T² · Σ I²)`, 0 is a perfect match.
//!
//! Both are evaluated from exact integer sums, `A = Σ T`, `B = Σ T²`, `S = Σ I`, `Q = Σ I²` and
//! `C = Σ T·I`, as `(n·C − A·S) / √((n·B − A²)(n·Q − S²))` and `(Q − 2C + B) / √(Q·B)`. `C` comes
//! either from a direct sum or from an `f64` FFT correlation rounded to the nearest integer (the
//! FFT's error grows like `ε·log N·‖I‖·‖T‖`, orders of magnitude below 0.5 for 8-bit images up to
//! [`MAX_TEMPLATE_PIXELS`], so the rounding recovers the integer exactly). The two routes give
//! bit-identical scores (tested), which differ from the true values only by the final `f64`
//! square root and division.
//!
//! # OpenCV's conventions, kept
//! From `common_matchTemplate` in OpenCV's `templmatch.cpp`:
//! - A flat image window (`Σ (I − Ī)²/n ≤ min(0.5, 10·FLT_EPSILON·Σ I²)`; for 8-bit data with
//!   `n ≥ 3` that is exactly "all samples equal") scores 0 with `TM_CCOEFF_NORMED`.
//! - An all-black window (`Σ I² = 0`) scores 1 with `TM_SQDIFF_NORMED`, and the score is capped at
//!   1 (OpenCV returns 1 wherever the ratio reaches 1).
//! - `TM_CCOEFF_NORMED` is clamped to `[−1, 1]`.
//!
//! One convention is *not* kept: OpenCV fills the whole map with 1 when the template is constant
//! (zero variance), which would report a perfect match at the top-left corner. Here
//! [`Method::CcoeffNormed`] with a constant template is [`VisionError::ConstantTemplate`].
//!
//! # Positions
//! A score map entry `(i, j)` is the template placed with its top-left pixel at
//! `origin + (i, j)` in the frame. A [`Match`] gives that integer corner ([`Match::top_left`])
//! and the sub-pixel position of the template's *centre*
//! ([`Match::position`]): `top_left + ((w − 1)/2, (h − 1)/2) + δ`, in the image frame of
//! [`mm_core::Px`] (x right, y down, origin at the centre of the top-left pixel). `δ` is the
//! sub-pixel offset of the peak, from a quadratic fit to the 3×3 scores around it: one Newton
//! step `δ = −H⁻¹ g` with the gradient `g` and Hessian `H` taken by central differences
//! (`∂xx = f(1,0) − 2f(0,0) + f(−1,0)`, `∂xy = (f(1,1) − f(1,−1) − f(−1,1) + f(−1,−1))/4`),
//! falling back to separate 1-D parabolas through the peak's row and column when `H` is not
//! definite, and clamped to ±0.5 px per axis (the integer peak is a local optimum, so the true
//! one is within half a pixel). Along an axis where the peak lies on the map's edge, `δ` is 0.
//!
//! # Speed
//! [`Matcher`] owns every buffer and FFT plan and reuses them, so repeated calls with same-size
//! inputs do not allocate. Full score maps ([`Matcher::score_map_full`],
//! [`Matcher::score_map_window`]) use an `f64` FFT cross-correlation with the template's spectrum
//! computed once per template and size, normalised with sliding window sums. The best match
//! alone ([`Matcher::find_best_full`], [`Matcher::best_in_window`]) is found coarse to fine: an
//! exact score map on a 2×-box pyramid level where the template is still at least
//! [`MIN_COARSE_TEMPLATE_SIDE`] pixels (at most [`MAX_SEARCH_LEVEL`] levels down), its best
//! local maxima ([`SearchBreadth`]) carried down level by level by hill climbing on exact scores
//! of that level, and at full resolution a last look-around of ±2 px that steps over the small
//! secondary maxima noise leaves on a broad or ridge-like peak. Exact scores of a block of
//! neighbouring placements share their window sums (column sums over the block) and only sum
//! `Σ T·I` each. The result is a local optimum of the exact full-resolution map with its exact
//! score; on realistic images it is the global one (the tests and the benchmark's set-up compare
//! it with the argmax of the full map), but unlike [`Matcher::score_map_full`] it is not
//! guaranteed to be.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use mm_core::{ImageView, Point2, Px, Vector2};
use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use rustfft::{Fft, FftPlanner};

use crate::error::VisionError;
use crate::integral::{require_grey, SlidingWindowSums};
use crate::pyramid::{downsample_2x_into, Pyramid};

/// Largest template, in pixels (e.g. 2896×2896). Up to it, the FFT correlation's rounding error
/// stays orders of magnitude below 0.5 and every integer sum fits in 64 bits.
pub const MAX_TEMPLATE_PIXELS: u64 = 1 << 23;

/// Longest template side, in pixels: a row's products fit the direct kernel's `i32` lanes.
pub const MAX_TEMPLATE_SIDE: u32 = 1 << 16;

/// Smallest side, in pixels, of a template on a pyramid level used for the coarse search; below
/// it a template carries too little structure to rank candidates reliably.
pub const MIN_COARSE_TEMPLATE_SIDE: u32 = 16;

/// Deepest pyramid level the coarse-to-fine search starts from (8× smaller).
pub const MAX_SEARCH_LEVEL: usize = 3;

/// Most hill-climbing steps per candidate and level; a climb from a coarse peak moves one or
/// two pixels, so this only bounds pathological (e.g. plateau) cases.
const MAX_CLIMB_STEPS: usize = 16;

/// Radius of the final look-around of a climb at full resolution (see `climb`).
const POLISH_RADIUS: u32 = 2;

/// Side of the memo of exact scores around a climb's start: every position a climb of
/// [`MAX_CLIMB_STEPS`] steps of up to [`POLISH_RADIUS`] pixels can evaluate.
const MEMO_SIDE: usize = 2 * (POLISH_RADIUS as usize * (MAX_CLIMB_STEPS + 1)) + 1;

/// Rows handled together by the FFT's row/column transposes: 8 complex `f64` are two cache
/// lines, so each column is written in whole lines.
const TRANSPOSE_BLOCK: usize = 8;

/// Most FFT set-ups (plans, buffers and a template spectrum) a [`Matcher`] keeps; enough for the
/// full frame and a tracking window at full and coarse resolution.
const MAX_FFT_SLOTS: usize = 4;

/// Samples summed in `u32` before moving to `u64`: 16384 · 255² < 2³².
const ROW_CHUNK: usize = 16_384;

/// Lanes of the direct dot-product kernel: eight 16-bit products fill one SSE2 register.
const LANES: usize = 8;

/// Products an `i32` lane holds without overflow: ⌊(2³¹ − 1) / 255²⌋.
const LANE_PRODUCTS: usize = i32::MAX as usize / (255 * 255);

/// Largest block of placements scored together by the climb (a 5×5 look-around).
const MAX_BLOCK_SIDE: usize = 2 * POLISH_RADIUS as usize + 1;

/// Adding and subtracting 1.5·2⁵² rounds an `f64` below 2⁵¹ in magnitude to the nearest
/// integer, without the library call `f64::round` costs on baseline x86-64.
const ROUND_TO_INTEGER: f64 = 6_755_399_441_055_744.0;

/// OpenCV's flatness guard for a window: `Σ (I − Ī)²/n ≤ min(0.5, 10·FLT_EPSILON·Σ I²)`.
const FLAT_ABSOLUTE: f64 = 0.5;
/// See [`FLAT_ABSOLUTE`].
const FLAT_RELATIVE: f64 = 10.0 * f32::EPSILON as f64;

/// Largest sub-pixel correction, per axis.
const MAX_SUBPIXEL_SHIFT: f64 = 0.5;

/// Largest magnitude accepted for a window centre, in pixels: far beyond any sensor, and small
/// enough to convert to an integer exactly.
const MAX_WINDOW_COORDINATE: f64 = 1e12;

static NEXT_TEMPLATE_ID: AtomicU64 = AtomicU64::new(1);

/// Which score to compute (OpenCV's `cv::TemplateMatchModes` of the same names).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Method {
    /// `TM_CCOEFF_NORMED`: zero-mean normalised cross-correlation, DFTS paper eq. 4; higher is
    /// better, 1 is a perfect match.
    CcoeffNormed,
    /// `TM_SQDIFF_NORMED`: normalised sum of squared differences, injection paper eq. 1; lower
    /// is better, 0 is a perfect match.
    SqdiffNormed,
}

impl Method {
    /// True when score `a` is a better match than score `b` under this method.
    pub fn is_better(self, a: f64, b: f64) -> bool {
        match self {
            Method::CcoeffNormed => a > b,
            Method::SqdiffNormed => a < b,
        }
    }

    /// The score turned into "larger is better".
    #[inline]
    fn goodness(self, score: f32) -> f32 {
        match self {
            Method::CcoeffNormed => score,
            Method::SqdiffNormed => -score,
        }
    }

    #[inline]
    fn goodness_f64(self, score: f64) -> f64 {
        match self {
            Method::CcoeffNormed => score,
            Method::SqdiffNormed => -score,
        }
    }
}

/// Exact sums of one template level, as `f64` (integers, exact below 2⁵³).
#[derive(Clone, Copy, Debug, PartialEq)]
struct TemplateStats {
    /// `n`, the pixel count.
    count: f64,
    /// `A = Σ T`.
    sum: f64,
    /// `B = Σ T²`.
    sum_sq: f64,
    /// `n·B − A²` = n² × variance.
    spread: f64,
}

impl TemplateStats {
    fn of(pixels: &[u8]) -> Self {
        let (mut sum, mut sum_sq) = (0u64, 0u64);
        for &p in pixels {
            let v = u64::from(p);
            sum += v;
            sum_sq += v * v;
        }
        let n = pixels.len() as u64;
        let spread = u128::from(n) * u128::from(sum_sq) - u128::from(sum) * u128::from(sum);
        Self {
            count: n as f64,
            sum: sum as f64,
            sum_sq: sum_sq as f64,
            spread: spread as f64,
        }
    }
}

/// One pyramid level of a template: contiguous pixels and their sums.
#[derive(Clone, Debug)]
struct TemplateLevel {
    width: u32,
    height: u32,
    pixels: Vec<u8>,
    /// The same samples widened to `i16`, the operand width of [`window_dot`].
    wide: Vec<i16>,
    stats: TemplateStats,
}

impl TemplateLevel {
    fn new(width: u32, height: u32, pixels: Vec<u8>) -> Self {
        let stats = TemplateStats::of(&pixels);
        let wide = pixels.iter().map(|&p| i16::from(p)).collect();
        Self {
            width,
            height,
            pixels,
            wide,
            stats,
        }
    }

    fn view(&self) -> Result<ImageView<'_, u8>, VisionError> {
        Ok(ImageView::from_slice(&self.pixels, self.width, self.height, 1)?)
    }
}

/// A template prepared once for repeated matching: its pixels, exact sums and coarse pyramid
/// levels.
///
/// The sums `Σ T` and `Σ T²` are kept as exact integers rather than zero-mean samples: the
/// scores' numerator `n·Σ T·I − Σ T·Σ I` is then an exact integer too, whichever way `Σ T·I` is
/// computed. Cloning keeps its identity, so a [`Matcher`] reuses the FFT spectrum it cached for
/// the original.
///
/// ```
/// use mm_core::ImageView;
/// use mm_vision::matching::Template;
///
/// let pixels = [10u8, 20, 30, 40, 50, 60];
/// let template = Template::new(ImageView::from_slice(&pixels, 3, 2, 1).unwrap()).unwrap();
/// assert_eq!(template.mean(), 35.0);
/// assert_eq!(template.centre_offset().x, 1.0);
/// assert_eq!(template.centre_offset().y, 0.5);
/// ```
#[derive(Clone, Debug)]
pub struct Template {
    id: u64,
    levels: Vec<TemplateLevel>,
}

impl Template {
    /// Copies `view` (grey, possibly strided) and precomputes its sums and the coarse levels the
    /// coarse-to-fine search may use. Errors: a multi-channel view, an empty or over-large
    /// ([`MAX_TEMPLATE_PIXELS`]) template. A constant template is accepted here (normalised
    /// SSD can use it) but refused by [`Method::CcoeffNormed`].
    pub fn new(view: ImageView<'_, u8>) -> Result<Self, VisionError> {
        require_grey(&view)?;
        let (w, h) = (view.width(), view.height());
        if w == 0 || h == 0 {
            return Err(VisionError::EmptyTemplate);
        }
        let pixel_count = u64::from(w) * u64::from(h);
        if pixel_count > MAX_TEMPLATE_PIXELS {
            return Err(VisionError::InvalidParameter {
                name: "template pixels",
                value: pixel_count as f64,
                reason: "at most MAX_TEMPLATE_PIXELS (2^23)",
            });
        }
        if w > MAX_TEMPLATE_SIDE || h > MAX_TEMPLATE_SIDE {
            return Err(VisionError::InvalidParameter {
                name: "template side",
                value: f64::from(w.max(h)),
                reason: "at most MAX_TEMPLATE_SIDE (65536) pixels",
            });
        }
        let mut pixels = Vec::with_capacity(pixel_count as usize);
        for row in view.rows() {
            pixels.extend_from_slice(row);
        }
        let mut levels = vec![TemplateLevel::new(w, h, pixels)];
        while levels.len() <= MAX_SEARCH_LEVEL {
            let finer = &levels[levels.len() - 1];
            if finer.width / 2 < MIN_COARSE_TEMPLATE_SIDE || finer.height / 2 < MIN_COARSE_TEMPLATE_SIDE {
                break;
            }
            let mut coarse = Vec::new();
            let (cw, ch) = downsample_2x_into(finer.view()?, &mut coarse)?;
            levels.push(TemplateLevel::new(cw, ch, coarse));
        }
        Ok(Self {
            id: NEXT_TEMPLATE_ID.fetch_add(1, Ordering::Relaxed),
            levels,
        })
    }

    fn base(&self) -> &TemplateLevel {
        &self.levels[0]
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.base().width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.base().height
    }

    /// The template's own copy of its pixels, row-major, `width × height`.
    pub fn pixels(&self) -> &[u8] {
        &self.base().pixels
    }

    /// Mean sample value `T̄`.
    pub fn mean(&self) -> f64 {
        let s = self.base().stats;
        s.sum / s.count
    }

    /// Population variance `Σ (T − T̄)²/n`; exactly 0 for a constant template.
    pub fn variance(&self) -> f64 {
        let s = self.base().stats;
        s.spread / (s.count * s.count)
    }

    /// `Σ T`, exact.
    pub fn sum(&self) -> u64 {
        self.base().stats.sum as u64
    }

    /// `Σ T²`, exact.
    pub fn sum_of_squares(&self) -> u64 {
        self.base().stats.sum_sq as u64
    }

    /// From the top-left pixel to the template's centre: `((w − 1)/2, (h − 1)/2)`.
    pub fn centre_offset(&self) -> Vector2<Px> {
        Vector2::new(
            (f64::from(self.width()) - 1.0) / 2.0,
            (f64::from(self.height()) - 1.0) / 2.0,
        )
    }

    /// Coarse pyramid levels prepared for the coarse-to-fine search (0 for templates under
    /// `2 ×` [`MIN_COARSE_TEMPLATE_SIDE`] on a side).
    pub fn coarse_levels(&self) -> usize {
        self.levels.len() - 1
    }

    /// Refuses a constant template for the zero-mean NCC, whose denominator would be 0.
    fn check_method(&self, method: Method) -> Result<(), VisionError> {
        if method == Method::CcoeffNormed && self.base().stats.spread <= 0.0 {
            return Err(VisionError::ConstantTemplate {
                variance: self.variance(),
            });
        }
        Ok(())
    }
}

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
fn score_from_sums(method: Method, t: &TemplateStats, s: f64, q: f64, c: f64) -> f64 {
    match method {
        Method::CcoeffNormed => ccoeff_normed(t, s, q, c),
        Method::SqdiffNormed => sqdiff_normed(t, q, c),
    }
}

/// Scores one row of positions from its window sums and correlations.
fn score_row(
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
fn window_correlation(image: &ImageView<'_, u8>, tpl: &TemplateLevel, x: u32, y: u32) -> (f64, f64, f64) {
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
fn exact_score(method: Method, image: &ImageView<'_, u8>, tpl: &TemplateLevel, x: u32, y: u32) -> f64 {
    let (s, q, c) = window_correlation(image, tpl, x, y);
    score_from_sums(method, &tpl.stats, s, q, c)
}

/// Adds eight-lane products of a template row and an image row (`i16 × u8`, lengths multiples
/// of [`LANES`]). Written so the compiler emits `pmaddwd` (eight 16-bit products, summed in
/// pairs, per instruction) on baseline x86-64: twice as fast as a loop that also sums `I` and
/// `I²`, which is why [`score_block`] takes those from column sums instead.
#[inline]
fn dot_lanes(t: &[i16], i: &[u8], lanes: &mut [i32; LANES]) {
    for (a, b) in t.chunks_exact(LANES).zip(i.chunks_exact(LANES)) {
        for k in 0..LANES {
            lanes[k] += i32::from(a[k]) * i32::from(i16::from(b[k]));
        }
    }
}

/// `Σ T·I` of the window of `image` with top-left `(x, y)`, exact.
fn window_dot(image: &ImageView<'_, u8>, tpl: &TemplateLevel, x: u32, y: u32) -> u64 {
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

/// Column and row of a template's top-left corner in a frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct PixelOffset {
    /// Column.
    pub x: u32,
    /// Row.
    pub y: u32,
}

/// The best placement of a template.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// The template's centre at the best placement, refined to sub-pixel precision, in frame
    /// pixels: `top_left + ((w − 1)/2, (h − 1)/2) + δ` (see the module docs).
    pub position: Point2<Px>,
    /// Top-left corner of the template at the best integer placement.
    pub top_left: PixelOffset,
    /// The score at `top_left`: exact (`f64`) from the search functions, the map's `f32` value
    /// from [`ScoreMap::peak`].
    pub score: f64,
}

/// A map of scores, one per template placement, reused from call to call.
///
/// Entry `(i, j)` (column `i`, row `j`) is the template with its top-left pixel at
/// `origin + (i, j)` in the frame; for a full frame the origin is `(0, 0)` and the map is
/// `(W − w + 1) × (H − h + 1)`, as OpenCV's `matchTemplate` result.
#[derive(Clone, Debug)]
pub struct ScoreMap {
    method: Method,
    width: u32,
    height: u32,
    origin: PixelOffset,
    template_width: u32,
    template_height: u32,
    scores: Vec<f32>,
}

impl Default for ScoreMap {
    fn default() -> Self {
        Self::new()
    }
}

impl ScoreMap {
    /// An empty map; the matcher sizes it.
    pub fn new() -> Self {
        Self {
            method: Method::CcoeffNormed,
            width: 0,
            height: 0,
            origin: PixelOffset::default(),
            template_width: 0,
            template_height: 0,
            scores: Vec::new(),
        }
    }

    fn reset(&mut self, method: Method, width: u32, height: u32, origin: PixelOffset, template: (u32, u32)) {
        self.method = method;
        self.width = width;
        self.height = height;
        self.origin = origin;
        (self.template_width, self.template_height) = template;
        self.scores.resize(width as usize * height as usize, 0.0);
    }

    /// The method the scores were computed with.
    pub fn method(&self) -> Method {
        self.method
    }

    /// Number of column positions.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Number of row positions.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Frame position of the template's top-left corner for entry `(0, 0)`.
    pub fn origin(&self) -> PixelOffset {
        self.origin
    }

    /// All scores, row-major, `width × height`.
    pub fn scores(&self) -> &[f32] {
        &self.scores
    }

    /// Row `y` of scores, or `None` past the last row.
    pub fn row(&self, y: u32) -> Option<&[f32]> {
        let w = self.width as usize;
        (y < self.height).then(|| &self.scores[y as usize * w..(y as usize + 1) * w])
    }

    /// Score at column `x`, row `y` of the map, or `None` outside it.
    pub fn get(&self, x: u32, y: u32) -> Option<f32> {
        (x < self.width && y < self.height)
            .then(|| self.scores[y as usize * self.width as usize + x as usize])
    }

    fn rank(&self, x: u32, y: u32) -> Option<Rank> {
        self.get(x, y)
            .map(|s| Rank::new(self.method, s, x, y, self.width))
    }

    /// The best score (the first in row-major order among equals, as OpenCV's `minMaxLoc`) with
    /// its sub-pixel refined template centre; `None` for an empty map.
    pub fn peak(&self) -> Option<Match> {
        let (x, y) = self.argbest()?;
        let mut neighbourhood = [[None; 3]; 3];
        for (dy, row) in neighbourhood.iter_mut().enumerate() {
            for (dx, cell) in row.iter_mut().enumerate() {
                let (nx, ny) = ((x + dx as u32).checked_sub(1), (y + dy as u32).checked_sub(1));
                if let (Some(nx), Some(ny)) = (nx, ny) {
                    *cell = self.get(nx, ny).map(|s| self.method.goodness_f64(f64::from(s)));
                }
            }
        }
        let score = f64::from(self.get(x, y)?);
        Some(make_match(
            self.origin,
            x,
            y,
            score,
            &neighbourhood,
            (self.template_width, self.template_height),
        ))
    }

    /// Column and row of the best score.
    fn argbest(&self) -> Option<(u32, u32)> {
        let w = self.width as usize;
        if self.scores.is_empty() {
            return None;
        }
        let mut best_index = 0;
        let mut best = self.method.goodness(self.scores[0]);
        for (i, &s) in self.scores.iter().enumerate() {
            let g = self.method.goodness(s);
            // Strictly greater keeps the first of equal scores.
            if g > best {
                best = g;
                best_index = i;
            }
        }
        Some(((best_index % w) as u32, (best_index / w) as u32))
    }
}

/// A total order on placements, shared by map peaks and the coarse-to-fine search so that both
/// pick the same one: the `f32` score first (as stored in a map), then the earlier position in
/// row-major order.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Rank {
    goodness: f32,
    raster: u64,
}

impl Rank {
    fn new(method: Method, score: f32, x: u32, y: u32, map_width: u32) -> Self {
        Self {
            goodness: method.goodness(score),
            raster: u64::from(y) * u64::from(map_width) + u64::from(x),
        }
    }

    fn beats(&self, other: &Rank) -> bool {
        self.goodness > other.goodness || (self.goodness == other.goodness && self.raster < other.raster)
    }
}

fn make_match(
    origin: PixelOffset,
    x: u32,
    y: u32,
    score: f64,
    neighbourhood: &[[Option<f64>; 3]; 3],
    template: (u32, u32),
) -> Match {
    let (dx, dy) = subpixel_offset(neighbourhood);
    let top_left = PixelOffset {
        x: origin.x + x,
        y: origin.y + y,
    };
    let centre_x = f64::from(top_left.x) + (f64::from(template.0) - 1.0) / 2.0;
    let centre_y = f64::from(top_left.y) + (f64::from(template.1) - 1.0) / 2.0;
    Match {
        position: Point2::new(centre_x + dx, centre_y + dy),
        top_left,
        score,
    }
}

/// Sub-pixel offset of a peak from the 3×3 "larger is better" values around it
/// (`values[dy + 1][dx + 1]`, `None` outside the map); see the module docs.
fn subpixel_offset(values: &[[Option<f64>; 3]; 3]) -> (f64, f64) {
    let Some(centre) = values[1][1] else {
        return (0.0, 0.0);
    };
    // Central differences along one axis: (gradient, second derivative).
    let axis = |before: Option<f64>, after: Option<f64>| {
        before
            .zip(after)
            .map(|(b, a)| ((a - b) / 2.0, b - 2.0 * centre + a))
    };
    let x_axis = axis(values[1][0], values[1][2]);
    let y_axis = axis(values[0][1], values[2][1]);
    let parabola = |axis: Option<(f64, f64)>| match axis {
        Some((g, d2)) if d2 < 0.0 => -g / d2,
        _ => 0.0,
    };
    let mut offset = (parabola(x_axis), parabola(y_axis));
    if let (Some((gx, dxx)), Some((gy, dyy))) = (x_axis, y_axis) {
        let corners = [values[0][0], values[0][2], values[2][0], values[2][2]];
        if let [Some(tl), Some(tr), Some(bl), Some(br)] = corners {
            let dxy = (br - bl - tr + tl) / 4.0;
            let det = dxx * dyy - dxy * dxy;
            // A maximum needs a negative-definite Hessian.
            if dxx < 0.0 && det > 0.0 {
                offset = (-(dyy * gx - dxy * gy) / det, -(dxx * gy - dxy * gx) / det);
            }
        }
    }
    let clamp = |v: f64| {
        if v.is_finite() {
            v.clamp(-MAX_SUBPIXEL_SHIFT, MAX_SUBPIXEL_SHIFT)
        } else {
            0.0
        }
    };
    (clamp(offset.0), clamp(offset.1))
}

/// A rectangle of the frame to search: the template must lie inside it (and inside the frame).
/// It may extend past the frame's edges; it is clipped to the frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SearchWindow {
    /// Left column (may be negative).
    pub x: i64,
    /// Top row (may be negative).
    pub y: i64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

/// A search window clipped to the frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct ClippedWindow {
    x: u32,
    y: u32,
    width: u32,
    height: u32,
}

impl SearchWindow {
    /// The window with top-left pixel `(x, y)`.
    pub fn new(x: i64, y: i64, width: u32, height: u32) -> Self {
        Self { x, y, width, height }
    }

    /// The `width × height` window around `centre`: the pixel nearest `centre` is at column
    /// `width / 2`, row `height / 2` of the window (integer division), so a 128-pixel window
    /// spans `round(c) − 64 … round(c) + 63`. An error for a NaN, infinite or absurdly large
    /// centre.
    pub fn centred(centre: Point2<Px>, width: u32, height: u32) -> Result<Self, VisionError> {
        let corner = |value: f64, name: &'static str, size: u32| {
            if !value.is_finite() || value.abs() > MAX_WINDOW_COORDINATE {
                return Err(VisionError::InvalidParameter {
                    name,
                    value,
                    reason: "must be finite and within ±1e12 px",
                });
            }
            // Exact: |value| ≤ 1e12 < 2^53.
            Ok((value + 0.5).floor() as i64 - i64::from(size / 2))
        };
        Ok(Self {
            x: corner(centre.x, "search window centre x", width)?,
            y: corner(centre.y, "search window centre y", height)?,
            width,
            height,
        })
    }

    /// The part inside a `frame_width × frame_height` frame.
    fn clip(&self, frame_width: u32, frame_height: u32) -> Result<ClippedWindow, VisionError> {
        if self.width == 0 || self.height == 0 {
            return Err(VisionError::InvalidParameter {
                name: "search window size",
                value: f64::from(self.width.min(self.height)),
                reason: "must be at least 1x1",
            });
        }
        let x0 = self.x.max(0);
        let y0 = self.y.max(0);
        let x1 = self
            .x
            .saturating_add(i64::from(self.width))
            .min(i64::from(frame_width));
        let y1 = self
            .y
            .saturating_add(i64::from(self.height))
            .min(i64::from(frame_height));
        if x1 <= x0 || y1 <= y0 {
            return Err(VisionError::WindowOutsideFrame {
                x: self.x,
                y: self.y,
                width: self.width,
                height: self.height,
                frame_width,
                frame_height,
            });
        }
        // 0 ≤ x0 < x1 ≤ frame_width, so every value fits in u32.
        Ok(ClippedWindow {
            x: x0 as u32,
            y: y0 as u32,
            width: (x1 - x0) as u32,
            height: (y1 - y0) as u32,
        })
    }
}

/// How many candidates the coarse-to-fine search carries: the best `coarse` local maxima of the
/// coarse map, and the best `fine` after each finer level. Larger is more robust and slower.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SearchBreadth {
    /// Local maxima taken from the coarse score map.
    pub coarse: usize,
    /// Candidates kept after each finer level.
    pub fine: usize,
}

/// Breadth of [`Matcher::find_best_full`] by default: a whole frame has many look-alikes.
pub const FULL_FRAME_BREADTH: SearchBreadth = SearchBreadth { coarse: 16, fine: 4 };

/// Breadth of [`Matcher::best_in_window`] by default: a tracking window holds the target and
/// little else, and the per-frame budget is tight.
pub const WINDOW_BREADTH: SearchBreadth = SearchBreadth { coarse: 2, fine: 1 };

/// A search window clipped to the frame, as a view, with the FFT size that serves it.
struct WindowArea<'a> {
    view: ImageView<'a, u8>,
    origin: PixelOffset,
    fft_size: (usize, usize),
}

/// Which template spectrum an FFT slot holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct SpectrumKey {
    template_id: u64,
    level: usize,
    fft_width: usize,
    fft_height: usize,
}

/// Plans, buffers and one template's spectrum for correlating images of up to
/// `fft_width × fft_height` pixels.
///
/// The 2-D real FFT is a real FFT of each row followed by complex FFTs of the columns; the
/// spectrum is kept transposed (column-major) so that column FFTs run on contiguous memory,
/// and only two transposes (rows → columns, and back) are needed per correlation.
struct FftCorrelator {
    key: Option<SpectrumKey>,
    last_used: u64,
    fft_width: usize,
    fft_height: usize,
    spectrum_width: usize,
    row_forward: Arc<dyn RealToComplex<f64>>,
    row_inverse: Arc<dyn ComplexToReal<f64>>,
    column_forward: Arc<dyn Fft<f64>>,
    column_inverse: Arc<dyn Fft<f64>>,
    /// Conjugated template spectrum, scaled by 1/(fft_width·fft_height), column-major.
    template_spectrum: Vec<Complex<f64>>,
    /// The image spectrum being worked on, column-major.
    work: Vec<Complex<f64>>,
    row_real: Vec<f64>,
    rows_complex: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
}

impl std::fmt::Debug for FftCorrelator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FftCorrelator")
            .field("key", &self.key)
            .field("fft_width", &self.fft_width)
            .field("fft_height", &self.fft_height)
            .finish_non_exhaustive()
    }
}

impl FftCorrelator {
    fn new(
        real_planner: &mut RealFftPlanner<f64>,
        planner: &mut FftPlanner<f64>,
        fft_width: usize,
        fft_height: usize,
    ) -> Self {
        let row_forward = real_planner.plan_fft_forward(fft_width);
        let row_inverse = real_planner.plan_fft_inverse(fft_width);
        let column_forward = planner.plan_fft_forward(fft_height);
        let column_inverse = planner.plan_fft_inverse(fft_height);
        let spectrum_width = fft_width / 2 + 1;
        let scratch_len = row_forward
            .get_scratch_len()
            .max(row_inverse.get_scratch_len())
            .max(column_forward.get_inplace_scratch_len())
            .max(column_inverse.get_inplace_scratch_len());
        let zero = Complex::new(0.0, 0.0);
        Self {
            key: None,
            last_used: 0,
            fft_width,
            fft_height,
            spectrum_width,
            row_forward,
            row_inverse,
            column_forward,
            column_inverse,
            template_spectrum: vec![zero; spectrum_width * fft_height],
            work: vec![zero; spectrum_width * fft_height],
            row_real: vec![0.0; fft_width],
            rows_complex: vec![zero; spectrum_width * TRANSPOSE_BLOCK],
            scratch: vec![zero; scratch_len],
        }
    }

    /// Row FFTs of `image` (zero-padded to the FFT size) into `work`, transposed.
    fn rows_forward(&mut self, image: &ImageView<'_, u8>) {
        let (fh, sw) = (self.fft_height, self.spectrum_width);
        let image_height = image.height() as usize;
        let image_width = image.width() as usize;
        let zero = Complex::new(0.0, 0.0);
        for y0 in (0..fh).step_by(TRANSPOSE_BLOCK) {
            let rows = TRANSPOSE_BLOCK.min(fh - y0);
            for r in 0..rows {
                let y = y0 + r;
                let out = &mut self.rows_complex[r * sw..(r + 1) * sw];
                if y >= image_height {
                    out.fill(zero);
                    continue;
                }
                for (d, &s) in self.row_real.iter_mut().zip(image.row(y as u32)) {
                    *d = f64::from(s);
                }
                self.row_real[image_width..].fill(0.0);
                let result =
                    self.row_forward
                        .process_with_scratch(&mut self.row_real, out, &mut self.scratch);
                // Buffer lengths are fixed by construction; only they can make it fail.
                debug_assert!(result.is_ok(), "{result:?}");
            }
            for (c, column) in self.work.chunks_exact_mut(fh).enumerate() {
                let column = &mut column[y0..y0 + rows];
                for (r, d) in column.iter_mut().enumerate() {
                    *d = self.rows_complex[r * sw + c];
                }
            }
        }
    }

    /// Loads `tpl`'s conjugated, scaled spectrum for this FFT size.
    fn load_template(&mut self, tpl: &TemplateLevel, key: SpectrumKey) -> Result<(), VisionError> {
        self.rows_forward(&tpl.view()?);
        let fh = self.fft_height;
        let scale = 1.0 / (self.fft_width as f64 * fh as f64);
        for (column, out) in self
            .work
            .chunks_exact_mut(fh)
            .zip(self.template_spectrum.chunks_exact_mut(fh))
        {
            self.column_forward
                .process_with_scratch(column, &mut self.scratch);
            for (o, &v) in out.iter_mut().zip(column.iter()) {
                *o = v.conj() * scale;
            }
        }
        self.key = Some(key);
        Ok(())
    }

    /// Cross-correlates `image` with the loaded template and hands each row of the valid part,
    /// `Σ T·I` for placements `(0..out_width, y)`, to `on_row` in increasing `y`, rounded to the
    /// exact integer.
    fn correlate(
        &mut self,
        image: &ImageView<'_, u8>,
        out_width: usize,
        out_height: usize,
        mut on_row: impl FnMut(usize, &[f64]),
    ) {
        self.rows_forward(image);
        let (fw, fh, sw) = (self.fft_width, self.fft_height, self.spectrum_width);
        for (column, t) in self
            .work
            .chunks_exact_mut(fh)
            .zip(self.template_spectrum.chunks_exact(fh))
        {
            // Forward, multiply and inverse one column while it is in cache.
            self.column_forward
                .process_with_scratch(column, &mut self.scratch);
            for (v, &t) in column.iter_mut().zip(t) {
                *v *= t;
            }
            self.column_inverse
                .process_with_scratch(column, &mut self.scratch);
        }
        for y0 in (0..out_height).step_by(TRANSPOSE_BLOCK) {
            let rows = TRANSPOSE_BLOCK.min(out_height - y0);
            for (c, column) in self.work.chunks_exact(fh).enumerate() {
                for (r, &v) in column[y0..y0 + rows].iter().enumerate() {
                    self.rows_complex[r * sw + c] = v;
                }
            }
            for r in 0..rows {
                let spectrum = &mut self.rows_complex[r * sw..(r + 1) * sw];
                // The correlation is real: these bins are real up to rounding.
                spectrum[0].im = 0.0;
                if fw % 2 == 0 {
                    spectrum[sw - 1].im = 0.0;
                }
                let result =
                    self.row_inverse
                        .process_with_scratch(spectrum, &mut self.row_real, &mut self.scratch);
                debug_assert!(result.is_ok(), "{result:?}");
                let row = &mut self.row_real[..out_width];
                for v in row.iter_mut() {
                    *v = (*v + ROUND_TO_INTEGER) - ROUND_TO_INTEGER;
                }
                on_row(y0 + r, row);
            }
        }
    }
}

/// FFT set-ups kept by a matcher, least recently used replaced first.
struct FftCache {
    real_planner: RealFftPlanner<f64>,
    planner: FftPlanner<f64>,
    slots: Vec<FftCorrelator>,
    clock: u64,
}

impl std::fmt::Debug for FftCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FftCache")
            .field("slots", &self.slots)
            .finish_non_exhaustive()
    }
}

impl FftCache {
    fn new() -> Self {
        Self {
            real_planner: RealFftPlanner::new(),
            planner: FftPlanner::new(),
            slots: Vec::with_capacity(MAX_FFT_SLOTS),
            clock: 0,
        }
    }

    /// The slot holding `key`'s spectrum, loading it (and planning the size) when needed.
    fn prepare(&mut self, key: SpectrumKey, tpl: &TemplateLevel) -> Result<&mut FftCorrelator, VisionError> {
        self.clock += 1;
        let index = match self.slots.iter().position(|s| s.key == Some(key)) {
            Some(i) => i,
            None => {
                let same_size =
                    |s: &FftCorrelator| s.fft_width == key.fft_width && s.fft_height == key.fft_height;
                let i = if self.slots.len() < MAX_FFT_SLOTS {
                    self.slots.push(FftCorrelator::new(
                        &mut self.real_planner,
                        &mut self.planner,
                        key.fft_width,
                        key.fft_height,
                    ));
                    self.slots.len() - 1
                } else {
                    let lru = (0..self.slots.len())
                        .min_by_key(|&i| self.slots[i].last_used)
                        .unwrap_or(0);
                    if !same_size(&self.slots[lru]) {
                        self.slots[lru] = FftCorrelator::new(
                            &mut self.real_planner,
                            &mut self.planner,
                            key.fft_width,
                            key.fft_height,
                        );
                    }
                    lru
                };
                self.slots[i].load_template(tpl, key)?;
                i
            }
        };
        let slot = &mut self.slots[index];
        slot.last_used = self.clock;
        Ok(slot)
    }
}

/// Fills `out` with the exact scores of `tpl` at every placement inside `image`, by FFT.
#[allow(clippy::too_many_arguments)]
fn fill_exact_map(
    cache: &mut FftCache,
    sliding: &mut SlidingWindowSums,
    method: Method,
    image: &ImageView<'_, u8>,
    key: SpectrumKey,
    tpl: &TemplateLevel,
    origin: PixelOffset,
    out: &mut ScoreMap,
) -> Result<(), VisionError> {
    let out_width = image.width() - tpl.width + 1;
    let out_height = image.height() - tpl.height + 1;
    out.reset(method, out_width, out_height, origin, (tpl.width, tpl.height));
    let correlator = cache.prepare(key, tpl)?;
    sliding.start(*image, tpl.width, tpl.height)?;
    let stats = tpl.stats;
    let ow = out_width as usize;
    let scores = &mut out.scores;
    let mut moved = Ok(true);
    correlator.correlate(image, ow, out_height as usize, |y, corr| {
        if y > 0 {
            moved = sliding.advance(*image);
        }
        score_row(
            method,
            &stats,
            sliding.sums(),
            sliding.sums_sq(),
            corr,
            &mut scores[y * ow..(y + 1) * ow],
        );
    });
    moved.map(|_| ())
}

/// A placement reached by the search, with the 3×3 neighbourhood for sub-pixel refinement.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    x: u32,
    y: u32,
    score: f64,
    rank: Rank,
    neighbourhood: [[Option<f64>; 3]; 3],
}

/// Scores evaluated around a climb's start, so no placement is scored twice. Entries are valid
/// when their stamp equals the current generation, so starting a climb costs nothing.
#[derive(Clone, Debug)]
struct ClimbMemo {
    origin: (i64, i64),
    generation: u32,
    stamps: Vec<u32>,
    scores: Vec<f64>,
    /// Column sums of `I` and `I²` for [`score_block`], reused.
    column_sum: Vec<u64>,
    column_sum_sq: Vec<u64>,
}

impl ClimbMemo {
    fn new() -> Self {
        Self {
            origin: (0, 0),
            generation: 0,
            stamps: vec![0; MEMO_SIDE * MEMO_SIDE],
            scores: vec![0.0; MEMO_SIDE * MEMO_SIDE],
            column_sum: Vec::new(),
            column_sum_sq: Vec::new(),
        }
    }

    fn reset(&mut self, x: u32, y: u32) {
        let half = (MEMO_SIDE / 2) as i64;
        self.origin = (i64::from(x) - half, i64::from(y) - half);
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            // After 2^32 climbs: clear the stamps once rather than mistake old entries for new.
            self.stamps.fill(0);
            self.generation = 1;
        }
    }

    fn slot(&self, x: u32, y: u32) -> Option<usize> {
        let (dx, dy) = (i64::from(x) - self.origin.0, i64::from(y) - self.origin.1);
        let side = MEMO_SIDE as i64;
        ((0..side).contains(&dx) && (0..side).contains(&dy)).then(|| (dy * side + dx) as usize)
    }

    fn get(&self, x: u32, y: u32) -> Option<f64> {
        self.slot(x, y)
            .filter(|&i| self.stamps[i] == self.generation)
            .map(|i| self.scores[i])
    }

    fn put(&mut self, x: u32, y: u32, score: f64) {
        if let Some(i) = self.slot(x, y) {
            self.stamps[i] = self.generation;
            self.scores[i] = score;
        }
    }
}

/// Scores every not yet memoised placement with top-left in `x0..=x1 × y0..=y1` (at most
/// [`MAX_BLOCK_SIDE`] a side, all valid). The window sums come from column sums over the block's
/// patch, shared by its placements, and only `Σ T·I` is summed per placement; the inputs to
/// [`score_from_sums`] are the same exact integers as [`window_correlation`]'s, so the scores
/// are bit-identical.
#[allow(clippy::too_many_arguments)]
fn score_block(
    memo: &mut ClimbMemo,
    method: Method,
    image: &ImageView<'_, u8>,
    tpl: &TemplateLevel,
    (x0, x1): (u32, u32),
    (y0, y1): (u32, u32),
) {
    let missing = (y0..=y1).any(|y| (x0..=x1).any(|x| memo.slot(x, y).is_some() && memo.get(x, y).is_none()));
    if !missing {
        return;
    }
    let (tw, th) = (tpl.width as usize, tpl.height as usize);
    let columns = (x1 - x0) as usize + tw;
    memo.column_sum.clear();
    memo.column_sum.resize(columns, 0);
    memo.column_sum_sq.clear();
    memo.column_sum_sq.resize(columns, 0);
    let span = |y: u32| &image.row(y)[x0 as usize..x0 as usize + columns];
    for r in 0..th as u32 {
        for ((s, q), &v) in memo
            .column_sum
            .iter_mut()
            .zip(memo.column_sum_sq.iter_mut())
            .zip(span(y0 + r))
        {
            let v = u64::from(v);
            *s += v;
            *q += v * v;
        }
    }
    let mut row_sums = [(0f64, 0f64); MAX_BLOCK_SIDE];
    for y in y0..=y1 {
        if y > y0 {
            // Slide the columns one row down.
            for (((s, q), &out), &inc) in memo
                .column_sum
                .iter_mut()
                .zip(memo.column_sum_sq.iter_mut())
                .zip(span(y - 1))
                .zip(span(y - 1 + th as u32))
            {
                let (out, inc) = (u64::from(out), u64::from(inc));
                *s = *s + inc - out;
                *q = *q + inc * inc - out * out;
            }
        }
        let mut s: u64 = memo.column_sum[..tw].iter().sum();
        let mut q: u64 = memo.column_sum_sq[..tw].iter().sum();
        for (k, slot) in row_sums.iter_mut().enumerate().take((x1 - x0) as usize + 1) {
            if k > 0 {
                s = s + memo.column_sum[k + tw - 1] - memo.column_sum[k - 1];
                q = q + memo.column_sum_sq[k + tw - 1] - memo.column_sum_sq[k - 1];
            }
            *slot = (s as f64, q as f64);
        }
        for x in x0..=x1 {
            if memo.slot(x, y).is_none() || memo.get(x, y).is_some() {
                continue;
            }
            let (s, q) = row_sums[(x - x0) as usize];
            let c = window_dot(image, tpl, x, y) as f64;
            memo.put(x, y, score_from_sums(method, &tpl.stats, s, q, c));
        }
    }
}

/// Hill-climbs from `(x, y)` on the exact scores of `tpl` over `image` to a local optimum: moves
/// to the best of the 8 neighbours while one is better; once none is, also looks at every
/// placement within `polish_radius` (Chebyshev) and climbs on from a better one. A radius of 2
/// steps over the small secondary maxima that noise leaves on a broad or ridge-like peak.
fn climb(
    memo: &mut ClimbMemo,
    method: Method,
    image: &ImageView<'_, u8>,
    tpl: &TemplateLevel,
    (x, y): (u32, u32),
    polish_radius: u32,
) -> Candidate {
    let out_width = image.width() - tpl.width + 1;
    let out_height = image.height() - tpl.height + 1;
    memo.reset(x, y);
    let score_at = |memo: &mut ClimbMemo, x: u32, y: u32| -> f64 {
        memo.get(x, y).unwrap_or_else(|| {
            let s = exact_score(method, image, tpl, x, y);
            memo.put(x, y, s);
            s
        })
    };
    let rank_of = |s: f64, x: u32, y: u32| Rank::new(method, s as f32, x, y, out_width);
    // The best placement within `radius` of the current one, if it beats it.
    let better_within = |memo: &mut ClimbMemo, cx: u32, cy: u32, current: f64, radius: u32| {
        let xs = (cx.saturating_sub(radius), (cx + radius).min(out_width - 1));
        let ys = (cy.saturating_sub(radius), (cy + radius).min(out_height - 1));
        score_block(memo, method, image, tpl, xs, ys);
        let mut best: Option<(u32, u32, f64)> = None;
        let mut best_rank = rank_of(current, cx, cy);
        for ny in ys.0..=ys.1 {
            for nx in xs.0..=xs.1 {
                if (nx, ny) == (cx, cy) {
                    continue;
                }
                let s = score_at(memo, nx, ny);
                let r = rank_of(s, nx, ny);
                if r.beats(&best_rank) {
                    best = Some((nx, ny, s));
                    best_rank = r;
                }
            }
        }
        best
    };
    let (mut cx, mut cy) = (x, y);
    let mut current = score_at(memo, cx, cy);
    for _ in 0..MAX_CLIMB_STEPS {
        let step = better_within(memo, cx, cy, current, 1).or_else(|| {
            (polish_radius > 1)
                .then(|| better_within(memo, cx, cy, current, polish_radius))
                .flatten()
        });
        match step {
            Some((nx, ny, s)) => (cx, cy, current) = (nx, ny, s),
            None => break,
        }
    }
    let mut neighbourhood = [[None; 3]; 3];
    for (dy, row) in neighbourhood.iter_mut().enumerate() {
        for (dx, cell) in row.iter_mut().enumerate() {
            let (nx, ny) = ((cx + dx as u32).checked_sub(1), (cy + dy as u32).checked_sub(1));
            if let (Some(nx), Some(ny)) = (nx, ny) {
                if nx < out_width && ny < out_height {
                    *cell = Some(method.goodness_f64(score_at(memo, nx, ny)));
                }
            }
        }
    }
    Candidate {
        x: cx,
        y: cy,
        score: current,
        rank: rank_of(current, cx, cy),
        neighbourhood,
    }
}

/// Inserts `candidate` into `best` (sorted best first, at most `limit` long), dropping duplicates.
fn insert_candidate(best: &mut Vec<Candidate>, candidate: Candidate, limit: usize) {
    if best.iter().any(|c| (c.x, c.y) == (candidate.x, candidate.y)) {
        return;
    }
    let at = best
        .iter()
        .position(|c| candidate.rank.beats(&c.rank))
        .unwrap_or(best.len());
    if at >= limit {
        return;
    }
    if best.len() == limit {
        best.pop();
    }
    best.insert(at, candidate);
}

/// The `limit` best local maxima of a map (each beats its 8 neighbours in [`Rank`] order).
fn local_maxima(map: &ScoreMap, limit: usize, out: &mut Vec<Candidate>) {
    out.clear();
    for y in 0..map.height {
        for x in 0..map.width {
            let Some(rank) = map.rank(x, y) else { continue };
            if out.len() == limit && !out.last().is_some_and(|worst| rank.beats(&worst.rank)) {
                continue;
            }
            let mut is_peak = true;
            'neighbours: for ny in y.saturating_sub(1)..=(y + 1).min(map.height - 1) {
                for nx in x.saturating_sub(1)..=(x + 1).min(map.width - 1) {
                    if (nx, ny) != (x, y) && map.rank(nx, ny).is_some_and(|r| r.beats(&rank)) {
                        is_peak = false;
                        break 'neighbours;
                    }
                }
            }
            if is_peak {
                let score = f64::from(map.scores[y as usize * map.width as usize + x as usize]);
                let candidate = Candidate {
                    x,
                    y,
                    score,
                    rank,
                    neighbourhood: [[None; 3]; 3],
                };
                insert_candidate(out, candidate, limit);
            }
        }
    }
}

/// Finds templates in frames; owns every buffer, FFT plan and cached template spectrum, so
/// repeated calls with same-size inputs do not allocate.
///
/// ```
/// use mm_core::ImageView;
/// use mm_vision::matching::{Matcher, Method, SearchWindow, Template};
///
/// // A frame of pseudo-random texture, and a template cut from it at (20, 12).
/// let (w, h) = (64u32, 48u32);
/// let hash = |i: u64| {
///     let z = (i + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
///     ((z ^ (z >> 29)).wrapping_mul(0xBF58_476D_1CE4_E5B9) >> 56) as u8
/// };
/// let pixels: Vec<u8> = (0..u64::from(w * h)).map(hash).collect();
/// let frame = ImageView::from_slice(&pixels, w, h, 1).unwrap();
/// let template = Template::new(frame.sub(20, 12, 9, 7).unwrap()).unwrap();
///
/// let mut matcher = Matcher::new(Method::CcoeffNormed);
/// let best = matcher.find_best_full(frame, &template).unwrap();
/// assert_eq!((best.top_left.x, best.top_left.y), (20, 12));
/// assert!((best.score - 1.0).abs() < 1e-12);
///
/// // Tracking: search a window around the last position, every frame.
/// let window = SearchWindow::centred(best.position, 24, 24).unwrap();
/// let tracked = matcher.best_in_window(frame, &template, window).unwrap();
/// assert_eq!(tracked.top_left, best.top_left);
/// ```
#[derive(Debug)]
pub struct Matcher {
    method: Method,
    full_breadth: SearchBreadth,
    window_breadth: SearchBreadth,
    ffts: FftCache,
    sliding: SlidingWindowSums,
    pyramid: Pyramid,
    coarse: ScoreMap,
    candidates: Vec<Candidate>,
    next_candidates: Vec<Candidate>,
    memo: ClimbMemo,
}

impl Matcher {
    /// A matcher computing `method`'s scores.
    pub fn new(method: Method) -> Self {
        Self {
            method,
            full_breadth: FULL_FRAME_BREADTH,
            window_breadth: WINDOW_BREADTH,
            ffts: FftCache::new(),
            sliding: SlidingWindowSums::new(),
            pyramid: Pyramid::new(),
            coarse: ScoreMap::new(),
            candidates: Vec::new(),
            next_candidates: Vec::new(),
            memo: ClimbMemo::new(),
        }
    }

    /// The same matcher with other coarse-to-fine breadths for full frames and for windows
    /// (each count at least 1).
    pub fn with_breadth(mut self, full_frame: SearchBreadth, window: SearchBreadth) -> Self {
        let at_least_one = |b: SearchBreadth| SearchBreadth {
            coarse: b.coarse.max(1),
            fine: b.fine.max(1),
        };
        self.full_breadth = at_least_one(full_frame);
        self.window_breadth = at_least_one(window);
        self
    }

    /// The method this matcher scores with.
    pub fn method(&self) -> Method {
        self.method
    }

    /// Checks that the frame is grey and the template suits the method.
    fn check(&self, frame: &ImageView<'_, u8>, template: &Template) -> Result<(), VisionError> {
        require_grey(frame)?;
        template.check_method(self.method)
    }

    fn check_fits(template: &Template, width: u32, height: u32) -> Result<(), VisionError> {
        if template.width() > width || template.height() > height {
            return Err(VisionError::TemplateTooLarge {
                template_width: template.width(),
                template_height: template.height(),
                image_width: width,
                image_height: height,
            });
        }
        Ok(())
    }

    /// The exact score of `template` with its top-left pixel at `top_left` in `frame`.
    pub fn score_at(
        &self,
        frame: ImageView<'_, u8>,
        template: &Template,
        top_left: PixelOffset,
    ) -> Result<f64, VisionError> {
        self.check(&frame, template)?;
        Self::check_fits(template, frame.width(), frame.height())?;
        let fits = u64::from(top_left.x) + u64::from(template.width()) <= u64::from(frame.width())
            && u64::from(top_left.y) + u64::from(template.height()) <= u64::from(frame.height());
        if !fits {
            return Err(VisionError::Core(mm_core::CoreError::RoiOutOfBounds {
                x: top_left.x,
                y: top_left.y,
                width: template.width(),
                height: template.height(),
                image_width: frame.width(),
                image_height: frame.height(),
            }));
        }
        Ok(exact_score(
            self.method,
            &frame,
            template.base(),
            top_left.x,
            top_left.y,
        ))
    }

    /// Exact scores at every placement in the frame, `(W − w + 1) × (H − h + 1)`, into `map`
    /// (resized; no allocation for a same-size frame). `frame` may be a strided sub-view.
    pub fn score_map_full(
        &mut self,
        frame: ImageView<'_, u8>,
        template: &Template,
        map: &mut ScoreMap,
    ) -> Result<(), VisionError> {
        self.check(&frame, template)?;
        Self::check_fits(template, frame.width(), frame.height())?;
        let key = SpectrumKey {
            template_id: template.id,
            level: 0,
            fft_width: frame.width() as usize,
            fft_height: frame.height() as usize,
        };
        fill_exact_map(
            &mut self.ffts,
            &mut self.sliding,
            self.method,
            &frame,
            key,
            template.base(),
            PixelOffset::default(),
            map,
        )
    }

    /// Exact scores at every placement inside `window` (clipped to the frame) into `map`, whose
    /// [`ScoreMap::origin`] is the clipped window's top-left corner. Entry for entry equal to
    /// [`Matcher::score_map_full`] over the same placements.
    pub fn score_map_window(
        &mut self,
        frame: ImageView<'_, u8>,
        template: &Template,
        window: SearchWindow,
        map: &mut ScoreMap,
    ) -> Result<(), VisionError> {
        let area = self.window_area(&frame, template, window)?;
        let key = SpectrumKey {
            template_id: template.id,
            level: 0,
            fft_width: area.fft_size.0,
            fft_height: area.fft_size.1,
        };
        fill_exact_map(
            &mut self.ffts,
            &mut self.sliding,
            self.method,
            &area.view,
            key,
            template.base(),
            area.origin,
            map,
        )
    }

    /// The clipped window's view and the FFT size that serves it: the requested size (capped by
    /// the frame), so a window clipped at the frame's edge reuses the same plans and spectrum.
    fn window_area<'a>(
        &self,
        frame: &ImageView<'a, u8>,
        template: &Template,
        window: SearchWindow,
    ) -> Result<WindowArea<'a>, VisionError> {
        self.check(frame, template)?;
        let clipped = window.clip(frame.width(), frame.height())?;
        Self::check_fits(template, clipped.width, clipped.height)?;
        let view = frame.sub(clipped.x, clipped.y, clipped.width, clipped.height)?;
        let fft_size = (
            window.width.min(frame.width()) as usize,
            window.height.min(frame.height()) as usize,
        );
        Ok(WindowArea {
            view,
            origin: PixelOffset {
                x: clipped.x,
                y: clipped.y,
            },
            fft_size,
        })
    }

    /// The best placement in the whole frame, found coarse to fine (see the module docs), with
    /// its exact score and sub-pixel centre.
    pub fn find_best_full(
        &mut self,
        frame: ImageView<'_, u8>,
        template: &Template,
    ) -> Result<Match, VisionError> {
        self.check(&frame, template)?;
        Self::check_fits(template, frame.width(), frame.height())?;
        let fft_size = (frame.width() as usize, frame.height() as usize);
        let breadth = self.full_breadth;
        self.search(&frame, template, PixelOffset::default(), fft_size, breadth)
    }

    /// The best placement inside `window` (clipped to the frame), found coarse to fine, with
    /// its exact score and sub-pixel centre in frame coordinates. Meant for tracking: call it
    /// every frame with a window around the predicted position; it does not allocate once the
    /// first call has set up the buffers for this template and window size.
    pub fn best_in_window(
        &mut self,
        frame: ImageView<'_, u8>,
        template: &Template,
        window: SearchWindow,
    ) -> Result<Match, VisionError> {
        let area = self.window_area(&frame, template, window)?;
        let breadth = self.window_breadth;
        self.search(&area.view, template, area.origin, area.fft_size, breadth)
    }

    /// The deepest pyramid level worth starting from: the template still has
    /// [`MIN_COARSE_TEMPLATE_SIDE`] pixels a side and texture there, and fits in the area.
    fn start_level(&self, template: &Template, width: u32, height: u32) -> usize {
        let mut level = 0;
        for (l, tpl) in template.levels.iter().enumerate().skip(1) {
            let fits = tpl.width <= width >> l && tpl.height <= height >> l;
            let textured = self.method != Method::CcoeffNormed || tpl.stats.spread > 0.0;
            if !fits || !textured {
                break;
            }
            level = l;
        }
        level
    }

    /// Coarse-to-fine search of `area`; `fft_size` is the level-0 FFT size serving it.
    fn search(
        &mut self,
        area: &ImageView<'_, u8>,
        template: &Template,
        origin: PixelOffset,
        fft_size: (usize, usize),
        breadth: SearchBreadth,
    ) -> Result<Match, VisionError> {
        let method = self.method;
        let start = self.start_level(template, area.width(), area.height());
        self.pyramid.compute_into(*area, start)?;
        let coarse_image = match start {
            0 => *area,
            l => self.pyramid.level(l).ok_or(VisionError::InvalidParameter {
                name: "pyramid level",
                value: l as f64,
                reason: "was not built",
            })?,
        };
        let key = SpectrumKey {
            template_id: template.id,
            level: start,
            fft_width: fft_size.0 >> start,
            fft_height: fft_size.1 >> start,
        };
        fill_exact_map(
            &mut self.ffts,
            &mut self.sliding,
            method,
            &coarse_image,
            key,
            &template.levels[start],
            PixelOffset::default(),
            &mut self.coarse,
        )?;
        if start == 0 {
            // The map is already exact at full resolution: take its peak and only rescore it.
            let (x, y) = self.coarse.argbest().ok_or(VisionError::EmptyTemplate)?;
            let best = climb(&mut self.memo, method, area, template.base(), (x, y), 1);
            return Ok(make_match(
                origin,
                best.x,
                best.y,
                best.score,
                &best.neighbourhood,
                (template.width(), template.height()),
            ));
        }
        local_maxima(&self.coarse, breadth.coarse, &mut self.candidates);
        for level in (0..start).rev() {
            let image = match level {
                0 => *area,
                l => self.pyramid.level(l).ok_or(VisionError::InvalidParameter {
                    name: "pyramid level",
                    value: l as f64,
                    reason: "was not built",
                })?,
            };
            let tpl = &template.levels[level];
            let max_x = image.width() - tpl.width;
            let max_y = image.height() - tpl.height;
            self.next_candidates.clear();
            for candidate in &self.candidates {
                let x = (candidate.x * 2).min(max_x);
                let y = (candidate.y * 2).min(max_y);
                let polish = if level == 0 { POLISH_RADIUS } else { 1 };
                let refined = climb(&mut self.memo, method, &image, tpl, (x, y), polish);
                insert_candidate(&mut self.next_candidates, refined, breadth.fine);
            }
            std::mem::swap(&mut self.candidates, &mut self.next_candidates);
        }
        let best = self.candidates.first().ok_or(VisionError::EmptyTemplate)?;
        Ok(make_match(
            origin,
            best.x,
            best.y,
            best.score,
            &best.neighbourhood,
            (template.width(), template.height()),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Scores by the textbook formulas, in `f64`, one placement at a time.
    fn naive_score(method: Method, frame: &ImageView<'_, u8>, template: &Template, x: u32, y: u32) -> f64 {
        let t = ImageView::from_slice(template.pixels(), template.width(), template.height(), 1).unwrap();
        let n = f64::from(t.width() * t.height());
        let (mut st, mut si) = (0.0, 0.0);
        for ty in 0..t.height() {
            for tx in 0..t.width() {
                st += f64::from(t.row(ty)[tx as usize]);
                si += f64::from(frame.row(y + ty)[(x + tx) as usize]);
            }
        }
        let (mt, mi) = (st / n, si / n);
        let (mut num, mut dt, mut di, mut sq, mut tt, mut ii) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for ty in 0..t.height() {
            for tx in 0..t.width() {
                let a = f64::from(t.row(ty)[tx as usize]);
                let b = f64::from(frame.row(y + ty)[(x + tx) as usize]);
                num += (a - mt) * (b - mi);
                dt += (a - mt) * (a - mt);
                di += (b - mi) * (b - mi);
                sq += (a - b) * (a - b);
                tt += a * a;
                ii += b * b;
            }
        }
        match method {
            Method::CcoeffNormed if di == 0.0 => 0.0,
            Method::CcoeffNormed => num / (dt * di).sqrt(),
            Method::SqdiffNormed if ii == 0.0 => 1.0,
            Method::SqdiffNormed => (sq / (tt * ii).sqrt()).min(1.0),
        }
    }

    fn textured(w: u32, h: u32, seed: u32) -> Vec<u8> {
        // A smooth pattern plus hashed noise: distinct everywhere, correlated nearby.
        (0..w * h)
            .map(|i| {
                let (x, y) = (f64::from(i % w), f64::from(i / w));
                let smooth = 60.0 * (x * 0.21 + f64::from(seed)).sin() * (y * 0.17).cos() + 120.0;
                let hash = (i.wrapping_mul(2_654_435_761).wrapping_add(seed.wrapping_mul(97)) >> 24) % 40;
                (smooth + f64::from(hash)).clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    #[test]
    fn exact_copy_is_found_with_score_one() {
        #[rustfmt::skip]
        let pixels = [
            10u8, 10, 10, 10, 10, 10,
            10,   10, 10, 10, 10, 10,
            10,   10, 90, 20, 10, 10,
            10,   10, 30, 200, 10, 10,
            10,   10, 10, 10, 10, 10,
        ];
        let frame = ImageView::from_slice(&pixels, 6, 5, 1).unwrap();
        let template = Template::new(frame.sub(2, 2, 2, 2).unwrap()).unwrap();
        for method in [Method::CcoeffNormed, Method::SqdiffNormed] {
            let mut matcher = Matcher::new(method);
            let mut map = ScoreMap::new();
            matcher.score_map_full(frame, &template, &mut map).unwrap();
            assert_eq!((map.width(), map.height()), (5, 4));
            let peak = map.peak().unwrap();
            assert_eq!(peak.top_left, PixelOffset { x: 2, y: 2 }, "{method:?}");
            let best = matcher.find_best_full(frame, &template).unwrap();
            assert_eq!(best.top_left, PixelOffset { x: 2, y: 2 });
            let perfect = if method == Method::CcoeffNormed { 1.0 } else { 0.0 };
            assert!((best.score - perfect).abs() < 1e-12, "{method:?} {}", best.score);
        }
    }

    #[test]
    fn map_equals_textbook_formulas_and_direct_sums_bit_for_bit() {
        let (w, h) = (37, 29);
        let pixels = textured(w, h, 3);
        let full = ImageView::from_slice(&pixels, w, h, 1).unwrap();
        let frame = full.sub(2, 1, 33, 26).unwrap();
        let template = Template::new(full.sub(11, 9, 7, 6).unwrap()).unwrap();
        for method in [Method::CcoeffNormed, Method::SqdiffNormed] {
            let mut matcher = Matcher::new(method);
            let mut map = ScoreMap::new();
            matcher.score_map_full(frame, &template, &mut map).unwrap();
            for y in 0..map.height() {
                for x in 0..map.width() {
                    let got = map.get(x, y).unwrap();
                    let direct = matcher.score_at(frame, &template, PixelOffset { x, y }).unwrap();
                    assert_eq!(got, direct as f32, "{method:?} at ({x}, {y})");
                    let naive = naive_score(method, &frame, &template, x, y);
                    assert!(
                        (f64::from(got) - naive).abs() < 1e-6,
                        "{method:?} {got} vs {naive}"
                    );
                }
            }
        }
    }

    #[test]
    fn block_scores_equal_single_scores_bit_for_bit() {
        let (w, h) = (60, 50);
        let pixels = textured(w, h, 21);
        let full = ImageView::from_slice(&pixels, w, h, 1).unwrap();
        let frame = full.sub(1, 2, 57, 46).unwrap();
        // Widths with and without a remainder past the kernel's 8 lanes.
        for (tw, th) in [(16, 9), (13, 11), (5, 4), (24, 17)] {
            let template = Template::new(full.sub(20, 15, tw, th).unwrap()).unwrap();
            let tpl = template.base();
            for method in [Method::CcoeffNormed, Method::SqdiffNormed] {
                let mut memo = ClimbMemo::new();
                memo.reset(10, 10);
                score_block(&mut memo, method, &frame, tpl, (8, 12), (9, 13));
                for y in 9..=13 {
                    for x in 8..=12 {
                        let want = exact_score(method, &frame, tpl, x, y);
                        assert_eq!(memo.get(x, y), Some(want), "{method:?} {tw}x{th} at ({x}, {y})");
                        assert_eq!(
                            window_dot(&frame, tpl, x, y) as f64,
                            window_correlation(&frame, tpl, x, y).2
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn fft_rounding_recovers_exact_sums_for_a_large_bright_template() {
        // Bright samples and a large template maximise the FFT's absolute error.
        let (w, h) = (400u32, 300u32);
        let pixels: Vec<u8> = textured(w, h, 77).iter().map(|&v| 200 + v / 5).collect();
        let frame = ImageView::from_slice(&pixels, w, h, 1).unwrap();
        let template = Template::new(frame.sub(100, 80, 240, 180).unwrap()).unwrap();
        let tpl = template.base();
        let key = SpectrumKey {
            template_id: template.id,
            level: 0,
            fft_width: w as usize,
            fft_height: h as usize,
        };
        let mut cache = FftCache::new();
        let correlator = cache.prepare(key, tpl).unwrap();
        let (ow, oh) = ((w - 240 + 1) as usize, (h - 180 + 1) as usize);
        let mut checked = 0;
        correlator.correlate(&frame, ow, oh, |y, row| {
            for x in (0..ow).step_by(7) {
                assert_eq!(
                    row[x],
                    window_dot(&frame, tpl, x as u32, y as u32) as f64,
                    "({x}, {y})"
                );
                checked += 1;
            }
        });
        assert_eq!(checked, oh * ow.div_ceil(7));
    }

    #[test]
    fn flat_windows_follow_opencv() {
        // Left half constant 50, right half black; the template has texture.
        let (w, h) = (12u32, 6u32);
        let mut pixels = vec![50u8; (w * h) as usize];
        for y in 0..h {
            for x in 6..w {
                pixels[(y * w + x) as usize] = 0;
            }
        }
        let tpl_pixels = [48u8, 50, 52, 49, 51, 53];
        let template = Template::new(ImageView::from_slice(&tpl_pixels, 3, 2, 1).unwrap()).unwrap();
        let frame = ImageView::from_slice(&pixels, w, h, 1).unwrap();
        let mut map = ScoreMap::new();
        Matcher::new(Method::CcoeffNormed)
            .score_map_full(frame, &template, &mut map)
            .unwrap();
        assert_eq!(map.get(0, 0), Some(0.0));
        assert_eq!(map.get(7, 3), Some(0.0));
        Matcher::new(Method::SqdiffNormed)
            .score_map_full(frame, &template, &mut map)
            .unwrap();
        assert_eq!(map.get(8, 1), Some(1.0), "black window");
        assert!(map.get(0, 0).unwrap() < 1.0);
    }

    #[test]
    fn errors_are_values_not_panics() {
        let pixels = textured(20, 10, 1);
        let frame = ImageView::from_slice(&pixels, 20, 10, 1).unwrap();
        let big = textured(21, 5, 2);
        let big = Template::new(ImageView::from_slice(&big, 21, 5, 1).unwrap()).unwrap();
        let mut matcher = Matcher::new(Method::CcoeffNormed);
        let mut map = ScoreMap::new();
        assert!(matches!(
            matcher.score_map_full(frame, &big, &mut map),
            Err(VisionError::TemplateTooLarge {
                template_width: 21,
                image_width: 20,
                ..
            })
        ));
        assert!(matches!(
            matcher.find_best_full(frame, &big),
            Err(VisionError::TemplateTooLarge { .. })
        ));

        let flat = [7u8; 12];
        let flat = Template::new(ImageView::from_slice(&flat, 4, 3, 1).unwrap()).unwrap();
        assert!(matches!(
            matcher.find_best_full(frame, &flat),
            Err(VisionError::ConstantTemplate { variance }) if variance == 0.0
        ));
        // Normalised SSD is defined for a constant template.
        assert!(Matcher::new(Method::SqdiffNormed)
            .find_best_full(frame, &flat)
            .is_ok());

        let small = Template::new(frame.sub(3, 3, 5, 4).unwrap()).unwrap();
        let nan = SearchWindow::centred(Point2::new(f64::NAN, 3.0), 8, 8);
        assert!(matches!(nan, Err(VisionError::InvalidParameter { .. })));
        let inf = SearchWindow::centred(Point2::new(1.0, f64::INFINITY), 8, 8);
        assert!(matches!(inf, Err(VisionError::InvalidParameter { .. })));
        let outside = SearchWindow::new(100, 0, 8, 8);
        assert!(matches!(
            matcher.best_in_window(frame, &small, outside),
            Err(VisionError::WindowOutsideFrame { .. })
        ));
        let empty = SearchWindow::new(0, 0, 0, 8);
        assert!(matches!(
            matcher.best_in_window(frame, &small, empty),
            Err(VisionError::InvalidParameter { .. })
        ));
        let narrow = SearchWindow::new(0, 0, 4, 8);
        assert!(matches!(
            matcher.best_in_window(frame, &small, narrow),
            Err(VisionError::TemplateTooLarge { image_width: 4, .. })
        ));
        let extreme = SearchWindow::new(i64::MIN, i64::MAX, u32::MAX, u32::MAX);
        assert!(matcher.best_in_window(frame, &small, extreme).is_err());
        assert!(matcher
            .score_at(frame, &small, PixelOffset { x: 16, y: 0 })
            .is_err());

        // An empty template cannot be built: a view has at least one pixel.
        assert!(ImageView::<u8>::from_slice(&[], 0, 0, 1).is_err());

        let rgb = [0u8; 36];
        let rgb = ImageView::from_slice(&rgb, 4, 3, 3).unwrap();
        assert!(matches!(
            Template::new(rgb),
            Err(VisionError::InvalidParameter { name: "channels", .. })
        ));
        assert!(matcher.find_best_full(rgb, &small).is_err());
    }

    #[test]
    fn window_is_clipped_at_the_frame_edge() {
        let (w, h) = (40u32, 30u32);
        let pixels = textured(w, h, 5);
        let frame = ImageView::from_slice(&pixels, w, h, 1).unwrap();
        let template = Template::new(frame.sub(33, 1, 6, 5).unwrap()).unwrap();
        let mut matcher = Matcher::new(Method::CcoeffNormed);
        // Centred near the top-right corner: half the window lies outside.
        let window = SearchWindow::centred(Point2::new(38.0, 2.0), 16, 16).unwrap();
        let mut map = ScoreMap::new();
        matcher
            .score_map_window(frame, &template, window, &mut map)
            .unwrap();
        assert_eq!(map.origin(), PixelOffset { x: 30, y: 0 });
        // Clipped to columns 30..40 and rows 0..10.
        assert_eq!((map.width(), map.height()), (10 - 6 + 1, 10 - 5 + 1));
        let best = matcher.best_in_window(frame, &template, window).unwrap();
        assert_eq!(best.top_left, PixelOffset { x: 33, y: 1 });
        assert_eq!(map.peak().unwrap().top_left, best.top_left);
    }

    #[test]
    fn centred_window_matches_the_bench_convention() {
        let window = SearchWindow::centred(Point2::new(100.4, 50.6), 128, 128).unwrap();
        assert_eq!((window.x, window.y), (100 - 64, 51 - 64));
        let odd = SearchWindow::centred(Point2::new(10.0, 10.0), 5, 5).unwrap();
        assert_eq!((odd.x, odd.y), (8, 8));
    }

    /// A smooth Gaussian blob centred at `(cx, cy)` over a gentle slope.
    fn blob(w: u32, h: u32, cx: f64, cy: f64, sigma: f64) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) = (f64::from(i % w), f64::from(i / w));
                let r2 = (x - cx).powi(2) + (y - cy).powi(2);
                (40.0 + 0.3 * x + 180.0 * (-r2 / (2.0 * sigma * sigma)).exp()).round() as u8
            })
            .collect()
    }

    #[test]
    fn subpixel_refinement_recovers_a_fractional_shift() {
        let sigma = 4.0;
        let template_pixels = blob(25, 25, 12.0, 12.0, sigma);
        let template = Template::new(ImageView::from_slice(&template_pixels, 25, 25, 1).unwrap()).unwrap();
        for method in [Method::CcoeffNormed, Method::SqdiffNormed] {
            let mut matcher = Matcher::new(method);
            for (cx, cy) in [(30.3, 27.8), (31.5, 26.25), (29.0, 28.6), (30.75, 27.1)] {
                let frame_pixels = blob(64, 56, cx, cy, sigma);
                let frame = ImageView::from_slice(&frame_pixels, 64, 56, 1).unwrap();
                let best = matcher.find_best_full(frame, &template).unwrap();
                let err = (best.position.x - cx).hypot(best.position.y - cy);
                assert!(
                    err < 0.05,
                    "{method:?}: blob at ({cx}, {cy}) found at {:?}",
                    best.position
                );
                let mut map = ScoreMap::new();
                matcher.score_map_full(frame, &template, &mut map).unwrap();
                let peak = map.peak().unwrap();
                assert!((peak.position.x - best.position.x).abs() < 1e-3);
                assert!((peak.position.y - best.position.y).abs() < 1e-3);
            }
        }
    }

    #[test]
    fn subpixel_offset_of_an_exact_quadratic() {
        // f = −(x − 0.3)² − 2(y + 0.2)² + 0.5(x − 0.3)(y + 0.2): Newton is exact.
        let f = |x: f64, y: f64| -(x - 0.3).powi(2) - 2.0 * (y + 0.2).powi(2) + 0.5 * (x - 0.3) * (y + 0.2);
        let mut values = [[None; 3]; 3];
        for (dy, row) in values.iter_mut().enumerate() {
            for (dx, v) in row.iter_mut().enumerate() {
                *v = Some(f(dx as f64 - 1.0, dy as f64 - 1.0));
            }
        }
        let (ox, oy) = subpixel_offset(&values);
        assert!((ox - 0.3).abs() < 1e-12 && (oy + 0.2).abs() < 1e-12, "{ox} {oy}");
        // On the map's left edge only y is refined.
        for row in values.iter_mut() {
            row[0] = None;
        }
        let (ox, oy) = subpixel_offset(&values);
        assert_eq!(ox, 0.0);
        assert!(oy.abs() <= MAX_SUBPIXEL_SHIFT);
    }

    #[test]
    fn repeated_calls_keep_their_buffers() {
        let pixels = textured(96, 80, 9);
        let frame = ImageView::from_slice(&pixels, 96, 80, 1).unwrap();
        let template = Template::new(frame.sub(40, 30, 32, 32).unwrap()).unwrap();
        let mut matcher = Matcher::new(Method::CcoeffNormed);
        let mut map = ScoreMap::new();
        matcher.score_map_full(frame, &template, &mut map).unwrap();
        let ptr = map.scores().as_ptr();
        let window = SearchWindow::centred(Point2::new(55.0, 45.0), 48, 48).unwrap();
        let first = matcher.best_in_window(frame, &template, window).unwrap();
        for _ in 0..3 {
            matcher.score_map_full(frame, &template, &mut map).unwrap();
            assert_eq!(map.scores().as_ptr(), ptr);
            assert_eq!(matcher.best_in_window(frame, &template, window).unwrap(), first);
        }
        assert_eq!(matcher.ffts.slots.len(), 2, "full frame and coarse window");
    }

    /// Deterministic scenes like the benchmark's (`shared/bench/make_inputs.py`): band-limited
    /// tissue texture, cells with dark membranes, a dark tapered needle, sensor noise.
    mod scenes {
        /// SplitMix64.
        pub struct Rng(pub u64);

        impl Rng {
            pub fn next_u64(&mut self) -> u64 {
                self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = self.0;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                z ^ (z >> 31)
            }
            pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
                lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
            }
            pub fn normal(&mut self) -> f64 {
                let u1 = self.uniform(f64::MIN_POSITIVE, 1.0);
                let u2 = self.uniform(0.0, 1.0);
                (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
            }
        }

        /// One box-blur pass of radius `r` along rows or columns, clamped at the edges.
        fn pass(src: &[f64], dst: &mut [f64], w: usize, h: usize, r: usize, along_rows: bool) {
            let (lines, len) = if along_rows { (h, w) } else { (w, h) };
            let at = |l: usize, i: usize| if along_rows { l * w + i } else { i * w + l };
            for l in 0..lines {
                let s = |i: isize| src[at(l, i.clamp(0, len as isize - 1) as usize)];
                let mut acc: f64 = (-(r as isize)..=r as isize).map(s).sum();
                for i in 0..len {
                    dst[at(l, i)] = acc / (2 * r + 1) as f64;
                    acc += s(i as isize + r as isize + 1) - s(i as isize - r as isize);
                }
            }
        }

        /// Three box blurs of radius `r` in each direction (≈ a Gaussian).
        fn blur(img: &mut [f64], w: usize, h: usize, r: usize) {
            let mut tmp = vec![0.0; img.len()];
            for _ in 0..3 {
                pass(img, &mut tmp, w, h, r, true);
                pass(&tmp, img, w, h, r, false);
            }
        }

        /// A `w × h` frame with the needle tip at `tip`, pointing along `angle` (radians).
        pub fn frame(w: usize, h: usize, seed: u64, tip: (f64, f64), angle: f64) -> Vec<u8> {
            let mut rng = Rng(seed);
            let mut img = vec![0.0; w * h];
            for (amplitude, r) in [(5.0, 1), (6.0, 3), (7.0, 9)] {
                let mut n: Vec<f64> = (0..w * h).map(|_| rng.normal()).collect();
                blur(&mut n, w, h, r);
                let rms = (n.iter().map(|v| v * v).sum::<f64>() / n.len() as f64).sqrt();
                img.iter_mut()
                    .zip(&n)
                    .for_each(|(p, v)| *p += amplitude * v / rms);
            }
            for (i, p) in img.iter_mut().enumerate() {
                let (x, y) = ((i % w) as f64 / w as f64 - 0.5, (i / w) as f64 / h as f64 - 0.5);
                *p += 165.0 * (1.0 - 0.3 * (x * x + y * y));
            }
            for _ in 0..(w * h) / (40 * 40) {
                let (cx, cy) = (rng.uniform(0.0, w as f64), rng.uniform(0.0, h as f64));
                let a = rng.uniform(8.0, 20.0);
                let b = a * rng.uniform(0.6, 1.0);
                let th = rng.uniform(0.0, std::f64::consts::PI);
                let membrane = rng.uniform(16.0, 28.0);
                for (i, p) in img.iter_mut().enumerate() {
                    let (px, py) = ((i % w) as f64 - cx, (i / w) as f64 - cy);
                    if px.abs() > 2.0 * a || py.abs() > 2.0 * a {
                        continue;
                    }
                    let (u, v) = (th.cos() * px + th.sin() * py, -th.sin() * px + th.cos() * py);
                    let d = (((u / a).powi(2) + (v / b).powi(2)).sqrt() - 1.0) * b;
                    *p += 6.0 / (1.0 + d.exp()) - membrane * (-0.5 * (d / 1.1).powi(2)).exp();
                    *p -= 12.0 * (-0.5 * (u * u + v * v) / (0.35 * b).powi(2)).exp();
                }
            }
            let (dx, dy) = (angle.cos(), angle.sin());
            for (i, p) in img.iter_mut().enumerate() {
                let (rx, ry) = ((i % w) as f64 - tip.0, (i / w) as f64 - tip.1);
                let s = -(rx * dx + ry * dy);
                let t = (rx * dy - ry * dx).abs();
                let half = (1.8 + s.max(0.0) * 0.06).min(34.0);
                let sd = if s >= 0.0 { t - half } else { rx.hypot(ry) - 1.8 };
                let alpha = (0.5 - sd / 1.6).clamp(0.0, 1.0);
                let tone =
                    26.0 + 32.0 * (1.0 - (t / half).min(1.0).powi(2)) * (1.0 - (-s.max(0.0) / 25.0).exp());
                *p = *p * (1.0 - alpha) + tone * alpha;
                if sd > 0.0 {
                    *p += 14.0 * (-0.5 * (sd - 1.6).powi(2)).exp();
                }
            }
            img.iter()
                .map(|&v| (v + 1.5 * rng.normal()).round().clamp(0.0, 255.0) as u8)
                .collect()
        }
    }

    #[test]
    fn coarse_to_fine_finds_the_argmax_of_the_exact_map() {
        let mut checked = 0;
        let configs = [
            (320usize, 256usize, 32u32, 11u64, 155f64),
            (480, 384, 64, 12, 200.0),
            (400, 300, 48, 13, 60.0),
            (512, 400, 64, 14, 155.0),
        ];
        for (w, h, side, seed, angle_deg) in configs {
            let angle = angle_deg.to_radians();
            let tip0 = (0.42 * w as f64, 0.55 * h as f64);
            let first = scenes::frame(w, h, seed, tip0, angle);
            let first = ImageView::from_slice(&first, w as u32, h as u32, 1).unwrap();
            let half = f64::from(side / 2);
            let cut = first
                .sub(
                    (tip0.0 - half).round() as u32,
                    (tip0.1 - half).round() as u32,
                    side,
                    side,
                )
                .unwrap();
            let template = Template::new(cut).unwrap();
            for method in [Method::CcoeffNormed, Method::SqdiffNormed] {
                let mut matcher = Matcher::new(method);
                let mut map = ScoreMap::new();
                for step in 0..4u32 {
                    // The needle moves and turns a little; the texture is re-drawn (new seed).
                    let shift = f64::from(step);
                    let tip = (tip0.0 + 2.3 * shift, tip0.1 - 1.7 * shift);
                    let pixels = scenes::frame(w, h, seed * 100 + u64::from(step), tip, angle + 0.01 * shift);
                    let frame = ImageView::from_slice(&pixels, w as u32, h as u32, 1).unwrap();
                    matcher.score_map_full(frame, &template, &mut map).unwrap();
                    let peak = map.peak().unwrap();
                    let best = matcher.find_best_full(frame, &template).unwrap();
                    assert_eq!(best.top_left, peak.top_left, "{method:?} {w}x{h} step {step}");
                    let at = map.get(best.top_left.x, best.top_left.y).unwrap();
                    assert_eq!(best.score as f32, at);
                    assert!((best.position.x - peak.position.x).abs() < 1e-3);
                    // Tracking: a window around the previous tip gives the same placement.
                    let window =
                        SearchWindow::centred(Point2::new(tip.0 - 2.0, tip.1 + 1.5), 128, 128).unwrap();
                    let tracked = matcher.best_in_window(frame, &template, window).unwrap();
                    assert_eq!(tracked.top_left, best.top_left, "{method:?} window");
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 32);
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(48))]

            #[test]
            fn window_map_is_the_full_map_restricted(
                seed in 0u32..1000,
                tw in 3u32..12, th in 3u32..12,
                wx in -10i64..50, wy in -10i64..40,
                ww in 1u32..40, wh in 1u32..40,
                sqdiff in any::<bool>(),
            ) {
                let (w, h) = (48u32, 40u32);
                let pixels = textured(w, h, seed);
                let frame = ImageView::from_slice(&pixels, w, h, 1).unwrap();
                let tx = seed % (w - tw);
                let ty = seed % (h - th);
                let template = Template::new(frame.sub(tx, ty, tw, th).unwrap()).unwrap();
                let method = if sqdiff { Method::SqdiffNormed } else { Method::CcoeffNormed };
                let mut matcher = Matcher::new(method);
                let mut full = ScoreMap::new();
                matcher.score_map_full(frame, &template, &mut full).unwrap();
                let window = SearchWindow::new(wx, wy, ww, wh);
                let mut part = ScoreMap::new();
                match matcher.score_map_window(frame, &template, window, &mut part) {
                    Ok(()) => {
                        let o = part.origin();
                        for y in 0..part.height() {
                            for x in 0..part.width() {
                                prop_assert_eq!(part.get(x, y), full.get(o.x + x, o.y + y));
                            }
                        }
                        let best = matcher.best_in_window(frame, &template, window).unwrap();
                        let peak = part.peak().unwrap();
                        prop_assert_eq!(best.top_left, peak.top_left);
                    }
                    Err(VisionError::TemplateTooLarge { .. } | VisionError::WindowOutsideFrame { .. }) => {}
                    Err(e) => prop_assert!(false, "unexpected error {e}"),
                }
            }
        }
    }
}
