//! Image pyramids by 2× box downsampling, with buffers reused from frame to frame.
//!
//! Level `k + 1` averages each 2×2 block of level `k` (rounding to nearest): pixel `(i, j)` of
//! level `k + 1` is `(a + b + c + d + 2) / 4` of pixels `(2i, 2j)`, `(2i + 1, 2j)`, `(2i, 2j + 1)`
//! and `(2i + 1, 2j + 1)`. Sizes halve rounding down, so an odd last column or row is dropped.
//! Pixel `x_k` of level `k` covers level-0 pixels `2^k·x_k … 2^k·x_k + 2^k − 1`; its centre is at
//! level-0 coordinate `2^k·x_k + (2^k − 1)/2`.
//!
//! The 2×2 box is the cheapest low-pass that keeps the levels aligned on one grid; coarse-to-fine
//! template matching ([`crate::matching`]) only ranks candidates on the coarse levels and
//! rescores them exactly at full resolution, so the box's weaker anti-aliasing costs nothing in
//! the result.

use mm_core::ImageView;

use crate::error::VisionError;
use crate::integral::require_grey;

/// The most coarse levels a [`Pyramid`] builds (a 1920×1200 frame is 7×4 pixels at level 8).
pub const MAX_COARSE_LEVELS: usize = 8;

/// Width and height of the 2× box-downsampled image of a `width × height` image (rounded down).
pub const fn downsampled_size(width: u32, height: u32) -> (u32, u32) {
    (width / 2, height / 2)
}

/// Averages each 2×2 block of `src` into `dst` (row-major, `width/2 × height/2`, resized to
/// fit without reallocating when it is large enough); returns the new size. An error when `src`
/// has fewer than 2 columns or rows.
pub fn downsample_2x_into(src: ImageView<'_, u8>, dst: &mut Vec<u8>) -> Result<(u32, u32), VisionError> {
    require_grey(&src)?;
    let (dw, dh) = downsampled_size(src.width(), src.height());
    if dw == 0 || dh == 0 {
        return Err(VisionError::InvalidParameter {
            name: "image size for 2x downsampling",
            value: f64::from(src.width().min(src.height())),
            reason: "needs at least 2 columns and 2 rows",
        });
    }
    let out_width = dw as usize;
    dst.resize(out_width * dh as usize, 0);
    for (y, out_row) in dst.chunks_exact_mut(out_width).enumerate() {
        let top = &src.row(2 * y as u32)[..2 * out_width];
        let bottom = &src.row(2 * y as u32 + 1)[..2 * out_width];
        for ((out, a), b) in out_row
            .iter_mut()
            .zip(top.chunks_exact(2))
            .zip(bottom.chunks_exact(2))
        {
            let block = u16::from(a[0]) + u16::from(a[1]) + u16::from(b[0]) + u16::from(b[1]);
            // + 2 rounds the mean of four to nearest; the result is at most 255.
            *out = ((block + 2) >> 2) as u8;
        }
    }
    Ok((dw, dh))
}

/// One coarse level: a contiguous 8-bit grey image.
#[derive(Clone, Debug, Default)]
struct Level {
    width: u32,
    height: u32,
    pixels: Vec<u8>,
}

/// Coarse levels `1 ..= n` of an image; level 0 is the source itself, which is not copied.
///
/// Reuse one `Pyramid` across frames: [`Pyramid::compute_into`] refills its buffers and only
/// allocates when a level grows.
///
/// ```
/// use mm_core::ImageView;
/// use mm_vision::pyramid::Pyramid;
///
/// let pixels: Vec<u8> = (0..64).map(|i| (i * 4) as u8).collect();
/// let view = ImageView::from_slice(&pixels, 8, 8, 1).unwrap();
/// let mut pyramid = Pyramid::new();
/// pyramid.compute_into(view, 2).unwrap();
/// let level2 = pyramid.level(2).unwrap();
/// assert_eq!((level2.width(), level2.height()), (2, 2));
/// ```
#[derive(Clone, Debug, Default)]
pub struct Pyramid {
    levels: Vec<Level>,
    built: usize,
}

impl Pyramid {
    /// No levels yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Builds levels `1 ..= coarse_levels` of `view` (grey, possibly strided). An error when
    /// `coarse_levels` exceeds [`MAX_COARSE_LEVELS`] or a level would have no pixels.
    pub fn compute_into(&mut self, view: ImageView<'_, u8>, coarse_levels: usize) -> Result<(), VisionError> {
        if coarse_levels > MAX_COARSE_LEVELS {
            return Err(VisionError::InvalidParameter {
                name: "coarse_levels",
                value: coarse_levels as f64,
                reason: "at most MAX_COARSE_LEVELS (8)",
            });
        }
        self.built = 0;
        if self.levels.len() < coarse_levels {
            self.levels.resize_with(coarse_levels, Level::default);
        }
        for k in 0..coarse_levels {
            let (done, rest) = self.levels.split_at_mut(k);
            let target = &mut rest[0];
            let (w, h) = match done.last() {
                None => downsample_2x_into(view, &mut target.pixels)?,
                Some(finer) => {
                    let src = ImageView::from_slice(&finer.pixels, finer.width, finer.height, 1)?;
                    downsample_2x_into(src, &mut target.pixels)?
                }
            };
            target.width = w;
            target.height = h;
            self.built = k + 1;
        }
        Ok(())
    }

    /// Number of coarse levels built by the last [`Pyramid::compute_into`].
    pub fn coarse_levels(&self) -> usize {
        self.built
    }

    /// Level `k` (`1 ..= coarse_levels`), or `None` outside that range.
    pub fn level(&self, k: usize) -> Option<ImageView<'_, u8>> {
        if k == 0 || k > self.built {
            return None;
        }
        let level = &self.levels[k - 1];
        ImageView::from_slice(&level.pixels, level.width, level.height, 1).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_average_rounds_to_nearest_and_drops_odd_edges() {
        #[rustfmt::skip]
        let pixels = [
            0u8, 1, 10, 10, 99,
            1,   1, 10, 11, 99,
            200, 0, 255, 255, 99,
            7,   7, 7,   7,   7,
            // The odd last column (99, 99, 99, 7) is dropped.
        ];
        let view = ImageView::from_slice(&pixels, 5, 4, 1).unwrap();
        let mut out = Vec::new();
        let (w, h) = downsample_2x_into(view, &mut out).unwrap();
        assert_eq!((w, h), (2, 2));
        // (0+1+1+1+2)/4 = 1, (10+10+10+11+2)/4 = 10, (200+0+7+7+2)/4 = 54, (255*2+7*2+2)/4 = 131
        assert_eq!(out, vec![1, 10, 54, 131]);
    }

    #[test]
    fn pyramid_levels_of_a_strided_view() {
        let pixels: Vec<u8> = (0..20 * 12).map(|i| (i % 251) as u8).collect();
        let full = ImageView::from_slice(&pixels, 20, 12, 1).unwrap();
        let view = full.sub(2, 2, 16, 8).unwrap();
        let mut pyramid = Pyramid::new();
        pyramid.compute_into(view, 3).unwrap();
        assert_eq!(pyramid.coarse_levels(), 3);
        let sizes: Vec<(u32, u32)> = (1..=3)
            .map(|k| {
                let l = pyramid.level(k).unwrap();
                (l.width(), l.height())
            })
            .collect();
        assert_eq!(sizes, vec![(8, 4), (4, 2), (2, 1)]);
        assert!(pyramid.level(0).is_none());
        assert!(pyramid.level(4).is_none());
        // Level 1 pixel (0, 0) averages view pixels (0..2, 0..2) = full (2..4, 2..4).
        let want = (u16::from(pixels[42])
            + u16::from(pixels[43])
            + u16::from(pixels[62])
            + u16::from(pixels[63])
            + 2)
            / 4;
        assert_eq!(u16::from(pyramid.level(1).unwrap().row(0)[0]), want);
    }

    #[test]
    fn too_many_levels_is_an_error_not_a_panic() {
        let pixels = [0u8; 16];
        let view = ImageView::from_slice(&pixels, 4, 4, 1).unwrap();
        let mut pyramid = Pyramid::new();
        assert!(pyramid.compute_into(view, 3).is_err());
        assert!(pyramid.compute_into(view, MAX_COARSE_LEVELS + 1).is_err());
        pyramid.compute_into(view, 2).unwrap();
        assert_eq!(pyramid.level(2).unwrap().width(), 1);
    }

    #[test]
    fn rebuilding_the_same_size_keeps_the_buffers() {
        let pixels = vec![9u8; 64 * 64];
        let view = ImageView::from_slice(&pixels, 64, 64, 1).unwrap();
        let mut pyramid = Pyramid::new();
        pyramid.compute_into(view, 2).unwrap();
        let ptr = pyramid.level(1).unwrap().row(0).as_ptr();
        pyramid.compute_into(view, 2).unwrap();
        assert_eq!(ptr, pyramid.level(1).unwrap().row(0).as_ptr());
    }
}
