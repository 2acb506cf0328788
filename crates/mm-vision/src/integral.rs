//! Window sums in O(1): integral images (summed-area tables) of a grey image and of its squares,
//! and a streaming variant that slides one fixed-size window over every position.
//!
//! Both give the exact integer sum `Σ I` and sum of squares `Σ I²` of a window, from which its
//! mean and variance follow; the normalised template-matching scores
//! ([`crate::matching`]) divide by them.
//!
//! - [`IntegralImage`]: random access to any rectangle after one pass over the image. Tables are
//!   `u64`: a 1920×1200 frame of 8-bit samples sums its squares to at most 1.5·10¹¹, far inside
//!   `u64` and still exact when converted to `f64` (below 2⁵³).
//! - [`SlidingWindowSums`]: the sums of one window size at every position of an image, produced
//!   one row of positions at a time from running column sums. It touches each pixel twice and
//!   keeps only two rows of state, so it is the cheaper choice when every position is needed.

use mm_core::ImageView;

use crate::error::VisionError;

/// Exact integer sums over one rectangular window of 8-bit samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WindowSums {
    /// Number of pixels in the window.
    pub count: u64,
    /// `Σ I` over the window.
    pub sum: u64,
    /// `Σ I²` over the window.
    pub sum_sq: u64,
}

impl WindowSums {
    /// Mean sample value (0 for an empty window).
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        self.sum as f64 / self.count as f64
    }

    /// Population variance `Σ I²/n − (Σ I/n)²`, computed from the exact integer
    /// `n·Σ I² − (Σ I)²` so that a flat window gives exactly 0.
    pub fn variance(&self) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let n = u128::from(self.count);
        let spread = n * u128::from(self.sum_sq) - u128::from(self.sum) * u128::from(self.sum);
        spread as f64 / (n * n) as f64
    }
}

/// Checks that a view holds one sample per pixel.
pub(crate) fn require_grey(view: &ImageView<'_, u8>) -> Result<(), VisionError> {
    if view.channels() == 1 {
        Ok(())
    } else {
        Err(VisionError::InvalidParameter {
            name: "channels",
            value: f64::from(view.channels()),
            reason: "grey images only: one sample per pixel",
        })
    }
}

/// Summed-area tables of an 8-bit grey image and of its squared samples.
///
/// Entry `(x, y)` of a table (for `0 ≤ x ≤ width`, `0 ≤ y ≤ height`) holds the sum over the
/// pixels with column `< x` and row `< y`, so the tables are one larger than the image in each
/// direction and any window sum is four look-ups.
///
/// ```
/// use mm_core::ImageView;
/// use mm_vision::integral::IntegralImage;
///
/// let pixels = [1u8, 2, 3, 4, 5, 6];
/// let view = ImageView::from_slice(&pixels, 3, 2, 1).unwrap();
/// let mut integral = IntegralImage::new();
/// integral.compute_into(view).unwrap();
/// let w = integral.window(1, 0, 2, 2).unwrap();
/// assert_eq!((w.count, w.sum, w.sum_sq), (4, 2 + 3 + 5 + 6, 4 + 9 + 25 + 36));
/// ```
#[derive(Clone, Debug, Default)]
pub struct IntegralImage {
    width: u32,
    height: u32,
    sum: Vec<u64>,
    sum_sq: Vec<u64>,
}

impl IntegralImage {
    /// Empty tables; [`IntegralImage::compute_into`] sizes them.
    pub fn new() -> Self {
        Self::default()
    }

    /// Tables of `view`, allocated for it.
    pub fn from_view(view: ImageView<'_, u8>) -> Result<Self, VisionError> {
        let mut integral = Self::new();
        integral.compute_into(view)?;
        Ok(integral)
    }

    /// Recomputes the tables for `view` (grey, possibly a strided sub-view). The buffers are
    /// reused, so a same-size image does not allocate.
    pub fn compute_into(&mut self, view: ImageView<'_, u8>) -> Result<(), VisionError> {
        require_grey(&view)?;
        let (w, h) = (view.width() as usize, view.height() as usize);
        let stride = w + 1;
        let len = stride * (h + 1);
        self.sum.resize(len, 0);
        self.sum_sq.resize(len, 0);
        // Row 0 of the tables is the empty prefix.
        self.sum[..stride].fill(0);
        self.sum_sq[..stride].fill(0);
        for y in 0..h {
            let (above, current) = self.sum.split_at_mut((y + 1) * stride);
            let (above_sq, current_sq) = self.sum_sq.split_at_mut((y + 1) * stride);
            let above = &above[y * stride..];
            let above_sq = &above_sq[y * stride..];
            let current = &mut current[..stride];
            let current_sq = &mut current_sq[..stride];
            current[0] = 0;
            current_sq[0] = 0;
            let (mut row_sum, mut row_sq) = (0u64, 0u64);
            for (x, &sample) in view.row(y as u32).iter().enumerate() {
                let s = u64::from(sample);
                row_sum += s;
                row_sq += s * s;
                current[x + 1] = above[x + 1] + row_sum;
                current_sq[x + 1] = above_sq[x + 1] + row_sq;
            }
        }
        self.width = view.width();
        self.height = view.height();
        Ok(())
    }

    /// Width of the image the tables were computed from.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height of the image the tables were computed from.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The table of sums, `(width + 1) × (height + 1)` entries, row-major.
    pub fn sum_table(&self) -> &[u64] {
        &self.sum
    }

    /// The table of sums of squares, laid out like [`IntegralImage::sum_table`].
    pub fn sum_sq_table(&self) -> &[u64] {
        &self.sum_sq
    }

    /// Sums over the `width × height` window with top-left pixel `(x, y)`; an error when the
    /// window is empty or does not lie inside the image.
    pub fn window(&self, x: u32, y: u32, width: u32, height: u32) -> Result<WindowSums, VisionError> {
        let fits = width > 0
            && height > 0
            && x.checked_add(width).is_some_and(|r| r <= self.width)
            && y.checked_add(height).is_some_and(|b| b <= self.height);
        if !fits {
            return Err(VisionError::Core(mm_core::CoreError::RoiOutOfBounds {
                x,
                y,
                width,
                height,
                image_width: self.width,
                image_height: self.height,
            }));
        }
        let stride = self.width as usize + 1;
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = (x0 + width as usize, y0 + height as usize);
        let corners =
            |t: &[u64]| t[y1 * stride + x1] + t[y0 * stride + x0] - t[y0 * stride + x1] - t[y1 * stride + x0];
        Ok(WindowSums {
            count: u64::from(width) * u64::from(height),
            sum: corners(&self.sum),
            sum_sq: corners(&self.sum_sq),
        })
    }
}

/// `Σ I` and `Σ I²` of a fixed `window_width × window_height` window at every position of an
/// image, one row of positions at a time.
///
/// [`SlidingWindowSums::start`] positions it at row 0; [`SlidingWindowSums::sums`] and
/// [`SlidingWindowSums::sums_sq`] hold the sums for the current row (entry `u` is the window
/// with top-left pixel `(u, row)`), and [`SlidingWindowSums::advance`] moves one row down by
/// adding the entering image row to the column sums and subtracting the leaving one. The sums are
/// exact integers stored as `f64` (exact below 2⁵³), the form the scoring arithmetic uses.
///
/// ```
/// use mm_core::ImageView;
/// use mm_vision::integral::SlidingWindowSums;
///
/// let pixels = [1u8, 2, 3, 4, 5, 6, 7, 8, 9];
/// let view = ImageView::from_slice(&pixels, 3, 3, 1).unwrap();
/// let mut sliding = SlidingWindowSums::new();
/// sliding.start(view, 2, 2).unwrap();
/// assert_eq!(sliding.sums(), &[12.0, 16.0]);
/// assert!(sliding.advance(view).unwrap());
/// assert_eq!(sliding.sums(), &[24.0, 28.0]);
/// assert!(!sliding.advance(view).unwrap());
/// ```
#[derive(Clone, Debug, Default)]
pub struct SlidingWindowSums {
    image_width: u32,
    image_height: u32,
    window_width: u32,
    window_height: u32,
    row: u32,
    column_sum: Vec<u64>,
    column_sum_sq: Vec<u64>,
    sums: Vec<f64>,
    sums_sq: Vec<f64>,
}

impl SlidingWindowSums {
    /// Empty state; [`SlidingWindowSums::start`] sizes the buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Starts a pass over `view` with a `window_width × window_height` window, at row 0.
    /// Buffers are reused: the same sizes do not allocate.
    pub fn start(
        &mut self,
        view: ImageView<'_, u8>,
        window_width: u32,
        window_height: u32,
    ) -> Result<(), VisionError> {
        require_grey(&view)?;
        if window_width == 0 || window_height == 0 {
            return Err(VisionError::EmptyTemplate);
        }
        if window_width > view.width() || window_height > view.height() {
            return Err(VisionError::TemplateTooLarge {
                template_width: window_width,
                template_height: window_height,
                image_width: view.width(),
                image_height: view.height(),
            });
        }
        let w = view.width() as usize;
        self.image_width = view.width();
        self.image_height = view.height();
        self.window_width = window_width;
        self.window_height = window_height;
        self.row = 0;
        self.column_sum.clear();
        self.column_sum.resize(w, 0);
        self.column_sum_sq.clear();
        self.column_sum_sq.resize(w, 0);
        for y in 0..window_height {
            for ((s, q), &sample) in self
                .column_sum
                .iter_mut()
                .zip(self.column_sum_sq.iter_mut())
                .zip(view.row(y))
            {
                let v = u64::from(sample);
                *s += v;
                *q += v * v;
            }
        }
        let positions = (view.width() - window_width + 1) as usize;
        self.sums.resize(positions, 0.0);
        self.sums_sq.resize(positions, 0.0);
        self.slide_row();
        Ok(())
    }

    /// Moves to the next row of positions; `false` (and no change) when the current row is the
    /// last. `view` must be the image given to [`SlidingWindowSums::start`].
    pub fn advance(&mut self, view: ImageView<'_, u8>) -> Result<bool, VisionError> {
        if view.width() != self.image_width || view.height() != self.image_height {
            return Err(VisionError::SizeMismatch {
                what: "the sliding window sums",
                width: view.width(),
                height: view.height(),
                expected_width: self.image_width,
                expected_height: self.image_height,
            });
        }
        if self.row + self.window_height >= self.image_height {
            return Ok(false);
        }
        let leaving = view.row(self.row);
        let entering = view.row(self.row + self.window_height);
        for (((s, q), &out), &inc) in self
            .column_sum
            .iter_mut()
            .zip(self.column_sum_sq.iter_mut())
            .zip(leaving)
            .zip(entering)
        {
            let (out, inc) = (u64::from(out), u64::from(inc));
            // The column sum includes the leaving sample, so the subtraction cannot underflow.
            *s = *s + inc - out;
            *q = *q + inc * inc - out * out;
        }
        self.row += 1;
        self.slide_row();
        Ok(true)
    }

    /// Row of positions the sums describe (the window's top row).
    pub fn row(&self) -> u32 {
        self.row
    }

    /// `Σ I` of the window at each column position of the current row.
    pub fn sums(&self) -> &[f64] {
        &self.sums
    }

    /// `Σ I²` of the window at each column position of the current row.
    pub fn sums_sq(&self) -> &[f64] {
        &self.sums_sq
    }

    /// Turns the column sums into window sums by a running sum across `window_width` columns.
    fn slide_row(&mut self) {
        let ww = self.window_width as usize;
        let mut s: u64 = self.column_sum[..ww].iter().sum();
        let mut q: u64 = self.column_sum_sq[..ww].iter().sum();
        let last = self.sums.len();
        self.sums[0] = s as f64;
        self.sums_sq[0] = q as f64;
        for u in 1..last {
            s = s + self.column_sum[u + ww - 1] - self.column_sum[u - 1];
            q = q + self.column_sum_sq[u + ww - 1] - self.column_sum_sq[u - 1];
            self.sums[u] = s as f64;
            self.sums_sq[u] = q as f64;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(pixels: &[u8], stride: usize, x: usize, y: usize, w: usize, h: usize) -> (u64, u64) {
        let (mut s, mut q) = (0u64, 0u64);
        for r in y..y + h {
            for c in x..x + w {
                let v = u64::from(pixels[r * stride + c]);
                s += v;
                q += v * v;
            }
        }
        (s, q)
    }

    fn pattern(w: usize, h: usize) -> Vec<u8> {
        (0..w * h).map(|i| ((i * 37 + i / w * 11) % 256) as u8).collect()
    }

    #[test]
    fn integral_windows_match_brute_force_on_a_strided_view() {
        let pixels = pattern(9, 7);
        let full = ImageView::from_slice(&pixels, 9, 7, 1).unwrap();
        let view = full.sub(2, 1, 6, 5).unwrap();
        let integral = IntegralImage::from_view(view).unwrap();
        assert_eq!((integral.width(), integral.height()), (6, 5));
        for (x, y, w, h) in [(0, 0, 6, 5), (1, 2, 3, 2), (5, 4, 1, 1), (0, 3, 6, 2)] {
            let got = integral.window(x, y, w, h).unwrap();
            let (s, q) = brute(&pixels, 9, 2 + x as usize, 1 + y as usize, w as usize, h as usize);
            assert_eq!((got.sum, got.sum_sq, got.count), (s, q, u64::from(w * h)));
        }
    }

    #[test]
    fn integral_rejects_windows_outside_and_keeps_its_buffers() {
        let pixels = pattern(8, 8);
        let view = ImageView::from_slice(&pixels, 8, 8, 1).unwrap();
        let mut integral = IntegralImage::from_view(view).unwrap();
        assert!(integral.window(7, 0, 2, 1).is_err());
        assert!(integral.window(0, 0, 0, 1).is_err());
        assert!(integral.window(u32::MAX, 0, 2, 1).is_err());
        let ptr = integral.sum_table().as_ptr();
        integral.compute_into(view).unwrap();
        assert_eq!(ptr, integral.sum_table().as_ptr());
    }

    #[test]
    fn exact_at_full_hd_extremes() {
        let pixels = vec![255u8; 1920 * 1200];
        let view = ImageView::from_slice(&pixels, 1920, 1200, 1).unwrap();
        let integral = IntegralImage::from_view(view).unwrap();
        let all = integral.window(0, 0, 1920, 1200).unwrap();
        assert_eq!(all.sum, 1920 * 1200 * 255);
        assert_eq!(all.sum_sq, 1920 * 1200 * 255 * 255);
        assert_eq!(all.variance(), 0.0);
        assert_eq!(all.mean(), 255.0);
    }

    #[test]
    fn variance_of_a_known_window() {
        let sums = WindowSums {
            count: 4,
            sum: 1 + 2 + 3 + 4,
            sum_sq: 1 + 4 + 9 + 16,
        };
        assert!((sums.variance() - 1.25).abs() < 1e-12);
        assert_eq!(sums.mean(), 2.5);
    }

    #[test]
    fn sliding_sums_match_the_integral_image() {
        let pixels = pattern(23, 17);
        let full = ImageView::from_slice(&pixels, 23, 17, 1).unwrap();
        let view = full.sub(3, 2, 19, 14).unwrap();
        let integral = IntegralImage::from_view(view).unwrap();
        let mut sliding = SlidingWindowSums::new();
        let (ww, wh) = (5, 4);
        sliding.start(view, ww, wh).unwrap();
        let mut rows = 0;
        loop {
            let v = sliding.row();
            for u in 0..sliding.sums().len() as u32 {
                let want = integral.window(u, v, ww, wh).unwrap();
                assert_eq!(sliding.sums()[u as usize], want.sum as f64);
                assert_eq!(sliding.sums_sq()[u as usize], want.sum_sq as f64);
            }
            rows += 1;
            if !sliding.advance(view).unwrap() {
                break;
            }
        }
        assert_eq!(rows, 14 - wh + 1);
    }

    #[test]
    fn sliding_sums_reject_bad_windows() {
        let pixels = pattern(6, 6);
        let view = ImageView::from_slice(&pixels, 6, 6, 1).unwrap();
        let mut sliding = SlidingWindowSums::new();
        assert!(matches!(
            sliding.start(view, 7, 2),
            Err(VisionError::TemplateTooLarge { .. })
        ));
        assert!(matches!(
            sliding.start(view, 0, 2),
            Err(VisionError::EmptyTemplate)
        ));
        sliding.start(view, 2, 2).unwrap();
        let other = ImageView::from_slice(&pixels[..30], 5, 6, 1).unwrap();
        assert!(matches!(
            sliding.advance(other),
            Err(VisionError::SizeMismatch { .. })
        ));
    }
}
