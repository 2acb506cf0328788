//! Closed polygons: area, perimeter, centroid, even resampling, distance between contours.

use mm_core::{Point2, Px};

/// Area enclosed by the closed polygon (absolute shoelace), px².
pub fn area(points: &[Point2<Px>]) -> f64 {
    let n = points.len();
    let twice: f64 = (0..n)
        .map(|i| {
            let (a, b) = (points[i], points[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum();
    0.5 * twice.abs()
}

/// Length of the closed polygon, px.
pub fn perimeter(points: &[Point2<Px>]) -> f64 {
    let n = points.len();
    (0..n).map(|i| points[i].distance(&points[(i + 1) % n])).sum()
}

/// Mean of the vertices (`None` for no vertex).
pub fn vertex_mean(points: &[Point2<Px>]) -> Option<Point2<Px>> {
    let n = points.len() as f64;
    (!points.is_empty()).then(|| {
        let (sx, sy) = points.iter().fold((0.0, 0.0), |(x, y), p| (x + p.x, y + p.y));
        Point2::new(sx / n, sy / n)
    })
}

/// Resamples the closed polygon `points` to vertices evenly spaced along it, about
/// `spacing_px` apart (their count `round(perimeter / spacing)`, clamped to
/// `min_points..=max_points`), into `out`, starting at the first vertex.
pub fn resample_closed(
    points: &[Point2<Px>],
    spacing_px: f64,
    min_points: usize,
    max_points: usize,
    out: &mut Vec<Point2<Px>>,
) {
    out.clear();
    let n = points.len();
    let length = perimeter(points);
    if n < 2 || !(length > 0.0 && spacing_px > 0.0) {
        out.extend_from_slice(points);
        return;
    }
    let count =
        ((length / spacing_px).round() as usize).clamp(min_points.max(1), max_points.max(min_points.max(1)));
    let step = length / count as f64;
    let (mut seg, mut seg_start) = (0usize, 0.0f64);
    let mut seg_len = points[0].distance(&points[1 % n]);
    for k in 0..count {
        let target = k as f64 * step;
        while seg_start + seg_len < target && seg + 1 < n {
            seg_start += seg_len;
            seg += 1;
            seg_len = points[seg].distance(&points[(seg + 1) % n]);
        }
        let (a, b) = (points[seg], points[(seg + 1) % n]);
        let t = if seg_len > 0.0 {
            ((target - seg_start) / seg_len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(Point2::new(a.x + t * (b.x - a.x), a.y + t * (b.y - a.y)));
    }
}

/// Distance from `p` to the closed polygon's edges (one implementation for the workspace:
/// `mm_core::distance_to_polygon`).
pub use mm_core::distance_to_polygon;

/// Mean distance of the `points` to the closed `polygon` (e.g. a snake against the true
/// membrane), px; NaN for no point.
pub fn mean_distance_to_polygon(points: &[Point2<Px>], polygon: &[Point2<Px>]) -> f64 {
    points
        .iter()
        .map(|&p| distance_to_polygon(p, polygon))
        .sum::<f64>()
        / points.len() as f64
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn square_measures_and_resamples() {
        let sq = [
            Point2::new(0.0, 0.0),
            Point2::new(10.0, 0.0),
            Point2::new(10.0, 10.0),
            Point2::new(0.0, 10.0),
        ];
        assert_eq!(area(&sq), 100.0);
        assert_eq!(perimeter(&sq), 40.0);
        assert_eq!(vertex_mean(&sq), Some(Point2::new(5.0, 5.0)));
        let mut out = Vec::new();
        resample_closed(&sq, 3.0, 5, 1000, &mut out);
        assert_eq!(out.len(), 13);
        for w in out.windows(2) {
            let d = w[0].distance(&w[1]);
            // Around a corner the chord is shorter than the arc step.
            assert!(d <= 40.0 / 13.0 + 1e-9 && d > 2.0, "{d}");
        }
        assert!(out.iter().all(|&p| distance_to_polygon(p, &sq) < 1e-9));
        assert!((distance_to_polygon(Point2::new(5.0, 12.0), &sq) - 2.0).abs() < 1e-12);
        assert!((mean_distance_to_polygon(&[Point2::new(5.0, 5.0)], &sq) - 5.0).abs() < 1e-12);
    }
}
