//! The true membrane contour for a pipette displacement `d`.
//!
//! Work is in a local frame about the undeformed centre, u right and v *up* (so angles are
//! counter-clockwise as displayed), in pixels. For `d < 0` the membrane is the undeformed
//! circle. For `d ≥ 0` it is, counter-clockwise from the contact point:
//! 1. the **contact face**: the pipette's flat end face `u = u_tip`, from the axis to the upper
//!    edge `E↑ = (u_tip, v_axis + w)`, where `u_tip` is the undeformed contact point moved in by
//!    the dimple depth `δ(d) = limit·r·d / (d + d_half)` ([`depth_um`]; defaults 0.85 and
//!    450 µm: δ(100 µm) = 0.15 r, δ(400) = 0.40 r, δ(800) = 0.54 r, δ'(0) = 0.59);
//! 2. the upper **free membrane**: a straight wall for 20 px (or half the way to the rejoin
//!    point, if shorter), then a cubic Bézier, leaving `E↑` along the ray that makes the
//!    measured dimple angle equal the law (the rays at `E↑`/`E↓` are `β₀ ± α/2`, `β₀` the
//!    bisector of the undeformed circle's tangents at the two edge lines, 0 on a centred axis)
//!    and meeting the circle tangentially at `J↑`;
//! 3. the undeformed **arc** from `J↑` round the back (holding pipette side) to `J↓`;
//! 4. the lower free membrane (mirror construction) and the lower half of the contact face.
//!
//! `J` lies beyond the point where the wall ray leaves the circle by a shoulder that widens
//! with the turn the membrane must make there, so a deep dimple has straight walls and rounded
//! shoulders. When the turn is large the Bézier is the degree-raised parabola through the
//! intersection of the two end tangents (convex, no self-crossing); for small turns, where that
//! intersection runs off, the handles blend to a third of the chord; either way each handle is
//! kept within a quarter and the whole of the chord, so no turn folds into a kink at an end.
//! The curve is C1 except at the two edge corners.
//!
//! At small `d` the law may ask for more than the undeformed circle's `180° + 2 asin(w/r)`: then
//! the wall leaves the edge steeper than the circle and the membrane next to the pipette is
//! flatter than the circle, so the contact cap stands proud of its neighbours (a "contact
//! bulge" under 1 px at d = 0 that the dimple swallows as it deepens). At `d = 0` the face
//! corners lie `r − sqrt(r² − w²)` (≈ 1 px) outside the circle.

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

/// Shoulder between the wall's exit from the circle and the rejoin point, radians of arc: a
/// minimum plus a share of the turn (radians) the membrane makes there.
const SHOULDER_MIN_RAD: f64 = 12.0 * std::f64::consts::PI / 180.0;
const SHOULDER_PER_TURN: f64 = 0.35;
/// Bézier handles blend from a third of the chord to the parabola's as the sine of the angle
/// between the end tangents goes from the first to the second value.
const PARABOLA_FROM_SIN: f64 = 0.17;
const PARABOLA_FULL_SIN: f64 = 0.42;
/// The free membrane leaves each pipette edge along a straight wall this long, px, or this
/// share of the distance to where it rejoins the circle, whichever is shorter.
const STRAIGHT_WALL_PX: f64 = 20.0;
const STRAIGHT_SHARE_OF_CHORD: f64 = 0.5;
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
        let edge_upper = V::new(u_tip, v_axis + w);
        let edge_lower = V::new(u_tip, v_axis - w);

        push_segment(&mut out, tip, edge_upper);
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
        push_segment(&mut face, edge_lower, tip);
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

/// Points from `a` towards `b` (excluding `b`), at most [`CONTOUR_SPACING_PX`] apart.
fn push_segment(out: &mut Vec<V>, a: V, b: V) {
    let n = ((b - a).norm() / CONTOUR_SPACING_PX).ceil().max(1.0) as usize;
    out.extend((0..n).map(|k| a + (b - a) * (k as f64 / n as f64)));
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
/// the circle of radius `r` (excluded); returns the rejoin polar angle.
fn push_free_membrane(out: &mut Vec<V>, r: f64, edge: V, theta: f64) -> f64 {
    let dir = V::new(theta.cos(), theta.sin());
    // Where the wall ray leaves the circle (the far root), or its closest approach when it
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

    // The membrane leaves the edge straight for a while, so its angle there is what a camera
    // a few µm per pixel can see (a turn within a pixel or two of the edge could not be).
    let straight = STRAIGHT_WALL_PX.min(STRAIGHT_SHARE_OF_CHORD * (rejoin - edge).norm());
    push_segment(out, edge, edge + dir * straight);
    let edge = edge + dir * straight;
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

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn body() -> Body {
        Body {
            centre: Point2::new(560.0, 512.0),
            radius_px: 312.8 / 4.0,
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
        let circle = 180.0 + 2.0 * (50.0f64 / 312.8).asin().to_degrees();
        assert!(
            (law.alpha_deg(0.0) - circle).abs() < 0.1,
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
}
