//! Distances from a point to segments, polylines and polygons, in any one space.
//!
//! One implementation for every caller: path errors against planned cutting paths (µm or px),
//! tracking errors against a tool's true trajectory, contours against a true membrane.

use crate::units::{Point2, Space};

/// Distance from `p` to the segment `a`–`b` (to `a` when the segment is a point).
pub fn distance_to_segment<S: Space>(p: Point2<S>, a: Point2<S>, b: Point2<S>) -> f64 {
    let ab = b - a;
    let len2 = ab.dot(&ab);
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.distance(&(a + ab * t))
}

/// Distance from `p` to the open polyline `path` (its nearest segment); the distance to the
/// point itself for a one-point path, NaN for an empty one.
pub fn distance_to_polyline<S: Space>(p: Point2<S>, path: &[Point2<S>]) -> f64 {
    match path {
        [] => f64::NAN,
        [only] => p.distance(only),
        _ => path
            .windows(2)
            .map(|w| distance_to_segment(p, w[0], w[1]))
            .fold(f64::INFINITY, f64::min),
    }
}

/// Distance from `p` to the closed polygon `polygon` (its edges, the last vertex joined to the
/// first); NaN for an empty one.
pub fn distance_to_polygon<S: Space>(p: Point2<S>, polygon: &[Point2<S>]) -> f64 {
    let n = polygon.len();
    if n == 0 {
        return f64::NAN;
    }
    (0..n)
        .map(|i| distance_to_segment(p, polygon[i], polygon[(i + 1) % n]))
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::Px;

    fn p(x: f64, y: f64) -> Point2<Px> {
        Point2::new(x, y)
    }

    #[test]
    fn distances_to_segments_polylines_and_polygons() {
        assert_eq!(distance_to_segment(p(5.0, 3.0), p(0.0, 0.0), p(10.0, 0.0)), 3.0);
        assert_eq!(distance_to_segment(p(-3.0, 4.0), p(0.0, 0.0), p(10.0, 0.0)), 5.0);
        assert_eq!(distance_to_segment(p(3.0, 4.0), p(0.0, 0.0), p(0.0, 0.0)), 5.0);
        let square = [p(0.0, 0.0), p(10.0, 0.0), p(10.0, 10.0), p(0.0, 10.0)];
        // Open: the closing edge is missing; closed: it is there.
        assert_eq!(distance_to_polyline(p(-1.0, 5.0), &square), 1.0_f64.hypot(5.0));
        assert_eq!(distance_to_polygon(p(-1.0, 5.0), &square), 1.0);
        assert_eq!(distance_to_polygon(p(5.0, 5.0), &square), 5.0);
        assert!(distance_to_polygon(p(0.0, 0.0), &[]).is_nan());
        assert_eq!(distance_to_polyline(p(3.0, 4.0), &[p(0.0, 0.0)]), 5.0);
    }
}
