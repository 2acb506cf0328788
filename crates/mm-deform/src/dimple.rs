//! The dimple angle α (paper §2.4, Fig. 5) from the Snake's control points and the pipette.
//!
//! Definition (shared with the simulator's truth): with `w` the injection pipette's outer
//! radius and its axis `y = axis_y`, the **edge points** are where the membrane crosses the
//! lines `y = axis_y ∓ w` nearest the tip. At each, the **ray** is the one-sided tangent of the
//! free membrane (the side outside the band `|y − axis_y| < w`), pointing away from the
//! pipette. α is the angle from the lower ray to the upper ray measured through the pipette's
//! side (+x, counter-clockwise as displayed): an undeformed circle touched at its right-most
//! point gives `180° + 2 asin(w/r)`, a V-shaped dimple its opening angle.
//!
//! The paper fits a quadratic to the control points of the contact area and takes its
//! tangents at the pipette edges ([`DimpleModel::Quadratic`] does that, for reproducing its
//! numbers). By default, on each side, the free-membrane points at
//! `skip_px ≤ |p − E| ≤ fit_length_px` from the contour's crossing `E` are fitted by a
//! circle (a line when the membrane is straight), and the ray is the circle's tangent where
//! it crosses the edge line. The circle is the quadratic's own aim, made exact: a parabola
//! through a shoulder of radius 35 px over 50 px of membrane is off it by pixels, and a
//! shorter window is noisier. The fit minimises the algebraic distance
//! `κ/2·|p − p₀|² − n·(p − p₀)` (≈ the signed distance, and the line's when `κ = 0`) over the
//! point `p₀` near `E`, the direction and the curvature, by Gauss–Newton from the fit that
//! passes through `E`; points off by more than [`OUTLIER_SIGMAS`] robust standard deviations
//! are then dropped and the fit repeated. Nothing is pinned to `E` or to the pipette's
//! corner: the contour's points lie a fraction of a pixel inside the membrane's centre line
//! (the rim's intensity minimum), and an anchor there would turn the tangent by degrees.
//! Skipping the first pixels keeps out the corner, where the rim merges with the pipette.
//!
//! On the simulator (`mm_sim::embryo`, whose free membrane is a circular arc that rejoins
//! the undeformed circle) the fit is exact on the true contour at d = 0 and from d = 30 µm
//! on; at d = 5-20 µm the arc is shorter than the window and the fit reads up to 2.7° high.
//! The window trades that against noise: 35 px has no such bias but twice the scatter on the
//! tracked contour. Measured in `tests/accuracy_on_sim.rs`.

use std::f64::consts::TAU;

use mm_core::{Point2, Px};

use crate::error::{check_range, DeformError};

/// The curve fitted to the free membrane next to each edge.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DimpleModel {
    /// A circle (a line when straight), Gauss–Newton with one outlier pass: the default.
    #[default]
    Circle,
    /// The paper's quadratic `v = a + b·u + c·u²` in the chord frame, least squares, no
    /// outlier pass: for reproducing its numbers. Use it over a shorter window (on the
    /// simulator 4–25 px does best: 67 % of frames within 2°, sd 1.8°).
    Quadratic,
}

/// Parameters of the tangent fit.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DimpleParams {
    /// Free-membrane points closer than this to the edge point are left out, px.
    pub skip_px: f64,
    /// Free-membrane points up to this far from the edge point are fitted, px.
    pub fit_length_px: f64,
    /// The curve fitted.
    pub model: DimpleModel,
}

impl Default for DimpleParams {
    fn default() -> Self {
        Self {
            skip_px: 4.0,
            fit_length_px: 50.0,
            model: DimpleModel::Circle,
        }
    }
}

impl DimpleParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), DeformError> {
        check_range("dimple.skip_px", self.skip_px, 0.0, 1e3)?;
        check_range(
            "dimple.fit_length_px",
            self.fit_length_px,
            self.skip_px + 2.0,
            1e4,
        )
    }
}

/// The dimple angle and what it was measured from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DimpleAngle {
    /// α, degrees (the paper's unit).
    pub alpha_deg: f64,
    /// Edge point on `y = axis − w` (where the fitted membrane crosses it).
    pub upper_edge_px: Point2<Px>,
    /// Edge point on `y = axis + w`.
    pub lower_edge_px: Point2<Px>,
    /// Unit ray of the upper free membrane, pointing away from the pipette.
    pub upper_ray: [f64; 2],
    /// Unit ray of the lower free membrane.
    pub lower_ray: [f64; 2],
}

/// Fewest free-membrane points a side is fitted to.
const MIN_FIT_POINTS: usize = 6;
/// Points whose residual exceeds this many robust standard deviations are dropped.
pub const OUTLIER_SIGMAS: f64 = 3.0;
/// Gauss–Newton iterations of the first fit and of the refit.
const ITERATIONS: usize = 6;

/// Reused buffers of the fit.
#[derive(Clone, Debug, Default)]
pub struct DimpleFitter {
    /// Fitted points in the chord frame.
    points: Vec<[f64; 2]>,
    /// Absolute residuals, for the robust scale.
    residuals: Vec<f64>,
}

impl DimpleFitter {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Measures α on the closed `contour` (either orientation) against a pipette from the
    /// right with axis `axis_y_px`, outer radius `half_width_px` and tip at `tip_x_px`.
    /// `None` when the contour does not cross both edge lines or has too few free points near
    /// them.
    pub fn measure(
        &mut self,
        contour: &[Point2<Px>],
        axis_y_px: f64,
        half_width_px: f64,
        tip_x_px: f64,
        params: &DimpleParams,
    ) -> Option<DimpleAngle> {
        let (upper_edge, upper_ray) =
            self.edge_ray(contour, axis_y_px - half_width_px, -1.0, tip_x_px, params)?;
        let (lower_edge, lower_ray) =
            self.edge_ray(contour, axis_y_px + half_width_px, 1.0, tip_x_px, params)?;
        // Angles counter-clockwise as displayed (image y points down).
        let angle = |v: [f64; 2]| (-v[1]).atan2(v[0]);
        Some(DimpleAngle {
            alpha_deg: (angle(upper_ray) - angle(lower_ray)).rem_euclid(TAU).to_degrees(),
            upper_edge_px: upper_edge,
            lower_edge_px: lower_edge,
            upper_ray,
            lower_ray,
        })
    }

    /// The edge point on `y = line_y` and the free membrane's unit ray there; `outside` is
    /// the sign of `y − line_y` on the free side.
    fn edge_ray(
        &mut self,
        contour: &[Point2<Px>],
        line_y: f64,
        outside: f64,
        tip_x: f64,
        params: &DimpleParams,
    ) -> Option<(Point2<Px>, [f64; 2])> {
        let n = contour.len();
        if n < 3 {
            return None;
        }
        let (i, crossing) = crossing_nearest(contour, line_y, tip_x)?;
        // The segment's start is off the line: on the free side, walk backwards; else forwards.
        let (start, step) = if (contour[i].y - line_y) * outside > 0.0 {
            (i, n - 1)
        } else {
            ((i + 1) % n, 1)
        };
        // The free-membrane points within the fit range, in walking order; the chord frame
        // runs from the crossing to the farthest of them.
        let in_range = |p: Point2<Px>| {
            let r = p.distance(&crossing);
            r >= params.skip_px && r <= params.fit_length_px
        };
        let mut far: Option<Point2<Px>> = None;
        let (mut walked, mut prev, mut k) = (0.0, crossing, start);
        let mut last = start;
        for _ in 0..n {
            let p = contour[k];
            walked += p.distance(&prev);
            prev = p;
            if walked > 2.0 * params.fit_length_px {
                break;
            }
            if in_range(p) {
                far = Some(p);
            }
            last = k;
            k = (k + step) % n;
        }
        let far = far?;
        let (cx, cy) = (far.x - crossing.x, far.y - crossing.y);
        let len = cx.hypot(cy);
        if !(len > 0.0 && len.is_finite()) {
            return None;
        }
        let chord = [cx / len, cy / len];
        // The perpendicular completing the frame; the fitted curvature carries the turn's sign.
        let normal = [-chord[1], chord[0]];
        self.points.clear();
        let mut k = start;
        loop {
            let p = contour[k];
            if in_range(p) {
                let (dx, dy) = (p.x - crossing.x, p.y - crossing.y);
                self.points
                    .push([dx * chord[0] + dy * chord[1], dx * normal[0] + dy * normal[1]]);
            }
            if k == last {
                break;
            }
            k = (k + step) % n;
        }
        if self.points.len() < MIN_FIT_POINTS {
            return None;
        }
        // Where the fitted membrane crosses the edge line, and its heading there: in the chord
        // frame the line is `u·chord_y + v·normal_y = line_y − crossing.y = 0`.
        let ((pu, pv), heading) = match params.model {
            DimpleModel::Circle => {
                let mut fit = anchored_start(&self.points)?;
                fit = gauss_newton(&self.points, fit, ITERATIONS)?;
                if self.drop_outliers(&fit) {
                    fit = gauss_newton(&self.points, fit, ITERATIONS)?;
                }
                let s = fit.crossing_arc(chord[1], normal[1])?;
                (fit.point(s), fit.theta + fit.kappa * s)
            }
            DimpleModel::Quadratic => quadratic_crossing(&self.points, chord[1], normal[1])?,
        };
        // The same curve traversed backwards fits as well: the ray leaves the pipette (+u).
        let (hu, hv) = if heading.cos() >= 0.0 {
            (heading.cos(), heading.sin())
        } else {
            (-heading.cos(), -heading.sin())
        };
        let ray = [hu * chord[0] + hv * normal[0], hu * chord[1] + hv * normal[1]];
        let edge = Point2::new(
            crossing.x + pu * chord[0] + pv * normal[0],
            crossing.y + pu * chord[1] + pv * normal[1],
        );
        let norm = ray[0].hypot(ray[1]);
        (norm > 0.0 && edge.x.is_finite() && edge.y.is_finite())
            .then(|| (edge, [ray[0] / norm, ray[1] / norm]))
    }

    /// Drops the points off the fit by more than [`OUTLIER_SIGMAS`] robust standard
    /// deviations (1.4826 × the median absolute residual); whether any went.
    fn drop_outliers(&mut self, fit: &ArcFit) -> bool {
        self.residuals.clear();
        self.residuals
            .extend(self.points.iter().map(|p| fit.residual(*p).abs()));
        let mid = self.residuals.len() / 2;
        let (_, median, _) = self.residuals.select_nth_unstable_by(mid, f64::total_cmp);
        let limit = OUTLIER_SIGMAS * 1.4826 * *median;
        if limit.is_nan() || limit <= 0.0 {
            return false;
        }
        let before = self.points.len();
        self.points.retain(|p| fit.residual(*p).abs() <= limit);
        self.points.len() < before && self.points.len() >= MIN_FIT_POINTS
    }
}

/// [`DimpleFitter::measure`] with fresh buffers.
pub fn dimple_angle(
    contour: &[Point2<Px>],
    axis_y_px: f64,
    half_width_px: f64,
    tip_x_px: f64,
    params: &DimpleParams,
) -> Option<DimpleAngle> {
    DimpleFitter::new().measure(contour, axis_y_px, half_width_px, tip_x_px, params)
}

/// The segment whose crossing of `y = line_y` lies nearest `tip_x`: its start index and the
/// crossing.
fn crossing_nearest(contour: &[Point2<Px>], line_y: f64, tip_x: f64) -> Option<(usize, Point2<Px>)> {
    let n = contour.len();
    let mut best: Option<(usize, f64)> = None;
    for i in 0..n {
        let (a, b) = (contour[i], contour[(i + 1) % n]);
        let (da, db) = (a.y - line_y, b.y - line_y);
        // A vertex on the line ends one segment's crossing, never starts one.
        if da == 0.0 || da * db > 0.0 {
            continue;
        }
        let x = a.x + da / (da - db) * (b.x - a.x);
        if best.is_none_or(|(_, bx)| (x - tip_x).abs() < (bx - tip_x).abs()) {
            best = Some((i, x));
        }
    }
    best.map(|(i, x)| (i, Point2::new(x, line_y)))
}

/// A circle (or line, `kappa = 0`) in the chord frame: through `(0, c)` with heading `theta`
/// from +u and signed curvature `kappa` (positive turning towards +v).
#[derive(Clone, Copy, Debug)]
struct ArcFit {
    c: f64,
    theta: f64,
    kappa: f64,
}

impl ArcFit {
    /// `κ/2·|p − p₀|² − n·(p − p₀)`, `n` the left normal of the heading.
    fn residual(&self, p: [f64; 2]) -> f64 {
        let (du, dv) = (p[0], p[1] - self.c);
        let (s, co) = self.theta.sin_cos();
        0.5 * self.kappa * (du * du + dv * dv) - (-s * du + co * dv)
    }

    /// The point `s` along the arc from `(0, c)`.
    fn point(&self, s: f64) -> (f64, f64) {
        let (st, ct) = self.theta.sin_cos();
        let x = self.kappa * s;
        // sin(x)/x and (1 − cos x)/x, stable near 0.
        let (sinc, cosc) = if x.abs() < 1e-6 {
            (1.0 - x * x / 6.0, x / 2.0)
        } else {
            (x.sin() / x, (1.0 - x.cos()) / x)
        };
        let (a, b) = (s * sinc, s * cosc);
        (a * ct - b * st, self.c + a * st + b * ct)
    }

    /// Arc length from `(0, c)` to where the arc crosses `u·gu + v·gv = 0` (the edge line),
    /// by Newton from 0; `None` when it runs parallel.
    fn crossing_arc(&self, gu: f64, gv: f64) -> Option<f64> {
        let mut s = 0.0;
        for _ in 0..8 {
            let (u, v) = self.point(s);
            let f = u * gu + v * gv;
            let h = self.theta + self.kappa * s;
            let df = h.cos() * gu + h.sin() * gv;
            if df.abs() < 1e-9 {
                return None;
            }
            let next = s - f / df;
            if (next - s).abs() < 1e-12 {
                return Some(next);
            }
            s = next;
        }
        s.is_finite().then_some(s)
    }
}

/// The circle through the origin (the crossing) that fits the points algebraically:
/// `a·(u² + v²) + D·u + E·v = 0` with `D² + E² = 1`, the smallest eigenvector once `a` is
/// eliminated. A start for [`gauss_newton`].
fn anchored_start(points: &[[f64; 2]]) -> Option<ArcFit> {
    let mut m = [[0.0f64; 3]; 3];
    for p in points {
        let z = [p[0] * p[0] + p[1] * p[1], p[0], p[1]];
        for (row, zr) in m.iter_mut().zip(z) {
            for (x, zc) in row.iter_mut().zip(z) {
                *x += zr * zc;
            }
        }
    }
    if m[0][0] <= 0.0 {
        return None;
    }
    let (p, q, t) = (
        m[1][1] - m[0][1] * m[0][1] / m[0][0],
        m[1][2] - m[0][1] * m[0][2] / m[0][0],
        m[2][2] - m[0][2] * m[0][2] / m[0][0],
    );
    let lambda = 0.5 * (p + t) - (0.25 * (p - t) * (p - t) + q * q).sqrt();
    let (d, e) = if q.abs() > 1e-12 * (p.abs() + t.abs()) {
        (q, lambda - p)
    } else if p < t {
        (1.0, 0.0)
    } else {
        (0.0, 1.0)
    };
    let norm = d.hypot(e);
    let (d, e) = (d / norm, e / norm);
    let a = -(m[0][1] * d + m[0][2] * e) / m[0][0];
    // The tangent at the origin is perpendicular to (D, E); the heading points along +u.
    let heading = [e, -d];
    // a(u²+v²) + (D, E)·p = 0 is λ·(κ/2·|p|² − n·p) = 0 with n = −λ·(D, E), λ = ±1, and n
    // the heading's left normal: heading (E, −D) for λ = −1, (−E, D) for λ = 1; κ = 2λa.
    let (heading, lambda) = if heading[0] >= 0.0 {
        (heading, -1.0)
    } else {
        ([-e, d], 1.0)
    };
    let kappa = 2.0 * lambda * a;
    let fit = ArcFit {
        c: 0.0,
        theta: heading[1].atan2(heading[0]),
        kappa,
    };
    (fit.theta.is_finite() && fit.kappa.is_finite()).then_some(fit)
}

/// Gauss–Newton on `(c, θ, κ)` minimising the summed squared [`ArcFit::residual`].
fn gauss_newton(points: &[[f64; 2]], mut fit: ArcFit, iterations: usize) -> Option<ArcFit> {
    for _ in 0..iterations {
        let (s, co) = fit.theta.sin_cos();
        let mut jtj = [[0.0f64; 3]; 3];
        let mut jtr = [0.0f64; 3];
        for p in points {
            let (du, dv) = (p[0], p[1] - fit.c);
            let r = 0.5 * fit.kappa * (du * du + dv * dv) - (-s * du + co * dv);
            let j = [-fit.kappa * dv + co, co * du + s * dv, 0.5 * (du * du + dv * dv)];
            for (row, jr) in jtj.iter_mut().zip(j) {
                for (x, jc) in row.iter_mut().zip(j) {
                    *x += jr * jc;
                }
            }
            for (x, jr) in jtr.iter_mut().zip(j) {
                *x += jr * r;
            }
        }
        let step = solve3(jtj, [-jtr[0], -jtr[1], -jtr[2]])?;
        fit.c += step[0];
        fit.theta += step[1];
        fit.kappa += step[2];
        if step.iter().all(|x| x.abs() < 1e-12) {
            break;
        }
    }
    (fit.c.is_finite() && fit.theta.is_finite() && fit.kappa.is_finite()).then_some(fit)
}

/// The least-squares quadratic `v = a + b·u + c·u²` through `points`: where it crosses
/// `u·gu + v·gv = 0` nearest `u = 0` (Newton) and its heading there.
fn quadratic_crossing(points: &[[f64; 2]], gu: f64, gv: f64) -> Option<((f64, f64), f64)> {
    let mut m = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    for p in points {
        let z = [1.0, p[0], p[0] * p[0]];
        for (row, zr) in m.iter_mut().zip(z) {
            for (x, zc) in row.iter_mut().zip(z) {
                *x += zr * zc;
            }
        }
        for (x, zr) in r.iter_mut().zip(z) {
            *x += zr * p[1];
        }
    }
    let [a, b, c] = solve3(m, r)?;
    let mut u = 0.0;
    for _ in 0..8 {
        let f = u * gu + (a + b * u + c * u * u) * gv;
        let df = gu + (b + 2.0 * c * u) * gv;
        if df.abs() < 1e-12 {
            return None;
        }
        u -= f / df;
    }
    let v = a + b * u + c * u * u;
    let slope = b + 2.0 * c * u;
    (u.is_finite() && v.is_finite()).then(|| ((u, v), slope.atan()))
}

/// Solves a 3×3 system by Gaussian elimination with partial pivoting; `None` when singular.
fn solve3(mut m: [[f64; 3]; 3], mut b: [f64; 3]) -> Option<[f64; 3]> {
    let scale = m.iter().flatten().fold(0.0f64, |a, x| a.max(x.abs()));
    for col in 0..3 {
        let pivot = (col..3).max_by(|&a, &c| m[a][col].abs().total_cmp(&m[c][col].abs()))?;
        let size = m[pivot][col].abs();
        if size.is_nan() || size <= 1e-14 * scale {
            return None;
        }
        m.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..3 {
            let f = m[row][col] / m[col][col];
            let pivot_row = m[col];
            for (x, p) in m[row][col..].iter_mut().zip(&pivot_row[col..]) {
                *x -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 3];
    for row in (0..3).rev() {
        let tail: f64 = (row + 1..3).map(|c| m[row][c] * x[c]).sum();
        x[row] = (b[row] - tail) / m[row][row];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn circle(cx: f64, cy: f64, r: f64, spacing: f64) -> Vec<Point2<Px>> {
        let n = (TAU * r / spacing).round() as usize;
        (0..n)
            .map(|k| {
                let t = k as f64 / n as f64 * TAU;
                Point2::new(cx + r * t.cos(), cy - r * t.sin())
            })
            .collect()
    }

    #[test]
    fn undeformed_circle_gives_180_plus_twice_asin() {
        let (r, w) = (78.2, 12.5);
        let contour = circle(100.0, 100.0, r, 0.5);
        let a = dimple_angle(&contour, 100.0, w, 100.0 + r, &DimpleParams::default()).unwrap();
        let want = 180.0 + 2.0 * (w / r).asin().to_degrees();
        // The chords of a 0.5 px polygon lie up to 0.0004 px inside the circle.
        assert!((a.alpha_deg - want).abs() < 0.01, "{} vs {want}", a.alpha_deg);
        assert!(a.upper_edge_px.y < a.lower_edge_px.y);
        assert!(
            (a.upper_edge_px.y - (100.0 - w)).abs() < 1e-9,
            "{:?}",
            a.upper_edge_px
        );
        // Either orientation.
        let mut reversed = contour.clone();
        reversed.reverse();
        let b = dimple_angle(&reversed, 100.0, w, 100.0 + r, &DimpleParams::default()).unwrap();
        assert!((b.alpha_deg - a.alpha_deg).abs() < 1e-9);
    }

    #[test]
    fn the_papers_quadratic_reads_a_circle_and_a_v() {
        let quadratic = DimpleParams {
            model: DimpleModel::Quadratic,
            ..DimpleParams::default()
        };
        // On a circle of 78 px the parabola over 4-50 px bends differently: a small bias.
        let (r, w) = (78.2, 12.5);
        let a = dimple_angle(&circle(100.0, 100.0, r, 0.5), 100.0, w, 100.0 + r, &quadratic).unwrap();
        let want = 180.0 + 2.0 * (w / r).asin().to_degrees();
        assert!((a.alpha_deg - want).abs() < 1.5, "{} vs {want}", a.alpha_deg);
        assert!((a.alpha_deg - want).abs() > 0.01, "a parabola is not a circle");
        let config: DimpleParams =
            serde_json::from_str(r#"{"skip_px": 4, "fit_length_px": 50, "model": "quadratic"}"#).unwrap();
        assert_eq!(config, quadratic);
    }

    #[test]
    fn an_inset_contour_is_measured_as_the_curve_it_is() {
        // The rim found in an image lies a fraction of a pixel inside the membrane: a
        // concentric contour 0.3 px smaller, against the larger circle's pipette, gives its own
        // angle (nothing is pinned to the pipette's corner).
        let (r, w) = (78.2, 12.5);
        let inset = dimple_angle(
            &circle(100.0, 100.0, r - 0.3, 0.5),
            100.0,
            w,
            100.0 + r,
            &DimpleParams::default(),
        );
        let want = 180.0 + 2.0 * (w / (r - 0.3)).asin().to_degrees();
        let inset = inset.unwrap().alpha_deg;
        assert!((inset - want).abs() < 0.01, "{inset} vs {want}");
    }

    #[test]
    fn v_dimple_gives_its_opening_angle_and_an_outlier_is_dropped() {
        // Flat face at x = 50 between the edge lines, straight walls at ±30° (α = 60°), closed
        // far to the right.
        let (w, half) = (12.5, 30f64.to_radians());
        let mut contour = Vec::new();
        let mut push_line = |a: (f64, f64), b: (f64, f64), step: f64| {
            let len = (b.0 - a.0).hypot(b.1 - a.1);
            let k = (len / step).ceil() as usize;
            for i in 0..k {
                let t = i as f64 / k as f64;
                contour.push(Point2::new(a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)));
            }
        };
        let top = (50.0 + 80.0 * half.cos(), 100.0 - w - 80.0 * half.sin());
        let bottom = (top.0, 200.0 - top.1);
        push_line((50.0, 100.0 - w), (50.0, 100.0 + w), 1.0);
        push_line((50.0, 100.0 + w), bottom, 1.0);
        push_line(bottom, (10.0, bottom.1), 1.0);
        push_line((10.0, bottom.1), (10.0, top.1), 1.0);
        push_line((10.0, top.1), top, 1.0);
        push_line(top, (50.0, 100.0 - w), 1.0);
        let a = dimple_angle(&contour, 100.0, w, 50.0, &DimpleParams::default()).unwrap();
        assert!((a.alpha_deg - 60.0).abs() < 1e-6, "{}", a.alpha_deg);
        let quadratic = DimpleParams {
            model: DimpleModel::Quadratic,
            ..DimpleParams::default()
        };
        let q = dimple_angle(&contour, 100.0, w, 50.0, &quadratic).unwrap();
        assert!((q.alpha_deg - 60.0).abs() < 1e-6, "{}", q.alpha_deg);
        assert!(a.upper_ray[0] > 0.0 && a.upper_ray[1] < 0.0, "{:?}", a.upper_ray);
        // One wall point 3 px off (a glitch of the contour) is dropped.
        let glitch = contour
            .iter()
            .position(|p| (p.y - (100.0 - w - 10.0)).abs() < 0.5 && p.x > 50.0)
            .unwrap();
        contour[glitch].x += 3.0;
        let b = dimple_angle(&contour, 100.0, w, 50.0, &DimpleParams::default()).unwrap();
        assert!((b.alpha_deg - 60.0).abs() < 1e-6, "{}", b.alpha_deg);
        assert!(dimple_angle(&contour, 100.0, 200.0, 50.0, &DimpleParams::default()).is_none());
    }
}
