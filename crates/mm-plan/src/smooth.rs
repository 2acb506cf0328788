//! Smoothing: closed uniform cubic B-splines, evaluated segment by segment as cubic Bézier
//! curves (paper eq. 11–13).
//!
//! The paper smooths the uniformly resampled outline with one Bézier curve of degree `n`
//! through all `n + 1` control points (eq. 11). For a closed cutting path that global curve does
//! not close smoothly, and every control point moves the whole curve, pulling it far inside its
//! control polygon (towards the cell) when `n` is large. A closed uniform cubic B-spline is the
//! local form of the same idea: each of its `n` segments is a cubic Bézier curve (eq. 11 with
//! `n = 3`, Bernstein basis eq. 12, evaluated by the de Casteljau recursion eq. 13) whose
//! control points are fixed blends of four consecutive B-spline control points. It closes with
//! continuous curvature (C²), stays within a known small distance of its control polygon, and
//! its curvature is available in closed form, which is what the turning-radius guarantee and
//! the verifier need.
//!
//! Mask paths use the spline as an *approximating* curve through the resampled outline: each
//! segment lies in the convex hull of its four control points, so it never overshoots (an
//! interpolating spline can, and amplifies the outline's sampling noise three-fold in
//! curvature); it sits inside a convex arc of radius `R` by about `h²/(6R)` for control spacing
//! `h`, which the offset adds back. Manual mode interpolates the clicks
//! ([`ClosedBSpline::interpolating`]), as the paper does, to describe the cell's outline.

use mm_core::{Point2, Px, Vector2};

/// Gauss–Seidel sweeps for [`ClosedBSpline::interpolating`]; each sweep at least halves the
/// error of the diagonally dominant (1, 4, 1)/6 system.
const INTERPOLATION_SWEEPS: usize = 60;

/// Bernstein polynomial `B_{i,n}(t) = C(n, i) tⁱ (1 − t)ⁿ⁻ⁱ` (eq. 12).
pub fn bernstein(i: usize, n: usize, t: f64) -> f64 {
    if i > n {
        return 0.0;
    }
    let binomial = (0..i).fold(1.0, |c, k| c * (n - k) as f64 / (k + 1) as f64);
    binomial * t.powi(i as i32) * (1.0 - t).powi((n - i) as i32)
}

/// A point of the Bézier curve of `control` at `t` (eq. 11), by the de Casteljau recursion that
/// follows from eq. 13: `B_{i,n} = (1 − t)·B_{i,n−1} + t·B_{i−1,n−1}`.
pub fn bezier_point(control: &[Point2<Px>; 4], t: f64) -> Point2<Px> {
    let lerp = |a: Point2<Px>, b: Point2<Px>| a + (b - a) * t;
    let (a, b, c) = (
        lerp(control[0], control[1]),
        lerp(control[1], control[2]),
        lerp(control[2], control[3]),
    );
    let (d, e) = (lerp(a, b), lerp(b, c));
    lerp(d, e)
}

/// The point and signed curvature (`|C′ × C″| / |C′|³` with sign, eq. 11 differentiated) of a
/// cubic Bézier segment at `t`.
pub fn bezier_point_and_curvature(control: &[Point2<Px>; 4], t: f64) -> (Point2<Px>, f64) {
    let d = [
        control[1] - control[0],
        control[2] - control[1],
        control[3] - control[2],
    ];
    let first = (d[0] * bernstein(0, 2, t) + d[1] * bernstein(1, 2, t) + d[2] * bernstein(2, 2, t)) * 3.0;
    let second = ((d[1] - d[0]) * (1.0 - t) + (d[2] - d[1]) * t) * 6.0;
    let speed = first.norm();
    let curvature = if speed == 0.0 {
        f64::INFINITY
    } else {
        first.cross(&second) / (speed * speed * speed)
    };
    (bezier_point(control, t), curvature)
}

/// A closed uniform cubic B-spline: segment `i` (parameter `u ∈ [i, i + 1)`) is shaped by
/// control points `i − 1 … i + 2` (indices wrap).
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedBSpline {
    control: Vec<Point2<Px>>,
}

impl ClosedBSpline {
    /// Fewest control points of a closed cubic spline.
    pub const MIN_CONTROL_POINTS: usize = 4;

    /// The spline of `control`; `None` with fewer than four points or a non-finite one.
    pub fn new(control: Vec<Point2<Px>>) -> Option<Self> {
        (control.len() >= Self::MIN_CONTROL_POINTS && control.iter().all(|p| p.is_finite()))
            .then_some(Self { control })
    }

    /// The closed spline that passes through `points` (at `u = 0, 1, 2, …`): solves
    /// `(C[i−1] + 4·C[i] + C[i+1]) / 6 = points[i]` for the control points `C` (spline
    /// interpolation, for clicked outlines).
    pub fn interpolating(points: &[Point2<Px>]) -> Option<Self> {
        let n = points.len();
        if n < Self::MIN_CONTROL_POINTS || !points.iter().all(|p| p.is_finite()) {
            return None;
        }
        let mut c = points.to_vec();
        for _ in 0..INTERPOLATION_SWEEPS {
            for i in 0..n {
                let (prev, next) = (c[(i + n - 1) % n], c[(i + 1) % n]);
                c[i] = Point2::new(
                    (6.0 * points[i].x - prev.x - next.x) / 4.0,
                    (6.0 * points[i].y - prev.y - next.y) / 4.0,
                );
            }
        }
        Self::new(c)
    }

    /// The control points.
    pub fn control_points(&self) -> &[Point2<Px>] {
        &self.control
    }

    /// Number of segments (equal to the number of control points); `u` runs over `[0, n)`.
    pub fn segment_count(&self) -> usize {
        self.control.len()
    }

    /// Bézier control points of segment `i` (from the B-spline control points `i − 1 … i + 2`).
    pub fn bezier(&self, segment: usize) -> [Point2<Px>; 4] {
        let n = self.control.len();
        let p = |k: usize| self.control[(segment + n + k - 1) % n].to_vector();
        let (p0, p1, p2, p3) = (p(0), p(1), p(2), p(3));
        [
            ((p0 + p1 * 4.0 + p2) / 6.0).to_point(),
            ((p1 * 2.0 + p2) / 3.0).to_point(),
            ((p1 + p2 * 2.0) / 3.0).to_point(),
            ((p1 + p2 * 4.0 + p3) / 6.0).to_point(),
        ]
    }

    /// Segment index and local parameter of `u` (wrapped onto `[0, n)`).
    pub fn locate(&self, u: f64) -> (usize, f64) {
        let n = self.control.len() as f64;
        let u = u.rem_euclid(n);
        let segment = (u.floor() as usize).min(self.control.len() - 1);
        (segment, u - segment as f64)
    }

    /// The point at parameter `u`.
    pub fn point(&self, u: f64) -> Point2<Px> {
        let (segment, t) = self.locate(u);
        bezier_point(&self.bezier(segment), t)
    }

    /// First and second derivatives with respect to `u` (hodographs of the Bézier segment).
    pub fn derivatives(&self, u: f64) -> (Vector2<Px>, Vector2<Px>) {
        let (segment, t) = self.locate(u);
        let b = self.bezier(segment);
        let d = [b[1] - b[0], b[2] - b[1], b[3] - b[2]];
        let first = (d[0] * bernstein(0, 2, t) + d[1] * bernstein(1, 2, t) + d[2] * bernstein(2, 2, t)) * 3.0;
        let second = ((d[1] - d[0]) * (1.0 - t) + (d[2] - d[1]) * t) * 6.0;
        (first, second)
    }

    /// Signed curvature at `u`, 1/px: positive where the curve turns clockwise on screen
    /// (image frame, y down); infinite where the curve stops (zero derivative).
    pub fn curvature(&self, u: f64) -> f64 {
        let (segment, t) = self.locate(u);
        bezier_point_and_curvature(&self.bezier(segment), t).1
    }

    /// Unit tangent (direction of travel) at `u`, or `None` where the curve stops.
    pub fn tangent(&self, u: f64) -> Option<Vector2<Px>> {
        self.derivatives(u).0.normalized()
    }

    /// The parameter of the topmost point (smallest y; the smaller x among equals), found
    /// exactly from the roots of each segment's dy/dt.
    pub fn topmost_parameter(&self) -> f64 {
        let mut best = (f64::INFINITY, f64::INFINITY, 0.0);
        for segment in 0..self.segment_count() {
            let b = self.bezier(segment);
            // dy/dt = 3·(a·(1−t)² + 2b·t(1−t) + c·t²), a quadratic α t² + β t + γ.
            let (a, bb, c) = (b[1].y - b[0].y, b[2].y - b[1].y, b[3].y - b[2].y);
            let (alpha, beta, gamma) = (a - 2.0 * bb + c, 2.0 * (bb - a), a);
            let mut candidates = vec![0.0];
            if alpha.abs() > 1e-15 {
                let disc = beta * beta - 4.0 * alpha * gamma;
                if disc >= 0.0 {
                    let r = disc.sqrt();
                    candidates.push((-beta + r) / (2.0 * alpha));
                    candidates.push((-beta - r) / (2.0 * alpha));
                }
            } else if beta.abs() > 1e-15 {
                candidates.push(-gamma / beta);
            }
            for t in candidates.into_iter().filter(|t| (0.0..1.0).contains(t)) {
                let p = bezier_point(&b, t);
                if (p.y, p.x) < (best.0, best.1) {
                    best = (p.y, p.x, segment as f64 + t);
                }
            }
        }
        best.2
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::f64::consts::TAU;

    fn circle(n: usize, r: f64) -> Vec<Point2<Px>> {
        (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * TAU;
                Point2::new(10.0 + r * a.cos(), 10.0 + r * a.sin())
            })
            .collect()
    }

    #[test]
    fn bernstein_sums_to_one_and_de_casteljau_agrees() {
        let t = 0.3;
        let s: f64 = (0..=3).map(|i| bernstein(i, 3, t)).sum();
        assert!((s - 1.0).abs() < 1e-12);
        let c = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 2.0),
            Point2::new(3.0, 3.0),
            Point2::new(4.0, 0.0),
        ];
        let by_sum = (0..4).fold(Vector2::<Px>::zero(), |acc, i| {
            acc + c[i].to_vector() * bernstein(i, 3, t)
        });
        assert!(bezier_point(&c, t).distance(&by_sum.to_point()) < 1e-12);
    }

    #[test]
    fn a_circle_spline_has_curvature_near_one_over_radius_and_is_closed() {
        // Points on a circle taken counter-clockwise on screen (angle grows with y down means
        // clockwise on screen).
        let s = ClosedBSpline::new(circle(40, 5.0)).unwrap();
        for k in 0..400 {
            let u = k as f64 / 10.0;
            let kappa = s.curvature(u);
            assert!((kappa - 0.2).abs() < 0.01, "{kappa}");
        }
        assert!(s.point(0.0).distance(&s.point(40.0)) < 1e-12);
        let top = s.point(s.topmost_parameter());
        assert!(
            (top.y - (10.0 - 5.0 * (1.0 - (TAU / 40.0).powi(2) / 6.0))).abs() < 0.01,
            "{top:?}"
        );
    }

    #[test]
    fn interpolating_spline_passes_through_its_points() {
        let pts = vec![
            Point2::new(0.0, 0.0),
            Point2::new(10.0, 1.0),
            Point2::new(12.0, 9.0),
            Point2::new(3.0, 11.0),
            Point2::new(-2.0, 5.0),
        ];
        let s = ClosedBSpline::interpolating(&pts).unwrap();
        for (i, p) in pts.iter().enumerate() {
            assert!(s.point(i as f64).distance(p) < 1e-9);
        }
        assert!(ClosedBSpline::interpolating(&pts[..3]).is_none());
    }
}
