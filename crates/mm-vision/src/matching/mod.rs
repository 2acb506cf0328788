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

mod exact;
mod fft;
mod score_map;
mod search;
mod template;
mod window;

pub use score_map::ScoreMap;
pub use template::Template;
pub use window::SearchWindow;

use mm_core::{ImageView, Point2, Px};

use crate::error::VisionError;
use crate::integral::{require_grey, SlidingWindowSums};
use crate::pyramid::Pyramid;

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

use exact::exact_score;
use fft::{fill_exact_map, FftCache, SpectrumKey};
use search::{Candidate, ClimbMemo};
use window::WindowArea;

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
}

impl Matcher {
    /// The local optimum of the exact score reached by hill climbing from the placement whose
    /// centre is nearest `centre` (clamped into `window`, itself clipped to the frame). Much
    /// cheaper than [`Matcher::best_in_window`] and right whenever `centre` lies on the slope of
    /// the true peak, e.g. a good motion prediction in tracking; a caller that cannot be sure
    /// checks the score and falls back to the full window search.
    pub fn climb_in_window(
        &mut self,
        frame: ImageView<'_, u8>,
        template: &Template,
        window: SearchWindow,
        centre: Point2<Px>,
    ) -> Result<Match, VisionError> {
        if !centre.is_finite() {
            return Err(VisionError::InvalidParameter {
                name: "centre",
                value: if centre.x.is_finite() { centre.y } else { centre.x },
                reason: "must be finite",
            });
        }
        let area = self.window_area(&frame, template, window)?;
        let top_left = centre - template.centre_offset();
        let start = (
            top_left.x.round() as i64 - i64::from(area.origin.x),
            top_left.y.round() as i64 - i64::from(area.origin.y),
        );
        Ok(self.climb_from(&area.view, template, area.origin, start))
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

    pub(super) fn textured(w: u32, h: u32, seed: u32) -> Vec<u8> {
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
    fn climbing_from_near_the_peak_finds_the_window_search_result() {
        let (w, h) = (96, 80);
        let pixels = textured(w, h, 5);
        let frame = ImageView::from_slice(&pixels, w, h, 1).unwrap();
        let template = Template::new(frame.sub(40, 30, 16, 16).unwrap()).unwrap();
        let truth = Point2::<Px>::new(47.5, 37.5);
        let window = SearchWindow::centred(truth, 48, 48).unwrap();
        let mut matcher = Matcher::new(Method::CcoeffNormed);
        let full = matcher.best_in_window(frame, &template, window).unwrap();
        for (dx, dy) in [(0.0, 0.0), (1.2, -0.8), (-2.0, 1.0)] {
            let start = Point2::new(truth.x + dx, truth.y + dy);
            let climbed = matcher.climb_in_window(frame, &template, window, start).unwrap();
            assert_eq!(climbed.top_left, full.top_left, "from {start:?}");
            assert!((climbed.score - full.score).abs() < 1e-12);
        }
        let nan = Point2::new(f64::NAN, 1.0);
        assert!(matches!(
            matcher.climb_in_window(frame, &template, window, nan),
            Err(VisionError::InvalidParameter { name: "centre", .. })
        ));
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
}
