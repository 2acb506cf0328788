//! Cells as explicit bodies, for the stroma and loose architectures.
//!
//! Each cell is a spindle or an oval drawn in a chart of its own: the coordinates of the
//! stroma's flow field (so that it bends with its bundle), the elliptical coordinates around a
//! lumen (so that a lining cell hugs the rim), or a rotated frame. In its chart a body is
//! centred at `u = 0, v = v0`, `2·half_length` long, with the half width
//! `half_width·(1 − t²)^profile` at `t = u / half_length` (profile ½ is an ellipse, 1 has pointed
//! ends).
//!
//! Bodies are placed one at a time ([`Placer`]) and accepted only where none of their pixels
//! lies within the gap of a body placed before or on a pixel kept free (a lumen, a cleft): the
//! labels never overlap, each is one region, and every cell keeps a margin of matrix or clear
//! space that a cut can run in. Painting ([`paint_bodies`]) follows once tears are known.

use super::stain::{
    Canvas, FIBRE_WEIGHT, MEMBRANE_HAEMATOXYLIN_GAIN, MEMBRANE_VARIATION, MOTTLE_WEIGHT, NUCLEAR_RIM_GAIN,
    NUCLEOLUS_DIAMETER_UM, NUCLEOLUS_GAIN, NUCLEUS_EOSIN_FRACTION,
};
use super::TissueParams;
use crate::rng::SimRng;
use crate::specimen::noise::{smoothstep, Tile, TILE_SIZE};
use crate::specimen::outline::Outline;

/// Fibrils of the cytoplasm run along a body: its texture is this much finer across.
const FIBRIL_STRETCH: f64 = 3.0;
/// The membrane of a body is at most this fraction of its half width.
const MEMBRANE_SHARE: f64 = 0.3;

/// Per-pixel coordinates of the stroma's flow field (empty for other architectures).
#[derive(Default)]
pub(super) struct FlowCoords {
    /// Along the flow, px.
    pub(super) along: Vec<f32>,
    /// The stream function: constant along the flow, growing across it by about 1 per px.
    pub(super) across: Vec<f32>,
    /// `1 / |∇ across|`: turns differences of `across` into pixels.
    pub(super) scale: Vec<f32>,
}

/// A body's coordinate chart: `(u, v)` in pixels for an image point.
#[derive(Clone, Copy, Debug)]
pub(super) enum Chart {
    /// The stroma's flow field ([`FlowCoords`]): `u` along the bundles from `u0`, `v` across
    /// from the stream line `v0`.
    Flow { u0: f64, v0: f64 },
    /// Around the ellipse of a lumen centred at `(cx, cy)` with its major axis along
    /// `(cos, sin)`: `u` the arc along the rim (at the mean radius) from the elliptic angle
    /// `angle0`, `v` the distance out from the rim.
    Rim {
        cx: f64,
        cy: f64,
        cos: f64,
        sin: f64,
        semi_major: f64,
        semi_minor: f64,
        angle0: f64,
    },
    /// A frame at `(cx, cy)` rotated to `(cos, sin)`.
    Straight { cx: f64, cy: f64, cos: f64, sin: f64 },
}

impl Chart {
    /// `(u, v)` of the pixel `idx` at `(x, y)`.
    fn coords(&self, x: f64, y: f64, idx: usize, flow: &FlowCoords) -> (f64, f64) {
        match *self {
            Chart::Flow { u0, v0 } => (
                f64::from(flow.along[idx]) - u0,
                (f64::from(flow.across[idx]) - v0) * f64::from(flow.scale[idx]),
            ),
            Chart::Rim {
                cx,
                cy,
                cos,
                sin,
                semi_major,
                semi_minor,
                angle0,
            } => {
                let (dx, dy) = (x - cx, y - cy);
                let (ex, ey) = (
                    (dx * cos + dy * sin) / semi_major,
                    (dy * cos - dx * sin) / semi_minor,
                );
                let mean_radius = (semi_major * semi_minor).sqrt();
                let turn = wrap_angle(ey.atan2(ex) - angle0);
                (mean_radius * turn, (ex.hypot(ey) - 1.0) * mean_radius)
            }
            Chart::Straight { cx, cy, cos, sin } => {
                let (dx, dy) = (x - cx, y - cy);
                (dx * cos + dy * sin, dy * cos - dx * sin)
            }
        }
    }
}

/// `a` wrapped to `(−π, π]`.
fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

/// One cell's shape in its chart and the image box it can reach.
#[derive(Clone, Copy, Debug)]
pub(super) struct Body {
    pub(super) chart: Chart,
    /// Offset of the centre line across the chart, px.
    pub(super) v0: f64,
    pub(super) half_length: f64,
    pub(super) half_width: f64,
    /// Exponent of the width profile `(1 − t²)^profile`.
    pub(super) profile: f64,
    /// `(x_min, y_min, x_max, y_max)` in image pixels, not clipped.
    pub(super) bounds: (f64, f64, f64, f64),
    /// A point inside the body (its centre), image pixels.
    pub(super) centre: (f64, f64),
}

impl Body {
    /// How deep `(u, v)` lies inside the body, px: positive inside (exact across the body),
    /// negative outside (about minus the distance); None when it is surely below `-reach`.
    fn inner(&self, u: f64, v: f64, reach: f64) -> Option<f64> {
        let across = (v - self.v0).abs();
        // The width never exceeds half_width: skip the power far from the body.
        if across > self.half_width + reach || u.abs() > self.half_length + reach {
            return None;
        }
        let t = u.abs() / self.half_length;
        Some(if t < 1.0 {
            self.half_width * (1.0 - t * t).powf(self.profile) - across
        } else {
            -(u.abs() - self.half_length) - across
        })
    }

    /// A body in a [`Chart::Straight`] frame, its bounds exact.
    pub(super) fn straight(
        centre: (f64, f64),
        angle: f64,
        half_length: f64,
        half_width: f64,
        profile: f64,
    ) -> Self {
        let (cos, sin) = (angle.cos(), angle.sin());
        let (rx, ry) = (
            cos.abs() * half_length + sin.abs() * half_width,
            sin.abs() * half_length + cos.abs() * half_width,
        );
        Self {
            chart: Chart::Straight {
                cx: centre.0,
                cy: centre.1,
                cos,
                sin,
            },
            v0: 0.0,
            half_length,
            half_width,
            profile,
            bounds: (centre.0 - rx, centre.1 - ry, centre.0 + rx, centre.1 + ry),
            centre,
        }
    }

    /// The half width of a body of `area_px` with `half_length = aspect · half_width`: the area
    /// is `2·half_width·half_length·∫(1 − t²)^profile dt` over `[−1, 1]`.
    pub(super) fn half_width_for(area_px: f64, aspect: f64, profile: f64) -> f64 {
        (area_px / (2.0 * aspect * profile_integral(profile))).sqrt()
    }
}

/// `∫(1 − t²)^p dt` over `[−1, 1]` (π/2 for p = ½, 4/3 for p = 1), by the midpoint rule.
fn profile_integral(p: f64) -> f64 {
    const STEPS: usize = 200;
    (0..STEPS)
        .map(|k| {
            let t = -1.0 + (k as f64 + 0.5) * 2.0 / STEPS as f64;
            (1.0 - t * t).powf(p)
        })
        .sum::<f64>()
        * 2.0
        / STEPS as f64
}

/// Bodies placed so far on a `width × height` image.
pub(super) struct Placer {
    width: usize,
    height: usize,
    /// Per pixel: within the gap of a placed body, or kept free (a lumen, a cleft).
    pub(super) reserved: Vec<bool>,
    /// Per pixel: the placed body's index + 1, or 0.
    pub(super) owner: Vec<u32>,
    pub(super) bodies: Vec<Body>,
    /// Pixels in view covered by placed bodies.
    pub(super) area_px: usize,
}

impl Placer {
    pub(super) fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            reserved: vec![false; width * height],
            owner: vec![0; width * height],
            bodies: Vec::new(),
            area_px: 0,
        }
    }

    /// The body's bounds widened by `margin` px and clipped to the image, or None when they
    /// lie outside.
    fn pixel_box(&self, body: &Body, margin: f64) -> Option<(usize, usize, usize, usize)> {
        let (x0, y0, x1, y1) = body.bounds;
        let (x0, y0, x1, y1) = (x0 - margin, y0 - margin, x1 + margin, y1 + margin);
        let (w, h) = (self.width as f64, self.height as f64);
        if x1 < 0.0 || y1 < 0.0 || x0 > w - 1.0 || y0 > h - 1.0 || !(x0 <= x1 && y0 <= y1) {
            return None;
        }
        let clip = |v: f64, n: f64| v.clamp(0.0, n - 1.0) as usize;
        Some((
            clip(x0.floor(), w),
            clip(y0.floor(), h),
            clip(x1.ceil(), w),
            clip(y1.ceil(), h),
        ))
    }

    /// Places `body` unless one of its pixels is reserved or none is in view; reserves its
    /// pixels and those within `gap_px` of it. Returns whether it was placed.
    pub(super) fn place(&mut self, body: Body, gap_px: f64, flow: &FlowCoords) -> bool {
        let Some((x0, y0, x1, y1)) = self.pixel_box(&body, 0.0) else {
            return false;
        };
        // Most refusals come from the centre alone.
        let (cx, cy) = (body.centre.0.round(), body.centre.1.round());
        if (0.0..self.width as f64).contains(&cx)
            && (0.0..self.height as f64).contains(&cy)
            && self.reserved[cy as usize * self.width + cx as usize]
        {
            return false;
        }
        let mut inside = 0;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let idx = y * self.width + x;
                let (u, v) = body.chart.coords(x as f64, y as f64, idx, flow);
                if body.inner(u, v, 0.0).is_some_and(|inner| inner >= 0.0) {
                    if self.reserved[idx] {
                        return false;
                    }
                    inside += 1;
                }
            }
        }
        if inside == 0 {
            return false;
        }
        let id = self.bodies.len() as u32 + 1;
        // The gap reaches beyond the body's bounds.
        let Some((x0, y0, x1, y1)) = self.pixel_box(&body, gap_px.ceil()) else {
            return false;
        };
        for y in y0..=y1 {
            for x in x0..=x1 {
                let idx = y * self.width + x;
                let (u, v) = body.chart.coords(x as f64, y as f64, idx, flow);
                let Some(inner) = body.inner(u, v, gap_px) else {
                    continue;
                };
                if inner >= 0.0 {
                    self.owner[idx] = id;
                }
                if inner >= -gap_px {
                    self.reserved[idx] = true;
                }
            }
        }
        self.area_px += inside;
        self.bodies.push(body);
        true
    }

    /// Whether a disc of `radius` px at `(cx, cy)` misses every reserved pixel in view.
    pub(super) fn disc_is_free(&self, cx: f64, cy: f64, radius: f64) -> bool {
        let (w, h) = (self.width as i64, self.height as i64);
        let (x0, x1) = ((cx - radius).floor() as i64, (cx + radius).ceil() as i64);
        let (y0, y1) = ((cy - radius).floor() as i64, (cy + radius).ceil() as i64);
        (y0.max(0)..=y1.min(h - 1)).all(|y| {
            (x0.max(0)..=x1.min(w - 1)).all(|x| {
                (x as f64 - cx).hypot(y as f64 - cy) > radius || !self.reserved[(y * w + x) as usize]
            })
        })
    }
}

/// One body's stains and nucleus.
pub(super) struct BodyLook {
    eosin_od: f64,
    haematoxylin_od: f64,
    membrane_eosin_od: f64,
    texture_offset: (i64, i64),
    /// Width of the retraction cleft around the cell, px (0: none).
    cleft_px: f64,
    nucleus: Option<BodyNucleus>,
}

/// An irregular elliptical nucleus in its body's chart.
struct BodyNucleus {
    u: f64,
    v: f64,
    semi_along: f64,
    semi_across: f64,
    outline: Outline,
    haematoxylin_od: f64,
    chromatin_gain: f64,
    /// Centre `(u, v)` and radius, px.
    nucleolus: Option<(f64, f64, f64)>,
}

/// Where a body's nucleus goes, in its chart: centre and semi-axes, px.
#[derive(Clone, Copy, Debug)]
pub(super) struct NucleusPlace {
    pub(super) u: f64,
    pub(super) v: f64,
    pub(super) semi_along: f64,
    pub(super) semi_across: f64,
}

impl BodyLook {
    /// The stains of one cell (per-cell variation as in epithelium) and, unless the section
    /// misses it (`anucleate_fraction`), its nucleus at `place`; `cleft_px` wide retraction
    /// cleft for a share `gap_fraction` of the cells.
    pub(super) fn random(
        p: &TissueParams,
        place: NucleusPlace,
        cleft_px: f64,
        um_per_px: f64,
        rng: &mut SimRng,
    ) -> Self {
        let common = (p.stain_variation * rng.normal()).exp();
        let eosin = common * (0.7 * p.stain_variation * rng.normal()).exp();
        let haem = common * (0.7 * p.stain_variation * rng.normal()).exp();
        let offset_tile = |rng: &mut SimRng| rng.below(TILE_SIZE as u64) as i64;
        let texture_offset = (offset_tile(rng), offset_tile(rng));
        let cleft_px = if rng.uniform() < p.gap_fraction {
            cleft_px
        } else {
            0.0
        };
        let nucleus = (rng.uniform() >= p.anucleate_fraction).then(|| {
            let nucleolus = (rng.uniform() < p.nucleolus_fraction).then(|| {
                let r = 0.5 * rng.range(NUCLEOLUS_DIAMETER_UM.0, NUCLEOLUS_DIAMETER_UM.1) / um_per_px;
                let r = r.min(0.6 * place.semi_across);
                let along = rng.range(-0.3, 0.3) * place.semi_along;
                (place.u + along, place.v, r)
            });
            BodyNucleus {
                u: place.u,
                v: place.v,
                semi_along: place.semi_along,
                semi_across: place.semi_across,
                outline: Outline::random(rng, p.nucleus_irregularity),
                haematoxylin_od: p.haematoxylin_nucleus_od * haem * (0.25 * rng.normal()).exp(),
                chromatin_gain: rng.range(0.5, 1.5),
                nucleolus,
            }
        });
        Self {
            eosin_od: p.eosin_cytoplasm_od * eosin,
            haematoxylin_od: p.haematoxylin_cytoplasm_od * haem,
            membrane_eosin_od: p.eosin_membrane_od * eosin,
            texture_offset,
            cleft_px,
            nucleus,
        }
    }
}

/// The textures and per-pixel fields the painting reads.
pub(super) struct Paints<'a> {
    pub(super) fine: &'a Tile,
    pub(super) mottle: &'a Tile,
    pub(super) chromatin: &'a Tile,
    /// Stain unevenness per pixel.
    pub(super) stain: &'a [f32],
    /// 1 where the section is intact, 0 where torn.
    pub(super) present: &'a [f32],
    pub(super) flow: &'a FlowCoords,
    pub(super) membrane_px: f64,
}

/// Paints every placed body not `lost` over the matrix already on `canvas`: retraction clefts,
/// cytoplasm with fibrils and a membrane, nuclei; labels the pixels whose centre is inside.
pub(super) fn paint_bodies(
    p: &TissueParams,
    placer: &Placer,
    looks: &[BodyLook],
    lost: &[bool],
    paints: &Paints<'_>,
    canvas: &mut Canvas,
) {
    let width = placer.width;
    for (index, (body, look)) in placer.bodies.iter().zip(looks).enumerate() {
        let margin = look.cleft_px.ceil() + 1.0;
        let Some((x0, y0, x1, y1)) = (if lost[index] {
            None
        } else {
            placer.pixel_box(body, margin)
        }) else {
            continue;
        };
        let id = index as u32 + 1;
        let membrane_px = paints.membrane_px.min(MEMBRANE_SHARE * body.half_width);
        let (membrane_half_px, membrane_peak) = (0.5 * membrane_px + 0.5, membrane_px.min(1.0));
        for y in y0..=y1 {
            for x in x0..=x1 {
                let idx = y * width + x;
                let owner = placer.owner[idx];
                if paints.present[idx] == 0.0 || (owner != 0 && owner != id) {
                    continue;
                }
                let (u, v) = body.chart.coords(x as f64, y as f64, idx, paints.flow);
                let Some(inner) = body.inner(u, v, look.cleft_px + 0.5) else {
                    continue;
                };
                let (xi, yi) = (x as i64, y as i64);
                if inner <= -0.5 {
                    if look.cleft_px > 0.0 && inner > -0.5 - look.cleft_px {
                        // The retraction cleft: the matrix shrank away from the cell.
                        let keep = 1.0 - smoothstep(-0.5 - look.cleft_px, -1.5, inner) as f32;
                        canvas.eosin[idx] *= keep;
                        canvas.haematoxylin[idx] *= keep;
                        canvas.tissue[idx] *= keep;
                    }
                    continue;
                }
                let s = f64::from(paints.stain[idx]);
                let alpha = (inner + 0.5).clamp(0.0, 1.0);
                let fibrils = f64::from(paints.fine.at(
                    u as i64 + look.texture_offset.0,
                    (v * FIBRIL_STRETCH) as i64 + look.texture_offset.1,
                ));
                let blotches = f64::from(
                    paints
                        .mottle
                        .at(xi + look.texture_offset.1, yi + look.texture_offset.0),
                );
                let texture = FIBRE_WEIGHT * fibrils + MOTTLE_WEIGHT * blotches;
                let eosin = look.eosin_od * (1.0 + p.texture_strength * texture).max(0.1);
                let membrane = (1.0 - ((inner - 0.5 * membrane_px) / membrane_half_px).powi(2)).max(0.0)
                    * membrane_peak
                    * (1.0 + MEMBRANE_VARIATION * f64::from(paints.mottle.at(xi + 503, yi + 17))).max(0.0);
                let mut e = s * (eosin + (look.membrane_eosin_od - eosin).max(0.0) * membrane);
                let mut h = s * look.haematoxylin_od * (1.0 + (MEMBRANE_HAEMATOXYLIN_GAIN - 1.0) * membrane);
                let mut in_nucleus = false;
                if let Some(n) = &look.nucleus {
                    let inside = (inner - membrane_px + 0.5).clamp(0.0, 1.0);
                    let (a, b) = ((u - n.u) / n.semi_along, (v - n.v) / n.semi_across);
                    let rho = a.hypot(b);
                    let (c, sn) = if rho > 1e-9 {
                        (a / rho, b / rho)
                    } else {
                        (1.0, 0.0)
                    };
                    let relative = rho / n.outline.radius(c, sn);
                    let beta = ((1.0 - relative) * n.semi_across + 0.5).clamp(0.0, 1.0) * inside;
                    if beta > 0.0 {
                        let clumping = 0.5 * p.chromatin_strength * n.chromatin_gain;
                        let grain = smoothstep(
                            -0.8,
                            1.6,
                            f64::from(paints.chromatin.at(xi, yi + 7 * i64::from(id))),
                        );
                        let rim = 1.0 + NUCLEAR_RIM_GAIN * smoothstep(0.75, 1.0, relative);
                        let mut haem = n.haematoxylin_od * (1.0 - clumping + 2.0 * clumping * grain) * rim;
                        let mut eosin_here = NUCLEUS_EOSIN_FRACTION * look.eosin_od;
                        if let Some((nu, nv, nr)) = n.nucleolus {
                            let gamma = ((1.0 - (u - nu).hypot(v - nv) / nr) * nr + 0.5).clamp(0.0, 1.0);
                            haem += NUCLEOLUS_GAIN * n.haematoxylin_od * gamma;
                            eosin_here += look.eosin_od * gamma;
                        }
                        h += (s * haem - h) * beta;
                        e += (s * eosin_here - e) * beta;
                        in_nucleus = beta >= 0.5;
                    }
                }
                let blend = |old: f32, new: f64| (f64::from(old) * (1.0 - alpha) + new * alpha) as f32;
                canvas.eosin[idx] = blend(canvas.eosin[idx], e);
                canvas.haematoxylin[idx] = blend(canvas.haematoxylin[idx], h);
                canvas.tissue[idx] = blend(canvas.tissue[idx], 1.0);
                if inner >= 0.0 {
                    canvas.labels[idx] = id;
                    canvas.nucleus[idx] = in_nucleus;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_integral_matches_closed_forms() {
        assert!((profile_integral(0.5) - std::f64::consts::FRAC_PI_2).abs() < 1e-3);
        assert!((profile_integral(1.0) - 4.0 / 3.0).abs() < 1e-3);
    }

    #[test]
    fn a_placed_body_keeps_its_gap_and_reserved_pixels_refuse_bodies() {
        let flow = FlowCoords::default();
        let mut placer = Placer::new(80, 60);
        let a = Body::straight((30.0, 30.0), 0.0, 15.0, 5.0, 0.5);
        assert!(placer.place(a, 3.0, &flow));
        // Touching a's gap: refused. Beyond it: placed.
        assert!(!placer.place(Body::straight((52.0, 30.0), 0.0, 5.0, 3.0, 0.5), 3.0, &flow));
        assert!(placer.place(Body::straight((56.0, 30.0), 0.0, 5.0, 3.0, 0.5), 3.0, &flow));
        assert_eq!(placer.bodies.len(), 2);
        assert!(placer.owner.iter().filter(|&&o| o == 1).count() > 200);
        // Wholly outside the view: refused.
        assert!(!placer.place(Body::straight((200.0, 30.0), 0.0, 5.0, 3.0, 0.5), 3.0, &flow));
    }

    #[test]
    fn the_rim_chart_measures_along_and_out_from_a_circle() {
        let chart = Chart::Rim {
            cx: 50.0,
            cy: 50.0,
            cos: 1.0,
            sin: 0.0,
            semi_major: 20.0,
            semi_minor: 20.0,
            angle0: 0.0,
        };
        let flow = FlowCoords::default();
        let (u, v) = chart.coords(73.0, 50.0, 0, &flow);
        assert!(u.abs() < 1e-9 && (v - 3.0).abs() < 1e-9, "{u} {v}");
        let (u, v) = chart.coords(50.0, 70.0, 0, &flow);
        assert!((u - 20.0 * std::f64::consts::FRAC_PI_2).abs() < 1e-9 && v.abs() < 1e-9);
        assert!((wrap_angle(3.5 * std::f64::consts::PI) + 0.5 * std::f64::consts::PI).abs() < 1e-12);
    }
}
