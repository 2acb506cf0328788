//! Score maps, their peak and the sub-pixel refinement of a peak.

use mm_core::Point2;

use super::{Match, Method, PixelOffset};

/// Largest sub-pixel correction, per axis.
const MAX_SUBPIXEL_SHIFT: f64 = 0.5;

/// A map of scores, one per template placement, reused from call to call.
///
/// Entry `(i, j)` (column `i`, row `j`) is the template with its top-left pixel at
/// `origin + (i, j)` in the frame; for a full frame the origin is `(0, 0)` and the map is
/// `(W − w + 1) × (H − h + 1)`, as OpenCV's `matchTemplate` result.
#[derive(Clone, Debug)]
pub struct ScoreMap {
    method: Method,
    pub(super) width: u32,
    pub(super) height: u32,
    origin: PixelOffset,
    template_width: u32,
    template_height: u32,
    pub(super) scores: Vec<f32>,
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

    pub(super) fn reset(
        &mut self,
        method: Method,
        width: u32,
        height: u32,
        origin: PixelOffset,
        template: (u32, u32),
    ) {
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

    pub(super) fn rank(&self, x: u32, y: u32) -> Option<Rank> {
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
    pub(super) fn argbest(&self) -> Option<(u32, u32)> {
        let w = self.width as usize;
        if self.scores.is_empty() {
            return None;
        }
        // Two passes, both cheap: the best value by a lane-parallel maximum (it vectorises,
        // where a running arg-max does not), then the first position holding it, so equal
        // scores still resolve to the first in row-major order.
        const LANES: usize = 16;
        let method = self.method;
        let mut lanes = [f32::NEG_INFINITY; LANES];
        let mut chunks = self.scores.chunks_exact(LANES);
        for chunk in &mut chunks {
            for (lane, &s) in lanes.iter_mut().zip(chunk) {
                *lane = lane.max(method.goodness(s));
            }
        }
        let best = chunks
            .remainder()
            .iter()
            .fold(lanes.into_iter().fold(f32::NEG_INFINITY, f32::max), |m, &s| {
                m.max(method.goodness(s))
            });
        let best_index = self
            .scores
            .iter()
            .position(|&s| method.goodness(s) == best)
            .unwrap_or(0);
        Some(((best_index % w) as u32, (best_index / w) as u32))
    }
}

/// A total order on placements, shared by map peaks and the coarse-to-fine search so that both
/// pick the same one: the `f32` score first (as stored in a map), then the earlier position in
/// row-major order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Rank {
    goodness: f32,
    raster: u64,
}

impl Rank {
    pub(super) fn new(method: Method, score: f32, x: u32, y: u32, map_width: u32) -> Self {
        Self {
            goodness: method.goodness(score),
            raster: u64::from(y) * u64::from(map_width) + u64::from(x),
        }
    }

    pub(super) fn beats(&self, other: &Rank) -> bool {
        self.goodness > other.goodness || (self.goodness == other.goodness && self.raster < other.raster)
    }
}

pub(super) fn make_match(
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matching::{Matcher, Template};
    use mm_core::ImageView;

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
}
