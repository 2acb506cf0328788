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
//! tangents at the pipette edges. Here, on each side, the free-membrane control points at
//! `skip_px ≤ |p − E| ≤ fit_length_px` from the edge point `E` are fitted, in the frame of
//! the chord from `E` to the farthest of them, by a polynomial through `E` of `degree` (the
//! default 1: a line anchored at the edge over 2–18 px; 2 is the paper's quadratic), and the
//! ray is `chord + slope·normal`. Anchoring pins the extrapolation to the edge, which the
//! membrane passes through; without it the tangent at the end of a fitted arc is several
//! times noisier. On the simulator (straight walls for 20 px from the edge) the line is
//! within 2° on every frame from d = 20 µm; the quadratic over 5–20 px was 3–4° off at the
//! worst frames, its curvature term soaking up noise. A line cannot follow a curved membrane,
//! though: at first contact (d = 0, 10 µm), where the membrane is still nearly the circle, it
//! overestimates α by 3–15°. Skipping the first pixels keeps out the corner, where the rim
//! merges with the pipette wall.
//!
//! When the membrane crosses the edge line within `corner_snap_px` of the end face, `E` is
//! the pipette's corner `(tip_x, axis ∓ w)` (the membrane is pressed on the face). The rim
//! found in the image (the intensity minimum) lies `rim_inset_px` inside the membrane's
//! centre line: blur pulls a dark line towards the darker interior. That offset is constant
//! along the membrane, so it does not turn a tangent, but against the exact corner it would:
//! the anchor is moved inwards by the same amount.

use std::f64::consts::TAU;

use mm_core::{Point2, Px};

use crate::error::{check_range, DeformError};

/// Parameters of the tangent fit.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DimpleParams {
    /// Free-membrane points closer than this to the edge point are left out, px.
    pub skip_px: f64,
    /// Free-membrane points up to this far from the edge point are fitted, px.
    pub fit_length_px: f64,
    /// A crossing this close to the end face, with contour vertices on the face next to the
    /// corner, is the pipette's corner, px.
    pub corner_snap_px: f64,
    /// Degree of the polynomial anchored at the edge (1 to 3).
    pub degree: usize,
    /// How far inside the membrane's centre line the contour's points lie, px (see the
    /// module docs; 0.2 px measured on the simulator's rendering at 4 µm/px).
    pub rim_inset_px: f64,
}

impl Default for DimpleParams {
    fn default() -> Self {
        Self {
            skip_px: 2.0,
            fit_length_px: 18.0,
            corner_snap_px: 3.0,
            degree: 1,
            rim_inset_px: 0.2,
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
            self.skip_px + 1.0,
            1e4,
        )?;
        check_range("dimple.corner_snap_px", self.corner_snap_px, 0.0, 1e3)?;
        check_range("dimple.degree", self.degree as f64, 1.0, MAX_DEGREE as f64)?;
        check_range("dimple.rim_inset_px", self.rim_inset_px, -10.0, 10.0)
    }
}

/// The dimple angle and what it was measured from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DimpleAngle {
    /// α, degrees (the paper's unit).
    pub alpha_deg: f64,
    /// Edge point on `y = axis − w`.
    pub upper_edge_px: Point2<Px>,
    /// Edge point on `y = axis + w`.
    pub lower_edge_px: Point2<Px>,
    /// Unit ray of the upper free membrane, pointing away from the pipette.
    pub upper_ray: [f64; 2],
    /// Unit ray of the lower free membrane.
    pub lower_ray: [f64; 2],
}

/// Fewest free-membrane points a quadratic is fitted to.
const MIN_FIT_POINTS: usize = 3;
/// A vertex this close to the end face's x lies on it, px.
const ON_FACE_PX: f64 = 0.25;
/// Highest degree of the anchored polynomial.
const MAX_DEGREE: usize = 3;

/// Solves the `degree × degree` normal equations in place (Gaussian elimination with partial
/// pivoting) and returns the first unknown, the slope; `None` when singular.
fn solve_small(
    m: &mut [[f64; MAX_DEGREE]; MAX_DEGREE],
    b: &mut [f64; MAX_DEGREE],
    degree: usize,
) -> Option<f64> {
    let scale = (0..degree).map(|i| m[i][i].abs()).fold(0.0, f64::max);
    for col in 0..degree {
        let pivot = (col..degree).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        let size = m[pivot][col].abs();
        if size.is_nan() || size <= 1e-14 * scale {
            return None;
        }
        m.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..degree {
            let f = m[row][col] / m[col][col];
            let pivot_row = m[col];
            for (x, p) in m[row][col..degree].iter_mut().zip(&pivot_row[col..degree]) {
                *x -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; MAX_DEGREE];
    for row in (0..degree).rev() {
        let tail: f64 = (row + 1..degree).map(|c| m[row][c] * x[c]).sum();
        x[row] = (b[row] - tail) / m[row][row];
    }
    Some(x[0])
}

/// Measures α on the closed `contour` (either orientation) against a pipette from the right
/// with axis `axis_y_px`, outer radius `half_width_px` and tip at `tip_x_px`. `None` when the
/// contour does not cross both edge lines or has too few free points near them.
pub fn dimple_angle(
    contour: &[Point2<Px>],
    axis_y_px: f64,
    half_width_px: f64,
    tip_x_px: f64,
    params: &DimpleParams,
) -> Option<DimpleAngle> {
    let (upper_edge, upper_ray) = edge_ray(contour, axis_y_px - half_width_px, -1.0, tip_x_px, params)?;
    let (lower_edge, lower_ray) = edge_ray(contour, axis_y_px + half_width_px, 1.0, tip_x_px, params)?;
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

/// The edge point on `y = line_y` nearest `tip_x` and the free membrane's unit ray there;
/// `outside` is the sign of `y − line_y` on the free side.
fn edge_ray(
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
    let (i, x) = best?;
    let crossing = Point2::new(x, line_y);
    // Pressed on the face: a vertex lies on the end face within the snap distance of the corner.
    let on_face = contour.iter().any(|p| {
        (p.x - tip_x).abs() < ON_FACE_PX
            && (p.y - line_y).abs() <= params.corner_snap_px
            && (p.y - line_y) * outside <= 0.0
    });
    let edge = if on_face && (x - tip_x).abs() <= params.corner_snap_px {
        Point2::new(tip_x, line_y)
    } else {
        crossing
    };
    // The segment's start is off the line: on the free side, walk backwards; else forwards.
    let (start, step) = if (contour[i].y - line_y) * outside > 0.0 {
        (i, n - 1)
    } else {
        ((i + 1) % n, 1)
    };
    // The free-membrane points within the fit range, in walking order.
    let (mut first, mut last, mut count) = (None, None, 0usize);
    let (mut walked, mut prev, mut k) = (0.0, crossing, start);
    for _ in 0..n {
        let p = contour[k];
        walked += p.distance(&prev);
        prev = p;
        let r = p.distance(&edge);
        if walked > 2.0 * params.fit_length_px {
            break;
        }
        if r >= params.skip_px && r <= params.fit_length_px {
            first.get_or_insert(k);
            last = Some(k);
            count += 1;
        }
        k = (k + step) % n;
    }
    let (first, last) = (first?, last?);
    if count < MIN_FIT_POINTS {
        return None;
    }
    // Chord frame from the edge to the farthest fitted point; the inward normal points
    // towards the embryo (away from the pipette on the right, −x).
    let far = contour[last];
    let (cx, cy) = (far.x - edge.x, far.y - edge.y);
    let len = cx.hypot(cy);
    if !(len > 0.0 && len.is_finite()) {
        return None;
    }
    let chord = [cx / len, cy / len];
    let normal = if -chord[1] < 0.0 {
        [-chord[1], chord[0]]
    } else {
        [chord[1], -chord[0]]
    };
    let anchor = Point2::<Px>::new(
        edge.x + params.rim_inset_px * normal[0],
        edge.y + params.rim_inset_px * normal[1],
    );
    // Least squares of v = a·u + b·u² (+ c·u³): normal equations.
    let degree = params.degree.clamp(1, MAX_DEGREE);
    let mut ata = [[0.0f64; MAX_DEGREE]; MAX_DEGREE];
    let mut atv = [0.0f64; MAX_DEGREE];
    let mut k = first;
    loop {
        let p = contour[k];
        let r = p.distance(&edge);
        if r >= params.skip_px && r <= params.fit_length_px {
            let (dx, dy) = (p.x - anchor.x, p.y - anchor.y);
            let u = dx * chord[0] + dy * chord[1];
            let v = dx * normal[0] + dy * normal[1];
            let basis = [u, u * u, u * u * u];
            for row in 0..degree {
                for col in 0..degree {
                    ata[row][col] += basis[row] * basis[col];
                }
                atv[row] += basis[row] * v;
            }
        }
        if k == last {
            break;
        }
        k = (k + step) % n;
    }
    let a = solve_small(&mut ata, &mut atv, degree)?;
    let (rx, ry) = (chord[0] + a * normal[0], chord[1] + a * normal[1]);
    let norm = rx.hypot(ry);
    (norm > 0.0).then(|| (edge, [rx / norm, ry / norm]))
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
        let contour = circle(100.0, 100.0, r, 2.0);
        // The quadratic follows the circle's curvature; the default line cannot (that is the
        // error at first contact, d < 20 µm, documented in the module).
        let exact = DimpleParams {
            rim_inset_px: 0.0,
            degree: 2,
            skip_px: 3.0,
            fit_length_px: 16.0,
            ..DimpleParams::default()
        };
        let a = dimple_angle(&contour, 100.0, w, 100.0 + r, &exact).unwrap();
        let want = 180.0 + 2.0 * (w / r).asin().to_degrees();
        // The quadratic's bias on a circle of this radius over 3..16 px.
        assert!((a.alpha_deg - want).abs() < 0.15, "{} vs {want}", a.alpha_deg);
        assert!(a.upper_edge_px.y < a.lower_edge_px.y);
        // Either orientation.
        let mut reversed = contour.clone();
        reversed.reverse();
        let b = dimple_angle(&reversed, 100.0, w, 100.0 + r, &exact).unwrap();
        assert!((b.alpha_deg - a.alpha_deg).abs() < 1e-9);
    }

    #[test]
    fn v_dimple_gives_its_opening_angle() {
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
        let top = (50.0 + 60.0 * half.cos(), 100.0 - w - 60.0 * half.sin());
        let bottom = (top.0, 200.0 - top.1);
        push_line((50.0, 100.0 - w), (50.0, 100.0 + w), 2.0);
        push_line((50.0, 100.0 + w), bottom, 2.0);
        push_line(bottom, (10.0, bottom.1), 2.0);
        push_line((10.0, bottom.1), (10.0, top.1), 2.0);
        push_line((10.0, top.1), top, 2.0);
        push_line(top, (50.0, 100.0 - w), 2.0);
        let exact = DimpleParams {
            rim_inset_px: 0.0,
            ..DimpleParams::default()
        };
        let a = dimple_angle(&contour, 100.0, w, 50.0, &exact).unwrap();
        assert!((a.alpha_deg - 60.0).abs() < 1e-6, "{}", a.alpha_deg);
        assert!(a.upper_ray[0] > 0.0 && a.upper_ray[1] < 0.0, "{:?}", a.upper_ray);
        assert!(dimple_angle(&contour, 100.0, 200.0, 50.0, &DimpleParams::default()).is_none());
    }
}
