//! Templates: the pixels, their exact sums and the coarse pyramid levels the search uses.

use std::sync::atomic::{AtomicU64, Ordering};

use mm_core::{ImageView, Px, Vector2};

use super::{Method, MAX_SEARCH_LEVEL, MAX_TEMPLATE_PIXELS, MAX_TEMPLATE_SIDE, MIN_COARSE_TEMPLATE_SIDE};
use crate::error::VisionError;
use crate::integral::require_grey;
use crate::pyramid::downsample_2x_into;

static NEXT_TEMPLATE_ID: AtomicU64 = AtomicU64::new(1);

/// Exact sums of one template level, as `f64` (integers, exact below 2⁵³).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct TemplateStats {
    /// `n`, the pixel count.
    pub(super) count: f64,
    /// `A = Σ T`.
    pub(super) sum: f64,
    /// `B = Σ T²`.
    pub(super) sum_sq: f64,
    /// `n·B − A²` = n² × variance.
    pub(super) spread: f64,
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
pub(super) struct TemplateLevel {
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) pixels: Vec<u8>,
    /// The same samples widened to `i16`, the operand width of [`window_dot`].
    ///
    /// [`window_dot`]: super::exact::window_dot
    pub(super) wide: Vec<i16>,
    pub(super) stats: TemplateStats,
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

    pub(super) fn view(&self) -> Result<ImageView<'_, u8>, VisionError> {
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
///
/// [`Matcher`]: super::Matcher
#[derive(Clone, Debug)]
pub struct Template {
    pub(super) id: u64,
    pub(super) levels: Vec<TemplateLevel>,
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

    pub(super) fn base(&self) -> &TemplateLevel {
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
    pub(super) fn check_method(&self, method: Method) -> Result<(), VisionError> {
        if method == Method::CcoeffNormed && self.base().stats.spread <= 0.0 {
            return Err(VisionError::ConstantTemplate {
                variance: self.variance(),
            });
        }
        Ok(())
    }
}
