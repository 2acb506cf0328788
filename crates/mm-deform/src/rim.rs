//! Refinement of Snake points onto the membrane rim, and the pipette's footprint.
//!
//! The Snake settles on the edge of the enhanced (binary) embryo, which lies on the outer side
//! of the dark rim; the true membrane is the rim's centre line. Each point is moved along the
//! contour's normal to the sub-pixel intensity minimum of the flattened image within
//! `±search_px` (samples every `step_px`, bilinear; the line through the search's two ends
//! subtracted, then a parabola through the three lowest around the minimum). No blur first:
//! blurring a dark line next to a darker interior pulls its minimum inwards (0.4 px with a
//! 5×5 binomial on the simulator's frames, 0.1 px without), and the sloping background left
//! in the samples pulls it too, which the subtracted line undoes. A point is left where it is
//! when the minimum is at the end of the search (no rim there) or not `min_contrast` darker
//! than both ends.
//!
//! Where the pipette's end face presses on the membrane, the rim is hidden against the face:
//! points at the face, and points in front of it (within `contact_px`) whose search meets
//! the pipette before any rim, are put on the face (`x = tip_x`: the contact segment follows
//! the pipette end). No sample of any search is taken inside the pipette (a dark wall is not
//! the rim).

use mm_core::{Point2, Px};
use mm_vision::filters::Plane;

use crate::error::{check_range, DeformError};

/// Pad around the pipette's footprint where rim samples are not taken, px.
const FOOTPRINT_PAD_PX: f64 = 1.5;

/// Parameters of the rim refinement.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RimParams {
    /// Half-length of the search along the normal, px.
    pub search_px: f64,
    /// Sample spacing along the normal, px.
    pub step_px: f64,
    /// The minimum must be this much darker than both ends of the search, grey levels.
    pub min_contrast: f64,
    /// Points inside the pipette's band within this distance in front of the end face, whose
    /// rim search finds no rim before it reaches the pipette, are in contact and put on the
    /// face, px.
    pub contact_px: f64,
}

impl Default for RimParams {
    fn default() -> Self {
        Self {
            search_px: 4.0,
            step_px: 0.5,
            min_contrast: 6.0,
            contact_px: 4.0,
        }
    }
}

impl RimParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), DeformError> {
        check_range("rim.search_px", self.search_px, 0.5, 100.0)?;
        check_range("rim.step_px", self.step_px, 0.05, self.search_px)?;
        check_range("rim.min_contrast", self.min_contrast, 0.0, 255.0)?;
        check_range("rim.contact_px", self.contact_px, 0.0, 100.0)
    }
}

/// The injection pipette as a half-infinite band: `x ≥ tip_x`, `|y − axis_y| ≤ half_width`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PipetteFootprint {
    /// End face, image x.
    pub tip_x_px: f64,
    /// Axis, image y.
    pub axis_y_px: f64,
    /// Outer radius `w`, px.
    pub half_width_px: f64,
}

impl PipetteFootprint {
    /// Whether `p` lies inside the footprint grown by `pad` px.
    pub fn contains(&self, p: Point2<Px>, pad: f64) -> bool {
        p.x > self.tip_x_px - pad && (p.y - self.axis_y_px).abs() < self.half_width_px + pad
    }

    /// Whether `p` is on the contact segment: within the band and no more than `contact_px`
    /// in front of the face (or behind it, inside the pipette).
    pub fn in_contact(&self, p: Point2<Px>, contact_px: f64) -> bool {
        (p.y - self.axis_y_px).abs() <= self.half_width_px && p.x >= self.tip_x_px - contact_px
    }

    /// `p` moved out of the footprint onto its nearest edge (the face or a side).
    pub fn push_out(&self, p: Point2<Px>) -> Point2<Px> {
        if !self.contains(p, 0.0) {
            return p;
        }
        let to_face = p.x - self.tip_x_px;
        let to_top = p.y - (self.axis_y_px - self.half_width_px);
        let to_bottom = self.axis_y_px + self.half_width_px - p.y;
        if to_face <= to_top && to_face <= to_bottom {
            Point2::new(self.tip_x_px, p.y)
        } else if to_top <= to_bottom {
            Point2::new(p.x, self.axis_y_px - self.half_width_px)
        } else {
            Point2::new(p.x, self.axis_y_px + self.half_width_px)
        }
    }
}

/// What one refinement did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RimStats {
    /// Points moved onto the rim.
    pub refined: usize,
    /// Points put on the pipette's end face.
    pub on_face: usize,
    /// Points left where they were.
    pub kept: usize,
}

/// Bilinear sample of `plane` at `(u, v)` (plane coordinates), `None` outside.
fn sample(plane: &Plane<u8>, u: f64, v: f64) -> Option<f64> {
    let (w, h) = (plane.width() as usize, plane.height() as usize);
    if !(u >= 0.0 && v >= 0.0) || u > (w - 1) as f64 || v > (h - 1) as f64 || w < 2 || h < 2 {
        return None;
    }
    let (x0, y0) = ((u as usize).min(w - 2), (v as usize).min(h - 2));
    let (fx, fy) = (u - x0 as f64, v - y0 as f64);
    let data = plane.as_slice();
    let at = |x: usize, y: usize| f64::from(data[y * w + x]);
    let top = at(x0, y0) + (at(x0 + 1, y0) - at(x0, y0)) * fx;
    let bottom = at(x0, y0 + 1) + (at(x0 + 1, y0 + 1) - at(x0, y0 + 1)) * fx;
    Some(top + (bottom - top) * fy)
}

/// The refinement with its buffers.
#[derive(Clone, Debug, Default)]
pub struct RimRefiner {
    samples: Vec<f64>,
    moved: Vec<Point2<Px>>,
}

impl RimRefiner {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Refines the closed contour `points` in place on `image`, a ROI whose top-left pixel
    /// is at `origin` in the frame (see the module docs).
    pub fn refine(
        &mut self,
        points: &mut [Point2<Px>],
        image: &Plane<u8>,
        origin: (u32, u32),
        footprint: Option<&PipetteFootprint>,
        params: &RimParams,
    ) -> RimStats {
        self.refine_where(points, image, origin, footprint, params, |_| true)
    }

    /// [`RimRefiner::refine`] of the points for which `selected` holds; the others are kept
    /// (and still give the normals of their neighbours).
    pub fn refine_where(
        &mut self,
        points: &mut [Point2<Px>],
        image: &Plane<u8>,
        origin: (u32, u32),
        footprint: Option<&PipetteFootprint>,
        params: &RimParams,
        selected: impl Fn(Point2<Px>) -> bool,
    ) -> RimStats {
        let n = points.len();
        let mut stats = RimStats::default();
        if n < 3 {
            return stats;
        }
        let (ox, oy) = (f64::from(origin.0), f64::from(origin.1));
        let steps = (params.search_px / params.step_px).round() as i64;
        self.moved.clear();
        for k in 0..n {
            let p = points[k];
            if !selected(p) {
                self.moved.push(p);
                stats.kept += 1;
                continue;
            }
            // At or behind the face: in contact, nothing to look for.
            if let Some(fp) = footprint.filter(|fp| fp.in_contact(p, FOOTPRINT_PAD_PX)) {
                self.moved.push(Point2::new(fp.tip_x_px, p.y));
                stats.on_face += 1;
                continue;
            }
            let (prev, next) = (points[(k + n - 1) % n], points[(k + 1) % n]);
            let (tx, ty) = (next.x - prev.x, next.y - prev.y);
            let len = tx.hypot(ty);
            if !(len > 0.0 && len.is_finite()) {
                self.moved.push(p);
                stats.kept += 1;
                continue;
            }
            let (nx, ny) = (-ty / len, tx / len);
            self.samples.clear();
            let mut any_blocked = false;
            for i in -steps..=steps {
                let s = i as f64 * params.step_px;
                let q = Point2::new(p.x + s * nx, p.y + s * ny);
                let blocked = footprint.is_some_and(|fp| fp.contains(q, FOOTPRINT_PAD_PX));
                any_blocked |= blocked;
                let v = if blocked {
                    None
                } else {
                    sample(image, q.x - ox, q.y - oy)
                };
                self.samples.push(v.unwrap_or(f64::NAN));
            }
            match (self.minimum(params), footprint) {
                (Some(offset), _) => {
                    let s = (offset - steps as f64) * params.step_px;
                    self.moved.push(Point2::new(p.x + s * nx, p.y + s * ny));
                    stats.refined += 1;
                }
                // No rim before the pipette cut the search: the membrane is on the face.
                (None, Some(fp)) if any_blocked && fp.in_contact(p, params.contact_px) => {
                    self.moved.push(Point2::new(fp.tip_x_px, p.y));
                    stats.on_face += 1;
                }
                (None, _) => {
                    self.moved.push(p);
                    stats.kept += 1;
                }
            }
        }
        points.copy_from_slice(&self.moved);
        stats
    }

    /// Sub-pixel index of the rim along the search: the minimum of the samples less the line
    /// through the search's ends, when the raw minimum is `min_contrast` darker than both
    /// ends, the detrended one as far below their line, interior, with valid neighbours.
    /// Across the rim the background slopes (darker interior, brighter medium, a dark pipette
    /// wall nearby); a dark line on a slope has its minimum pulled downhill, by 0.1-0.2 px
    /// here, which the line removes.
    fn minimum(&mut self, params: &RimParams) -> Option<f64> {
        let s = &mut self.samples;
        let i0 = s.iter().position(|v| !v.is_nan())?;
        let i1 = s.iter().rposition(|v| !v.is_nan())?;
        let (first, last) = (s[i0], s[i1]);
        let darkest = s
            .iter()
            .copied()
            .filter(|v| !v.is_nan())
            .fold(f64::INFINITY, f64::min);
        if first - darkest < params.min_contrast || last - darkest < params.min_contrast || i1 == i0 {
            return None;
        }
        let slope = (last - first) / (i1 - i0) as f64;
        for (i, v) in s.iter_mut().enumerate() {
            *v -= first + slope * (i as f64 - i0 as f64);
        }
        let (mut best, mut at) = (f64::INFINITY, usize::MAX);
        for (i, &v) in s.iter().enumerate() {
            if v < best {
                best = v;
                at = i;
            }
        }
        if at == usize::MAX || at == 0 || at + 1 >= s.len() {
            return None;
        }
        let (l, c, r) = (s[at - 1], s[at], s[at + 1]);
        // Contrasted against the ends' line too (the ends are 0 now).
        if l.is_nan() || r.is_nan() || -c < params.min_contrast {
            return None;
        }
        let curvature = l - 2.0 * c + r;
        let delta = if curvature > 0.0 {
            (0.5 * (l - r) / curvature).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        Some(at as f64 + delta)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn points_move_to_a_dark_ring_and_onto_the_face() {
        // A dark ring of radius 20 around (30, 30) on a 60×60 plane.
        let mut plane = Plane::<u8>::new(60, 60).unwrap();
        for y in 0..60u32 {
            for (x, v) in plane.row_mut(y).iter_mut().enumerate() {
                let r = (x as f64 - 30.0).hypot(f64::from(y) - 30.0);
                *v = (180.0 - 100.0 * (-0.5 * ((r - 20.0) / 1.2).powi(2)).exp()) as u8;
            }
        }
        let mut pts: Vec<Point2<Px>> = (0..40)
            .map(|k| {
                let t = f64::from(k) / 40.0 * std::f64::consts::TAU;
                Point2::new(100.0 + 30.0 + 22.0 * t.cos(), 10.0 + 30.0 + 22.0 * t.sin())
            })
            .collect();
        let mut refiner = RimRefiner::new();
        let face = PipetteFootprint {
            tip_x_px: 150.5,
            axis_y_px: 40.0,
            half_width_px: 4.0,
        };
        let stats = refiner.refine(&mut pts, &plane, (100, 10), Some(&face), &RimParams::default());
        assert!(stats.on_face >= 1 && stats.refined > 30, "{stats:?}");
        for p in &pts {
            let r = (p.x - 130.0).hypot(p.y - 40.0);
            if face.in_contact(*p, 0.0) {
                assert_eq!(p.x, 150.5);
            } else {
                assert!((r - 20.0).abs() < 0.3, "{p:?} at {r}");
            }
        }
        assert_eq!(face.push_out(Point2::new(152.0, 41.0)), Point2::new(150.5, 41.0));
        assert_eq!(face.push_out(Point2::new(170.0, 43.0)), Point2::new(170.0, 44.0));
    }
}
