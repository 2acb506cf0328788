//! The reference measurement of the dimple angle on a dense contour polygon.
//!
//! Definition (shared with the analysis): with `w` the injection pipette's outer radius and the
//! axis `y = axis_y`, the **edge points** are where the membrane crosses `y = axis_y ∓ w`
//! nearest the pipette tip. At each, the **ray** is the one-sided tangent of the free membrane
//! (the side outside the band `|y − axis_y| < w`), pointing away from the pipette. α is the
//! angle from the lower ray to the upper ray measured through the pipette's side (+x): an
//! undeformed circle touched at its right-most point gives `180° + 2 asin(w/r)`, a V-shaped
//! dimple its opening angle.
//!
//! The tangent is the linear term of a least-squares polynomial (up to cubic) in chord length
//! from the edge point, fitted to the free-membrane vertices within [`FIT_LENGTH_PX`]: the
//! paper's "quadratic interpolation" taken one order further, so that on a true contour with
//! 0.5 px spacing the curvature of the free membrane biases the angle by under 0.02°.

use std::f64::consts::TAU;

use mm_core::{Point2, Px};

/// Free-membrane length the tangent is fitted over, px.
pub const FIT_LENGTH_PX: f64 = 2.0;
/// Fewest vertices beyond the edge point the fit uses (taken beyond `FIT_LENGTH_PX` if need be).
const MIN_FIT_VERTICES: usize = 3;
/// Vertices closer than this to the edge point add nothing to the fit (they are the edge point).
const SAME_POINT_PX: f64 = 1e-9;

/// Measures the dimple angle α (degrees) of a closed `contour` (vertices in order, either
/// orientation) against an injection pipette on the right with axis `axis_y_px`, outer radius
/// `half_width_px` and tip at `tip_x_px`. `None` when the contour does not cross both edge
/// lines or is too sparse there. Meant for dense polygons (spacing ≤ 1 px).
pub fn measure_alpha_deg(
    contour: &[Point2<Px>],
    axis_y_px: f64,
    half_width_px: f64,
    tip_x_px: f64,
) -> Option<f64> {
    let upper = edge_ray(contour, axis_y_px - half_width_px, -1.0, tip_x_px)?;
    let lower = edge_ray(contour, axis_y_px + half_width_px, 1.0, tip_x_px)?;
    // Angles counter-clockwise as displayed (image y points down).
    let angle = |v: [f64; 2]| (-v[1]).atan2(v[0]);
    Some((angle(upper) - angle(lower)).rem_euclid(TAU).to_degrees())
}

/// The unit ray of the free membrane at the crossing with `y = line_y` nearest `tip_x`;
/// `outside` is the sign of `y − line_y` on the free side.
fn edge_ray(contour: &[Point2<Px>], line_y: f64, outside: f64, tip_x: f64) -> Option<[f64; 2]> {
    let n = contour.len();
    if n < 3 {
        return None;
    }
    // (segment start index, crossing point)
    let mut best: Option<(usize, [f64; 2])> = None;
    for i in 0..n {
        let (a, b) = (contour[i], contour[(i + 1) % n]);
        let (da, db) = (a.y - line_y, b.y - line_y);
        if da * db > 0.0 || da == db {
            continue;
        }
        let t = da / (da - db);
        let x = a.x + t * (b.x - a.x);
        if best.is_none_or(|(_, p)| (x - tip_x).abs() < (p[0] - tip_x).abs()) {
            best = Some((i, [x, line_y]));
        }
    }
    let (i, crossing) = best?;
    let forward = walk(contour, crossing, (i + 1) % n, 1);
    let backward = walk(contour, crossing, i, n - 1);
    let is_free = |points: &[[f64; 3]]| points.first().is_some_and(|p| (p[1] - line_y) * outside > 0.0);
    let points = match (is_free(&forward), is_free(&backward)) {
        (true, false) => forward,
        (false, true) => backward,
        _ => return None,
    };
    let tangent = fit_tangent(&points)?;
    let norm = tangent[0].hypot(tangent[1]);
    (norm > 0.0).then(|| [tangent[0] / norm, tangent[1] / norm])
}

/// Vertices from `start` stepping by `step` (mod n): `[x, y, chord length from crossing]`.
fn walk(contour: &[Point2<Px>], crossing: [f64; 2], start: usize, step: usize) -> Vec<[f64; 3]> {
    let n = contour.len();
    let mut out = Vec::new();
    let (mut s, mut last) = (0.0, crossing);
    let mut k = start;
    for _ in 0..n {
        let p = [contour[k].x, contour[k].y];
        let ds = (p[0] - last[0]).hypot(p[1] - last[1]);
        if s + ds > SAME_POINT_PX || !out.is_empty() {
            s += ds;
            if s > FIT_LENGTH_PX && out.len() >= MIN_FIT_VERTICES {
                break;
            }
            out.push([p[0], p[1], s]);
        }
        last = p;
        k = (k + step) % n;
    }
    out
}

/// The derivative at s = 0 of the least-squares polynomial `Σ a_k s^k` (degree up to 3 and
/// below the number of points) through `points`. The constant is fitted too: the crossing lies
/// on a chord, off the curve by up to κ·spacing²/8, which would tilt a pinned fit.
fn fit_tangent(points: &[[f64; 3]]) -> Option<[f64; 2]> {
    let terms = points.len().min(4);
    if terms < 2 {
        return None;
    }
    // Normal equations: M a = r, M_jk = Σ s^(j+k), r_j = Σ s^j p.
    let mut m = [[0.0f64; 4]; 4];
    let mut rhs = [[0.0f64; 2]; 4];
    for p in points {
        let s = p[2];
        let powers = [1.0, s, s * s, s * s * s];
        for j in 0..terms {
            for k in 0..terms {
                m[j][k] += powers[j] * powers[k];
            }
            rhs[j][0] += powers[j] * p[0];
            rhs[j][1] += powers[j] * p[1];
        }
    }
    solve(&mut m, &mut rhs, terms).map(|a| a[1])
}

/// Gaussian elimination with partial pivoting on the leading `n × n` block.
fn solve(m: &mut [[f64; 4]; 4], rhs: &mut [[f64; 2]; 4], n: usize) -> Option<[[f64; 2]; 4]> {
    for col in 0..n {
        let pivot = (col..n).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if m[pivot][col].abs() < 1e-300 {
            return None;
        }
        m.swap(col, pivot);
        rhs.swap(col, pivot);
        let (pivot_row, pivot_rhs) = (m[col], rhs[col]);
        for row in col + 1..n {
            let f = m[row][col] / pivot_row[col];
            for (value, p) in m[row][col..n].iter_mut().zip(&pivot_row[col..n]) {
                *value -= f * p;
            }
            for (value, p) in rhs[row].iter_mut().zip(&pivot_rhs) {
                *value -= f * p;
            }
        }
    }
    let mut x = [[0.0f64; 2]; 4];
    for row in (0..n).rev() {
        for c in 0..2 {
            let tail: f64 = (row + 1..n).map(|k| m[row][k] * x[k][c]).sum();
            x[row][c] = (rhs[row][c] - tail) / m[row][row];
        }
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(cx: f64, cy: f64, r: f64, start: f64, n: usize) -> Vec<Point2<Px>> {
        (0..n)
            .map(|k| {
                let phi = start + TAU * k as f64 / n as f64;
                Point2::new(cx + r * phi.cos(), cy - r * phi.sin())
            })
            .collect()
    }

    #[test]
    fn circle_touched_at_its_right_most_point() {
        for (r, w) in [(78.2f64, 12.5f64), (40.0, 5.0), (100.0, 30.0)] {
            let expected = 180.0 + 2.0 * (w / r).asin().to_degrees();
            // Start off the axis so no vertex lies on an edge line; both orientations.
            let mut c = circle(300.0, 200.0, r, 0.123, 2000);
            let got = measure_alpha_deg(&c, 200.0, w, 300.0 + r).unwrap();
            assert!((got - expected).abs() < 0.01, "r {r}: {got} vs {expected}");
            c.reverse();
            let got = measure_alpha_deg(&c, 200.0, w, 300.0 + r).unwrap();
            assert!(
                (got - expected).abs() < 0.01,
                "reversed r {r}: {got} vs {expected}"
            );
        }
    }

    #[test]
    fn v_shaped_dimple_gives_its_opening_angle() {
        // A kite: tip region flat at x = 100 between y = 90 and 110, walls at ±30° from +x.
        let half_opening = 30.0f64.to_radians();
        let mut poly = vec![Point2::new(100.0, 100.0), Point2::new(100.0, 90.0)];
        let far = 60.0;
        poly.push(Point2::new(
            100.0 + far * half_opening.cos(),
            90.0 - far * half_opening.sin(),
        ));
        poly.push(Point2::new(0.0, 60.0));
        poly.push(Point2::new(0.0, 140.0));
        poly.push(Point2::new(
            100.0 + far * half_opening.cos(),
            110.0 + far * half_opening.sin(),
        ));
        poly.push(Point2::new(100.0, 110.0));
        // Densify so the fit sees several vertices.
        let mut dense = Vec::new();
        for (i, &a) in poly.iter().enumerate() {
            let b = poly[(i + 1) % poly.len()];
            for k in 0..200 {
                dense.push(a + (b - a) * (k as f64 / 200.0));
            }
        }
        let got = measure_alpha_deg(&dense, 100.0, 10.0, 101.0).unwrap();
        assert!((got - 60.0).abs() < 1e-6, "{got}");
    }

    #[test]
    fn a_contour_missing_an_edge_line_has_no_angle() {
        let c = circle(300.0, 200.0, 5.0, 0.1, 100);
        assert_eq!(measure_alpha_deg(&c, 200.0, 12.5, 305.0), None);
        assert_eq!(measure_alpha_deg(&c[..2], 200.0, 1.0, 305.0), None);
    }
}
