//! Closed polylines: area, length, uniform resampling, scanline crossings.
//!
//! A closed polyline is a slice of vertices whose last vertex connects back to the first (the
//! first is not repeated unless said so).

use mm_core::{Point2, Px};

/// Shoelace area in image coordinates: positive when the polyline runs clockwise on screen
/// (x right, y down).
pub fn signed_area(polygon: &[Point2<Px>]) -> f64 {
    let n = polygon.len();
    let twice: f64 = (0..n)
        .map(|i| {
            let (a, b) = (polygon[i], polygon[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum();
    0.5 * twice
}

/// Length of the closed polyline, including the closing edge.
pub fn closed_length(polygon: &[Point2<Px>]) -> f64 {
    let n = polygon.len();
    (0..n).map(|i| polygon[i].distance(&polygon[(i + 1) % n])).sum()
}

/// `count` points at equal arc-length spacing along the closed polyline, the first at its first
/// vertex (Algorithm 1, `Sample`). Empty when the polyline has no length.
pub fn resample_closed(polygon: &[Point2<Px>], count: usize) -> Vec<Point2<Px>> {
    let n = polygon.len();
    let total = closed_length(polygon);
    if n < 2 || count == 0 || total.is_nan() || total <= 0.0 {
        return Vec::new();
    }
    let step = total / count as f64;
    let mut out = Vec::with_capacity(count);
    let mut edge = 0;
    let mut edge_start = 0.0;
    for k in 0..count {
        let target = k as f64 * step;
        loop {
            let len = polygon[edge].distance(&polygon[(edge + 1) % n]);
            if target <= edge_start + len || edge + 1 == n {
                let t = if len > 0.0 {
                    ((target - edge_start) / len).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (a, b) = (polygon[edge], polygon[(edge + 1) % n]);
                out.push(a + (b - a) * t);
                break;
            }
            edge_start += len;
            edge += 1;
        }
    }
    out
}

/// Whether `p` lies inside the closed polyline (even–odd rule).
pub fn contains(polygon: &[Point2<Px>], p: Point2<Px>) -> bool {
    let n = polygon.len();
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if x > p.x {
                inside = !inside;
            }
        }
    }
    inside
}

/// For every pixel row `y0 ..= y1`, the sorted x at which the closed polyline crosses the row's
/// centre line (even–odd: inside between crossings 0–1, 2–3, …).
pub(crate) fn row_crossings(polygon: &[Point2<Px>], y0: i64, y1: i64) -> Vec<Vec<f64>> {
    let rows = (y1 - y0 + 1).max(0) as usize;
    let mut crossings = vec![Vec::new(); rows];
    let n = polygon.len();
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        let (lo, hi) = if a.y <= b.y { (a.y, b.y) } else { (b.y, a.y) };
        // Rows y with lo < y ≤ hi … half-open so a vertex on a row counts once.
        let first = (lo.floor() as i64 + 1).max(y0);
        let last = (hi.floor() as i64).min(y1);
        for y in first..=last {
            let yf = y as f64;
            if yf <= lo || yf > hi {
                continue;
            }
            let x = a.x + (yf - a.y) / (b.y - a.y) * (b.x - a.x);
            crossings[(y - y0) as usize].push(x);
        }
    }
    for row in &mut crossings {
        row.sort_by(f64::total_cmp);
    }
    crossings
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Vec<Point2<Px>> {
        vec![
            Point2::new(0.0, 0.0),
            Point2::new(4.0, 0.0),
            Point2::new(4.0, 4.0),
            Point2::new(0.0, 4.0),
        ]
    }

    #[test]
    fn area_sign_is_clockwise_on_screen() {
        assert_eq!(signed_area(&square()), 16.0);
        let mut ccw = square();
        ccw.reverse();
        assert_eq!(signed_area(&ccw), -16.0);
    }

    #[test]
    fn resampling_a_square_keeps_corners_at_multiples_of_its_side() {
        let r = resample_closed(&square(), 8);
        assert_eq!(r.len(), 8);
        assert_eq!(r[2], Point2::new(4.0, 0.0));
        assert_eq!(r[5], Point2::new(2.0, 4.0));
        assert!(resample_closed(&[Point2::new(1.0, 1.0)], 4).is_empty());
    }

    #[test]
    fn crossings_agree_with_containment() {
        let sq = square();
        let rows = row_crossings(&sq, -1, 5);
        assert!(rows[0].is_empty());
        assert_eq!(rows[3], vec![0.0, 4.0]);
        assert!(contains(&sq, Point2::new(2.0, 2.0)));
        assert!(!contains(&sq, Point2::new(5.0, 2.0)));
    }
}
