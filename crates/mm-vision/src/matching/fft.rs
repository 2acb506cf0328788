//! FFT cross-correlation with cached template spectra, and full exact score maps from it.

use std::sync::Arc;

use mm_core::ImageView;
use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use rustfft::{Fft, FftPlanner};

use super::exact::score_row;
use super::template::TemplateLevel;
use super::{Method, PixelOffset, ScoreMap};
use crate::error::VisionError;
use crate::integral::SlidingWindowSums;

/// Rows handled together by the FFT's row/column transposes: 8 complex `f64` are two cache
/// lines, so each column is written in whole lines.
const TRANSPOSE_BLOCK: usize = 8;

/// Most FFT set-ups (plans, buffers and a template spectrum) a [`Matcher`] keeps; enough for the
/// full frame and a tracking window at full and coarse resolution.
///
/// [`Matcher`]: super::Matcher
const MAX_FFT_SLOTS: usize = 4;

/// Adding and subtracting 1.5·2⁵² rounds an `f64` below 2⁵¹ in magnitude to the nearest
/// integer, without the library call `f64::round` costs on baseline x86-64.
const ROUND_TO_INTEGER: f64 = 6_755_399_441_055_744.0;

/// Which template spectrum an FFT slot holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct SpectrumKey {
    pub(super) template_id: u64,
    pub(super) level: usize,
    pub(super) fft_width: usize,
    pub(super) fft_height: usize,
}

/// Plans, buffers and one template's spectrum for correlating images of up to
/// `fft_width × fft_height` pixels.
///
/// The 2-D real FFT is a real FFT of each row followed by complex FFTs of the columns; the
/// spectrum is kept transposed (column-major) so that column FFTs run on contiguous memory,
/// and only two transposes (rows → columns, and back) are needed per correlation.
pub(super) struct FftCorrelator {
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
pub(super) struct FftCache {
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
    pub(super) fn new() -> Self {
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
pub(super) fn fill_exact_map(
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matching::exact::window_dot;
    use crate::matching::tests::textured;
    use crate::matching::{Matcher, ScoreMap, SearchWindow, Template};
    use mm_core::Point2;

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
}
