//! Search windows and their clipping to the frame.

use mm_core::{ImageView, Point2, Px};

use super::PixelOffset;
use crate::error::VisionError;

/// Largest magnitude accepted for a window centre, in pixels: far beyond any sensor, and small
/// enough to convert to an integer exactly.
const MAX_WINDOW_COORDINATE: f64 = 1e12;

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
pub(super) struct ClippedWindow {
    pub(super) x: u32,
    pub(super) y: u32,
    pub(super) width: u32,
    pub(super) height: u32,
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
    pub(super) fn clip(&self, frame_width: u32, frame_height: u32) -> Result<ClippedWindow, VisionError> {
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

/// A search window clipped to the frame, as a view, with the FFT size that serves it.
pub(super) struct WindowArea<'a> {
    pub(super) view: ImageView<'a, u8>,
    pub(super) origin: PixelOffset,
    pub(super) fft_size: (usize, usize),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matching::tests::textured;
    use crate::matching::{Matcher, Method, ScoreMap, Template};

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
