//! The true membrane contour for a pipette displacement `d`.
//!
//! Work is in a local frame about the undeformed centre, u right and v *up* (so angles are
//! counter-clockwise as displayed), in pixels. For `d < 0` the membrane is the undeformed
//! circle. For `d ≥ 0` it is, counter-clockwise from the contact point:
//! 1. the **contact face** under the pipette's end face `u = u_tip`, from the axis to the upper
//!    edge point `E↑` on the edge line `v = v_axis + w`. `u_tip` is the undeformed contact
//!    point moved in by the dimple depth `δ(d) = limit·r·d / (d + d_half)` ([`depth_um`];
//!    defaults 0.85 and 450 µm: δ(100 µm) = 0.15 r, δ(400) = 0.40 r, δ(800) = 0.54 r,
//!    δ'(0) = 0.59). The membrane there is flat where the face presses it and elsewhere the
//!    circle sunk towards `E↑`, which lies inside the circle by half the depth until the face
//!    reaches the edge line (the cap `r − sqrt(r² − w²)`, ≈ 1 px, is pressed flat at
//!    δ = 2 cap, about d = 13 µm) and is the face's corner from then on. At `d = 0` the
//!    membrane is the circle.
//! 2. the upper **free membrane**: leaving `E↑` along the ray that makes the measured dimple
//!    angle equal the law (the rays at `E↑`/`E↓` are `β₀ ± α/2`, `β₀` the bisector of the
//!    undeformed circle's tangents at the two edge lines, 0 on a centred axis), the circular
//!    arc that meets the circle tangentially from inside at `J↑`: one curvature from the edge
//!    to the shoulder, close to the circle's at first contact and tighter as the dimple
//!    deepens (a radius of 0.50 r at d = 200 µm, 0.42 r at 800 µm);
//! 3. the undeformed **arc** from `J↑` round the back (holding pipette side) to `J↓`;
//! 4. the lower free membrane (mirror construction) and the lower half of the contact face.
//!
//! The curve is C1 except at the two edge points. Each embryo's law starts at its own
//! circle's `180° + 2 asin(w/r)` ([`embryo_law`]); a configured law that asks for more than
//! that has no inward arc ahead of the ray, and there a cubic Bézier (the degree-raised
//! parabola through the end tangents' intersection for large turns, handles of a third of the
//! chord for small ones) rejoins the circle a shoulder beyond where the ray leaves it, so the
//! contact cap stands proud of its neighbours by under a pixel.

use std::f64::consts::{FRAC_PI_2, TAU};

use mm_core::{Point2, Px};
use nalgebra::Vector2;

use super::config::EmbryoBodyConfig;

/// Largest displacement drawn; beyond it the scene shows the dimple at this displacement.
pub const MAX_DISPLACEMENT_UM: f64 = 1000.0;
/// Farthest pre-contact gap drawn (the pipette is long gone from a normal view by then).
pub const MAX_GAP_UM: f64 = 100_000.0;
/// Smallest dimple angle the construction draws (the validated law stays within).
pub const ALPHA_MIN_DEG: f64 = 20.0;
/// Largest dimple angle the construction draws.
pub const ALPHA_MAX_DEG: f64 = 300.0;
/// Largest distance between consecutive contour vertices, px.
pub const CONTOUR_SPACING_PX: f64 = 0.5;

/// Where no tangent arc exists (the law asks for more than the circle's angle): the shoulder
/// between the ray's exit from the circle and the rejoin point, radians of arc, a minimum plus
/// a share of the turn (radians) the membrane makes there.
const SHOULDER_MIN_RAD: f64 = 12.0 * std::f64::consts::PI / 180.0;
const SHOULDER_PER_TURN: f64 = 0.35;
/// Bézier handles blend from a third of the chord to the parabola's as the sine of the angle
/// between the end tangents goes from the first to the second value.
const PARABOLA_FROM_SIN: f64 = 0.17;
const PARABOLA_FULL_SIN: f64 = 0.42;
/// Until the face presses it flat out to the edge lines, the membrane there sinks by this
/// share of the dimple depth.
const EDGE_SINK_SHARE: f64 = 0.5;
/// A ray this close to the circle's tangent (radians) at a point on it runs along the circle:
/// the membrane at first contact, whose law matches its circle to rounding.
const ALONG_CIRCLE_RAD: f64 = 1e-5;
/// A tangent arc tighter than this, px, would be a kink at the edge (a ray far off the
/// circle's tangent from a point on it): the Bézier shoulder is drawn instead.
const MIN_ARC_RADIUS_PX: f64 = 1.0;
/// Shortest Bézier handle, as a fraction of the chord.
const MIN_HANDLE_OF_CHORD: f64 = 0.25;

type V = Vector2<f64>;

/// This embryo's deformation law `ln α = c2·d² + c1·d + c0` (α in degrees, d in µm; paper eq. 2
/// with the per-embryo offset already in `c0`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AlphaLaw {
    /// Constant term (per-embryo offset included).
    pub c0: f64,
    /// Linear coefficient, per µm.
    pub c1: f64,
    /// Quadratic coefficient, per µm².
    pub c2: f64,
}

impl AlphaLaw {
    /// The dimple angle at displacement `d_um`, degrees.
    pub fn alpha_deg(&self, d_um: f64) -> f64 {
        (self.c2 * d_um * d_um + self.c1 * d_um + self.c0).exp()
    }
}

/// The undeformed circle's dimple angle, degrees: `180° + 2 asin(w/r)` on a centred axis, for
/// edge lines at `v_axis ± w` (local v up) in general.
pub(crate) fn circle_alpha_deg(radius_px: f64, v_axis_px: f64, half_width_px: f64) -> f64 {
    let r = radius_px;
    (std::f64::consts::PI + ((v_axis_px + half_width_px) / r).asin()
        - ((v_axis_px - half_width_px) / r).asin())
    .to_degrees()
}

/// One embryo's law from the mean embryo's: `c0` shifted as the undeformed circle's angle
/// moves with this embryo's radius (so at `d = 0` the membrane is its circle), `c1` and `c2`
/// scaled by its `stiffness` factor.
pub(crate) fn embryo_law(mean: &AlphaLaw, circle_ratio: f64, stiffness: f64) -> AlphaLaw {
    AlphaLaw {
        c0: mean.c0 + circle_ratio.ln(),
        c1: mean.c1 * stiffness,
        c2: mean.c2 * stiffness,
    }
}

/// Dimple depth `δ(d) = limit·r·d / (d + d_half)` for `d > 0`, else 0 (µm): monotone, slope
/// `limit·r/d_half` at contact, saturating as the embryo gives way against the holding pipette.
pub fn depth_um(body: &EmbryoBodyConfig, radius_um: f64, d_um: f64) -> f64 {
    if d_um <= 0.0 {
        return 0.0;
    }
    body.dimple_depth_limit_fraction * radius_um * d_um / (d_um + body.dimple_half_depth_displacement_um)
}

/// The geometry of one drawn embryo, pixels.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Body {
    pub centre: Point2<Px>,
    pub radius_px: f64,
    pub axis_y_px: f64,
    /// Half the injection pipette's outer diameter (`w`).
    pub half_width_px: f64,
    pub um_per_px: f64,
    /// The scene's embryo section, for the dimple depth law.
    pub body_config: EmbryoBodyConfig,
    pub law: AlphaLaw,
}

/// The membrane at one displacement.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Membrane {
    /// Closed polygon, counter-clockwise as displayed, first vertex the contact point.
    pub contour: Vec<Point2<Px>>,
    /// Injection pipette tip centre.
    pub tip: Point2<Px>,
    /// The law's angle, `None` before contact.
    pub alpha_deg: Option<f64>,
}

impl Body {
    /// The axis in the local frame (v up).
    fn axis_v(&self) -> f64 {
        self.centre.y - self.axis_y_px
    }

    /// The undeformed membrane's right-most point on the axis, local u.
    fn contact_u(&self) -> f64 {
        let v = self.axis_v();
        (self.radius_px * self.radius_px - v * v).sqrt()
    }

    fn to_image(&self, p: V) -> Point2<Px> {
        Point2::new(self.centre.x + p.x, self.centre.y - p.y)
    }

    /// The displacement actually drawn: clamped to the supported range, NaN as far away.
    pub fn drawn_displacement_um(d_um: f64) -> f64 {
        if d_um.is_nan() {
            -MAX_GAP_UM
        } else {
            d_um.clamp(-MAX_GAP_UM, MAX_DISPLACEMENT_UM)
        }
    }

    /// Dimple depth at `d_um`, px.
    pub fn depth_px(&self, d_um: f64) -> f64 {
        depth_um(&self.body_config, self.radius_px * self.um_per_px, d_um) / self.um_per_px
    }

    /// The membrane at displacement `d_um` (see the module docs).
    pub fn membrane(&self, d_um: f64) -> Membrane {
        let d = Self::drawn_displacement_um(d_um);
        let (r, v_axis, w) = (self.radius_px, self.axis_v(), self.half_width_px);
        let mut out = Vec::with_capacity((TAU * r / CONTOUR_SPACING_PX) as usize + 64);
        if d < 0.0 {
            let start = (v_axis / r).asin();
            push_arc(&mut out, r, start, start + TAU);
            let tip = V::new(self.contact_u() - d / self.um_per_px, v_axis);
            return Membrane {
                contour: out.into_iter().map(|p| self.to_image(p)).collect(),
                tip: self.to_image(tip),
                alpha_deg: None,
            };
        }
        let alpha_deg = self.law.alpha_deg(d);
        let alpha = alpha_deg.clamp(ALPHA_MIN_DEG, ALPHA_MAX_DEG).to_radians();
        // Polar angles where the undeformed circle meets the two edge lines; their tangents'
        // bisector tilts the dimple when the axis is off-centre.
        let phi_upper = ((v_axis + w) / r).asin();
        let phi_lower = ((v_axis - w) / r).asin();
        let bisector = 0.5 * (phi_upper + phi_lower);
        let u_tip = self.contact_u() - self.depth_px(d);
        let tip = V::new(u_tip, v_axis);
        let depth = self.depth_px(d);
        let sink_upper = edge_sink_px(r, v_axis, v_axis + w, depth);
        let sink_lower = edge_sink_px(r, v_axis, v_axis - w, depth);
        let edge_upper = V::new(circle_u(r, v_axis + w) - sink_upper, v_axis + w);
        let edge_lower = V::new(circle_u(r, v_axis - w) - sink_lower, v_axis - w);

        push_face(&mut out, r, u_tip, v_axis, w, (v_axis, v_axis + w), sink_upper);
        let rejoin_upper = push_free_membrane(&mut out, r, edge_upper, bisector + 0.5 * alpha);
        // The lower half is the upper construction in the frame mirrored about v = 0.
        let mut lower = Vec::new();
        let mirror = |p: V| V::new(p.x, -p.y);
        let rejoin_lower = -push_free_membrane(&mut lower, r, mirror(edge_lower), -(bisector - 0.5 * alpha));
        push_arc(&mut out, r, rejoin_upper, rejoin_lower + TAU);
        out.push(V::new(r * rejoin_lower.cos(), r * rejoin_lower.sin()));
        out.extend(lower.iter().rev().map(|&p| mirror(p)));
        // The face's first point is the lower edge, already pushed as the free membrane's end.
        let mut face = Vec::new();
        push_face(&mut face, r, u_tip, v_axis, w, (v_axis - w, v_axis), sink_lower);
        out.extend(face.into_iter().skip(1));
        Membrane {
            contour: out.into_iter().map(|p| self.to_image(p)).collect(),
            tip: self.to_image(tip),
            alpha_deg: Some(alpha_deg),
        }
    }
}

fn cross(a: V, b: V) -> f64 {
    a.x * b.y - a.y * b.x
}

fn smoothstep(edge0: f64, edge1: f64, x: f64) -> f64 {
    let t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// The circle's `u` on the line `v` (local frame).
fn circle_u(r: f64, v: f64) -> f64 {
    (r * r - v * v).max(0.0).sqrt()
}

/// How far inside the circle the membrane crosses the edge line `v_edge` at dimple depth
/// `depth_px`, px: it sinks with the dimple from first contact (a share of the depth) until
/// the face has pressed it flat out to the edge, from then on it is the face's corner.
fn edge_sink_px(r: f64, v_axis: f64, v_edge: f64, depth_px: f64) -> f64 {
    let cap = circle_u(r, v_axis) - circle_u(r, v_edge);
    (depth_px - cap).max(EDGE_SINK_SHARE * depth_px)
}

/// The membrane under the end face `u = u_tip`, between the axis `v_axis` and an edge line
/// `w` away, from `v_from` towards `v_to` (excluding it; one is the axis, the other the edge
/// line), where the membrane lies `sink` px inside the circle: flat where the face has pressed
/// it, elsewhere the circle sunk by `sink · ((v − v_axis)/w)²`.
fn push_face(out: &mut Vec<V>, r: f64, u_tip: f64, v_axis: f64, w: f64, span: (f64, f64), sink: f64) {
    let (v_from, v_to) = span;
    // The circle's slope under the face stays below 1 (the pipette is narrower than r/2), so
    // steps of half the spacing in v keep the spacing along the curve.
    let n = (2.0 * (v_to - v_from).abs() / CONTOUR_SPACING_PX).ceil().max(1.0) as usize;
    out.extend((0..n).map(|k| {
        let v = v_from + (v_to - v_from) * (k as f64 / n as f64);
        let sunk = circle_u(r, v) - sink * ((v - v_axis) / w).powi(2);
        V::new(u_tip.min(sunk), v)
    }));
}

/// Circle points from polar angle `from` counter-clockwise towards `to` (excluding `to`).
fn push_arc(out: &mut Vec<V>, r: f64, from: f64, to: f64) {
    let n = (r * (to - from) / CONTOUR_SPACING_PX).ceil().max(1.0) as usize;
    out.extend((0..n).map(|k| {
        let phi = from + (to - from) * (k as f64 / n as f64);
        V::new(r * phi.cos(), r * phi.sin())
    }));
}

/// The upper free membrane from `edge` (included) leaving at angle `theta` to where it rejoins
/// the circle of radius `r` (excluded); returns the rejoin polar angle. It is the circular arc
/// that meets the circle tangentially from inside ([`push_tangent_arc`]): one curvature from
/// the edge to the shoulder, nearly the circle's at first contact, 2.4 times it at the
/// deepest dimple. Where the law asks for more than the circle's angle no such arc lies
/// ahead, and a cubic Bézier rejoins the circle a shoulder beyond where the ray leaves it.
fn push_free_membrane(out: &mut Vec<V>, r: f64, edge: V, theta: f64) -> f64 {
    let dir = V::new(theta.cos(), theta.sin());
    if let Some(phi) = push_tangent_arc(out, r, edge, dir) {
        return phi;
    }
    // Where the ray leaves the circle (the far root), or its closest approach when it
    // misses; both agree at tangency, so the rejoin point moves continuously with d.
    let b = edge.dot(&dir);
    let disc = b * b - (edge.norm_squared() - r * r);
    let t_exit = if disc >= 0.0 {
        (-b + disc.sqrt()).max(0.0)
    } else {
        (-b).max(0.0)
    };
    let exit = edge + dir * t_exit;
    let phi_exit = exit.y.atan2(exit.x).max(edge.y.atan2(edge.x));
    let turn = (phi_exit + FRAC_PI_2 - theta).max(0.0);
    let phi_rejoin = phi_exit + SHOULDER_MIN_RAD + SHOULDER_PER_TURN * turn;
    let rejoin = V::new(r * phi_rejoin.cos(), r * phi_rejoin.sin());
    let rejoin_dir = V::new(-phi_rejoin.sin(), phi_rejoin.cos());
    let chord = rejoin - edge;
    let (mut a, mut b) = (chord.norm() / 3.0, chord.norm() / 3.0);
    let sin_between = cross(dir, rejoin_dir);
    if sin_between > 0.0 {
        // The end tangents meet at edge + a_x·dir = rejoin − b_x·rejoin_dir.
        let a_x = cross(chord, rejoin_dir) / sin_between;
        let b_x = cross(dir, chord) / sin_between;
        if a_x > 0.0 && b_x > 0.0 {
            let s = smoothstep(PARABOLA_FROM_SIN, PARABOLA_FULL_SIN, sin_between);
            a += (2.0 / 3.0 * a_x - a) * s;
            b += (2.0 / 3.0 * b_x - b) * s;
        }
    }
    // A tangent intersection next to an end would fold the whole turn into a kink there.
    let (a, b) = (
        a.clamp(MIN_HANDLE_OF_CHORD * chord.norm(), chord.norm()),
        b.clamp(MIN_HANDLE_OF_CHORD * chord.norm(), chord.norm()),
    );
    let p = [edge, edge + dir * a, rejoin - rejoin_dir * b, rejoin];
    let longest_leg = (0..3).map(|i| (p[i + 1] - p[i]).norm()).fold(0.0, f64::max);
    // |B'(t)| ≤ 3 × the longest leg, so this many steps keep the spacing.
    let n = (3.0 * longest_leg / CONTOUR_SPACING_PX).ceil().max(2.0) as usize;
    out.extend((0..n).map(|k| {
        let t = k as f64 / n as f64;
        let s = 1.0 - t;
        p[0] * (s * s * s) + p[1] * (3.0 * s * s * t) + p[2] * (3.0 * s * t * t) + p[3] * (t * t * t)
    }));
    phi_rejoin
}

/// The circular arc from `start` (inside the circle of radius `r`) along `dir`, turning left,
/// that meets the circle tangentially from inside: pushes it (`start` included, the meeting
/// point excluded) and returns the meeting point's polar angle. Its radius solves
/// `|start + ρ·n| = r − ρ` (`n` the left normal). `None` when the meeting point is not ahead
/// within half a turn (the law asks for more than the circle's angle there), when the arc
/// would be a kink or would dip below `start`'s edge line. On the circle and along it,
/// nothing is pushed: the circle goes on from `start`.
fn push_tangent_arc(out: &mut Vec<V>, r: f64, start: V, dir: V) -> Option<f64> {
    let phi_start = start.y.atan2(start.x);
    let inset = r - start.norm();
    if inset.abs() <= 1e-9 * r && dir.dot(&start).abs() <= ALONG_CIRCLE_RAD * r && cross(start, dir) > 0.0 {
        return Some(phi_start);
    }
    let n = V::new(-dir.y, dir.x);
    let rho = (r * r - start.norm_squared()) / (2.0 * (r + start.dot(&n)));
    if !(rho >= MIN_ARC_RADIUS_PX && rho < r) {
        return None;
    }
    let centre = start + n * rho;
    if centre.norm() <= 1e-9 * r {
        return None;
    }
    let phi_meet = centre.y.atan2(centre.x);
    let ahead = (phi_meet - phi_start).rem_euclid(TAU);
    if !(ahead > 0.0 && ahead < std::f64::consts::PI) {
        return None;
    }
    // start − centre = −ρ·n; the meeting point − centre = ρ·(centre / |centre|).
    let from = (-n.y).atan2(-n.x);
    let turn = (phi_meet - from).rem_euclid(TAU);
    let steps = (rho * turn / CONTOUR_SPACING_PX).ceil().max(1.0) as usize;
    let before = out.len();
    out.extend((0..steps).map(|k| {
        let a = from + turn * (k as f64 / steps as f64);
        centre + V::new(a.cos(), a.sin()) * rho
    }));
    // A free membrane that dips back below the edge line (a law far above the circle's at
    // a deep dimple) would cross the face: not an arc's job.
    if out[before..].iter().any(|p| p.y < start.y - 1e-9) {
        out.truncate(before);
        return None;
    }
    Some(phi_start + ahead)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn body() -> Body {
        Body {
            centre: Point2::new(560.0, 512.0),
            radius_px: 311.85 / 4.0,
            axis_y_px: 512.0,
            half_width_px: 12.5,
            um_per_px: 4.0,
            body_config: crate::embryo::EmbryoConfig::default().embryo,
            law: AlphaLaw {
                c0: 5.29055,
                c1: -0.00275147,
                c2: 1.573e-6,
            },
        }
    }

    #[test]
    fn law_matches_eq2_and_the_undeformed_circle_at_contact() {
        let law = body().law;
        let circle = 180.0 + 2.0 * (50.0f64 / 311.85).asin().to_degrees();
        assert!(
            (law.alpha_deg(0.0) - circle).abs() < 1e-4,
            "{}",
            law.alpha_deg(0.0)
        );
        assert!(
            (law.alpha_deg(800.0) - 60.1).abs() < 0.1,
            "{}",
            law.alpha_deg(800.0)
        );
    }

    #[test]
    fn depth_is_monotone_and_as_documented() {
        let b = body();
        let r = b.radius_px;
        let mut last = -1.0;
        for i in 0..=100 {
            let depth = b.depth_px(i as f64 * 10.0);
            assert!(depth > last);
            last = depth;
        }
        assert!((b.depth_px(800.0) / r - 0.544).abs() < 0.005);
        assert_eq!(b.depth_px(-5.0), 0.0);
    }

    #[test]
    fn before_contact_the_membrane_is_the_circle_and_the_tip_is_off() {
        let b = body();
        let m = b.membrane(-40.0);
        assert!(m.alpha_deg.is_none());
        for p in &m.contour {
            assert!((p.distance(&b.centre) - b.radius_px).abs() < 1e-9);
        }
        assert!((m.tip.x - (b.centre.x + b.radius_px + 10.0)).abs() < 1e-9);
    }

    #[test]
    fn at_first_contact_the_membrane_is_the_circle() {
        let b = body();
        let m = b.membrane(0.0);
        assert!((m.alpha_deg.unwrap() - b.law.alpha_deg(0.0)).abs() < 1e-12);
        for p in &m.contour {
            assert!((p.distance(&b.centre) - b.radius_px).abs() < 1e-9, "{p:?}");
        }
    }

    /// The radius of the upper free-membrane arc at `d_um`: the circle through three of its
    /// points.
    fn free_arc_radius(b: &Body, d_um: f64) -> f64 {
        let m = b.membrane(d_um);
        let local: Vec<V> = m
            .contour
            .iter()
            .map(|p| V::new(p.x - b.centre.x, b.centre.y - p.y))
            .collect();
        let edge = local
            .iter()
            .position(|p| (p.y - b.axis_v() - b.half_width_px).abs() < 1e-9)
            .unwrap();
        let rejoin = (edge..local.len())
            .find(|&i| (local[i].norm() - b.radius_px).abs() < 1e-9)
            .unwrap();
        let arc = &local[edge..rejoin];
        let (p, q, s) = (arc[0], arc[arc.len() / 2], arc[arc.len() - 1]);
        let det = 2.0 * cross(q - p, s - p);
        let (pq, ps) = ((q - p).norm_squared(), (s - p).norm_squared());
        let centre = p + V::new((s - p).y * pq - (q - p).y * ps, (q - p).x * ps - (s - p).x * pq) / det;
        (p - centre).norm()
    }

    #[test]
    fn the_free_membrane_is_an_arc_tangent_to_the_circle() {
        // Upper side at d = 200 µm: the points from the edge point to the rejoin point lie on
        // one circle (equidistant from its centre), which touches the embryo's from inside.
        let b = body();
        // As the module docs say: half the radius at 200 µm, 0.42 r at the deepest.
        for (d, rho_share) in [(200.0, [0.45, 0.55]), (800.0, [0.38, 0.46])] {
            let rho = free_arc_radius(&b, d);
            assert!(
                rho > rho_share[0] * b.radius_px && rho < rho_share[1] * b.radius_px,
                "d {d}: {rho} of {}",
                b.radius_px
            );
        }
        let m = b.membrane(200.0);
        let local: Vec<V> = m
            .contour
            .iter()
            .map(|p| V::new(p.x - b.centre.x, b.centre.y - p.y))
            .collect();
        let r = b.radius_px;
        let edge = local
            .iter()
            .position(|p| (p.y - b.axis_v() - b.half_width_px).abs() < 1e-9)
            .unwrap();
        let rejoin = (edge..local.len())
            .find(|&i| (local[i].norm() - r).abs() < 1e-9)
            .unwrap();
        let arc = &local[edge..rejoin];
        assert!(arc.len() > 20, "{}", arc.len());
        // The circle through the first, middle and last points.
        let (p, q, s) = (arc[0], arc[arc.len() / 2], arc[arc.len() - 1]);
        let det = 2.0 * cross(q - p, s - p);
        let (pq, ps) = ((q - p).norm_squared(), (s - p).norm_squared());
        let centre = p + V::new((s - p).y * pq - (q - p).y * ps, (q - p).x * ps - (s - p).x * pq) / det;
        let rho = (p - centre).norm();
        for a in arc {
            assert!(((a - centre).norm() - rho).abs() < 1e-6, "{a:?}");
        }
        assert!(
            (centre.norm() + rho - r).abs() < 1e-6,
            "internally tangent: {} + {rho} vs {r}",
            centre.norm()
        );
        assert!(rho < r && rho > 0.3 * r, "{rho} of {r}");
    }
}
