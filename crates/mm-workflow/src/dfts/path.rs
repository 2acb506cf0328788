//! The user's path for the DFTS servo: its vertices in pixels or in µm from the tip, the checks
//! against the field of view, the segment names, and its timing as a servo reference.
//!
//! A path is a polyline of at least two vertices; its segments are named `A`, `B`, `C`, … in
//! order (the DFTS paper's square is four linear paths A–D). It is *closed* when it ends where
//! it started. Reading one from a file (CSV, SVG) is the caller's job.

use mm_calib::{ImageUm, PixelScale};
use mm_core::{Point2, Px, Um, Vector2};
use serde::Serialize;

use crate::config::ConfigError;

/// Consecutive vertices closer than this (in the path's unit) would make a segment without a
/// direction.
const MIN_SEGMENT_LENGTH: f64 = 1e-6;

/// The vertices as given.
#[derive(Clone, Debug, PartialEq)]
pub enum Vertices {
    /// Image pixels, absolute (where the tip should go on the display).
    Px(Vec<Point2<Px>>),
    /// Micrometres along the image axes from the tip at the start of the servo.
    UmFromTip(Vec<Vector2<ImageUm>>),
}

/// A path to follow.
#[derive(Clone, Debug, PartialEq)]
pub struct DftsPath {
    /// Where it came from, for messages (a file and its element, or "drawn in the browser").
    pub source: String,
    /// The vertices in order.
    pub vertices: Vertices,
}

/// What a report says about the path.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PathSummary {
    /// Where it came from.
    pub source: String,
    /// `px` or `um_from_tip`.
    pub unit: &'static str,
    /// Vertices.
    pub vertices: usize,
    /// Segments.
    pub segments: usize,
    /// Ends where it started.
    pub closed: bool,
}

fn distance(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// The name of segment `index` (0-based): A … Z, then AA, AB, ….
pub fn segment_name(index: usize) -> String {
    crate::trace::SegmentId(index).name()
}

impl DftsPath {
    /// A checked path: at least two vertices, no zero-length segment.
    pub fn new(source: impl Into<String>, vertices: Vertices) -> Result<Self, ConfigError> {
        let path = Self {
            source: source.into(),
            vertices,
        };
        path.check_shape()?;
        Ok(path)
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        match &self.vertices {
            Vertices::Px(v) => v.len(),
            Vertices::UmFromTip(v) => v.len(),
        }
    }

    /// True with no vertex (a checked path has at least two).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The unit's name as written in the report.
    pub fn unit_name(&self) -> &'static str {
        match self.vertices {
            Vertices::Px(_) => "px",
            Vertices::UmFromTip(_) => "um_from_tip",
        }
    }

    /// Whether the path ends where it started.
    pub fn is_closed(&self) -> bool {
        let raw = self.raw();
        raw.len() > 2 && distance(raw[0], raw[raw.len() - 1]) < MIN_SEGMENT_LENGTH
    }

    /// What a report says about it.
    pub fn summary(&self) -> PathSummary {
        PathSummary {
            source: self.source.clone(),
            unit: self.unit_name(),
            vertices: self.len(),
            segments: self.len().saturating_sub(1),
            closed: self.is_closed(),
        }
    }

    fn raw(&self) -> Vec<(f64, f64)> {
        match &self.vertices {
            Vertices::Px(v) => v.iter().map(|p| (p.x, p.y)).collect(),
            Vertices::UmFromTip(v) => v.iter().map(|p| (p.x, p.y)).collect(),
        }
    }

    fn check_shape(&self) -> Result<(), ConfigError> {
        let raw = self.raw();
        if raw.len() < 2 {
            return Err(ConfigError::new(
                "path",
                format!(
                    "the path in {} has {} vertex(es); it needs at least 2 (one segment)",
                    self.source,
                    raw.len()
                ),
            ));
        }
        for (i, w) in raw.windows(2).enumerate() {
            if distance(w[0], w[1]) < MIN_SEGMENT_LENGTH {
                return Err(ConfigError::new(
                    "path",
                    format!(
                        "vertices {} and {} of the path in {} are the same point ({}, {}): segment {} has no length",
                        i + 1,
                        i + 2,
                        self.source,
                        w[0].0,
                        w[0].1,
                        segment_name(i)
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The vertices in image pixels: as given, or the tip at `tip_px` plus the µm offsets at the
    /// nominal pixel size.
    pub fn to_px(&self, tip_px: Point2<Px>, scale: PixelScale) -> Vec<Point2<Px>> {
        match &self.vertices {
            Vertices::Px(v) => v.clone(),
            Vertices::UmFromTip(v) => {
                let px_from_um = scale.px_from_image_um();
                v.iter()
                    .map(|d| tip_px + px_from_um.transform_vector(*d))
                    .collect()
            }
        }
    }

    /// Checks that every vertex in pixels lies inside a `width × height` image at least
    /// `margin_px` from its edges (the tracker's template must fit around the tip). A
    /// polyline inside the (convex) margin rectangle stays inside it.
    pub fn check_in_view(
        &self,
        vertices_px: &[Point2<Px>],
        width: u32,
        height: u32,
        margin_px: f64,
    ) -> Result<(), ConfigError> {
        let (w, h) = (f64::from(width), f64::from(height));
        for (i, p) in vertices_px.iter().enumerate() {
            let inside = p.x >= margin_px - 0.5
                && p.y >= margin_px - 0.5
                && p.x <= w - 0.5 - margin_px
                && p.y <= h - 0.5 - margin_px;
            if !inside {
                let given = match &self.vertices {
                    Vertices::Px(_) => String::new(),
                    Vertices::UmFromTip(v) => {
                        format!(" (given as {:.1}, {:.1} µm from the tip)", v[i].x, v[i].y)
                    }
                };
                return Err(ConfigError::new(
                    "path",
                    format!(
                        "vertex {} of the path lies at ({:.1}, {:.1}) px{given}, outside the {width}x{height} px \
                         field of view less a {margin_px:.0} px margin for the tracker's template: {}",
                        i + 1,
                        p.x,
                        p.y,
                        self.source
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Checks what can be checked before the tip is found: pixel vertices inside the view, µm
    /// offsets spanning no more than the view.
    pub fn check_fits_view(
        &self,
        width: u32,
        height: u32,
        margin_px: f64,
        scale: PixelScale,
    ) -> Result<(), ConfigError> {
        match &self.vertices {
            Vertices::Px(v) => self.check_in_view(v, width, height, margin_px),
            Vertices::UmFromTip(v) => {
                let span = |f: fn(&Vector2<ImageUm>) -> f64| {
                    let lo = v.iter().map(f).fold(f64::INFINITY, f64::min);
                    let hi = v.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
                    hi - lo
                };
                let upp = scale.um_per_px();
                let (max_w, max_h) = (
                    (f64::from(width) - 1.0 - 2.0 * margin_px) * upp,
                    (f64::from(height) - 1.0 - 2.0 * margin_px) * upp,
                );
                let (sx, sy) = (span(|p| p.x), span(|p| p.y));
                if sx > max_w || sy > max_h {
                    return Err(ConfigError::new(
                        "path",
                        format!(
                            "the path spans {sx:.1} x {sy:.1} µm but the field of view less the tracker's margin is \
                             {max_w:.1} x {max_h:.1} µm ({width}x{height} px at {upp:.3} µm/px): {}",
                            self.source
                        ),
                    ));
                }
                Ok(())
            }
        }
    }
}

/// What a reference sample belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Leg {
    /// Getting from where the tip is to the path's first vertex.
    Transit,
    /// Segment `index` of the path (0 = A).
    Segment(usize),
}

/// One control period of the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefSample {
    /// Where the tip should be, robot µm.
    pub point: Point2<Um>,
    /// The leg it belongs to.
    pub leg: Leg,
    /// True while holding at the leg's end (the servo catches up before the next leg).
    pub dwell: bool,
}

/// How the reference is timed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timing {
    /// Path speed on the segments, µm/s.
    pub speed_um_per_s: f64,
    /// Speed of the transit to the first vertex, µm/s.
    pub transit_speed_um_per_s: f64,
    /// Acceleration of the speed profile, µm/s².
    pub accel_um_per_s2: f64,
    /// Control period, s.
    pub dt_s: f64,
    /// Periods held at the end of every leg.
    pub dwell_periods: usize,
}

/// Samples the legs (straight lines in robot µm: the transit, if any, then each segment)
/// every control period with a trapezoidal speed profile that starts and ends at rest, and
/// holds at every leg's end for the dwell. The tip is taken to be at the first leg's start, so
/// the first sample is one period along.
pub fn sample_legs(legs: &[(Point2<Um>, Point2<Um>, Leg)], timing: &Timing) -> Vec<RefSample> {
    let mut samples = Vec::new();
    for &(from, to, leg) in legs {
        let speed = match leg {
            Leg::Transit => timing.transit_speed_um_per_s,
            Leg::Segment(_) => timing.speed_um_per_s,
        };
        let length = from.distance(&to);
        let a = timing.accel_um_per_s2;
        // Trapezoid, or a triangle when the leg is too short to reach `speed`.
        let peak = speed.min((length * a).sqrt());
        let ramp_s = peak / a;
        let ramp_um = 0.5 * peak * ramp_s;
        let cruise_s = if peak > 0.0 {
            (length - 2.0 * ramp_um).max(0.0) / peak
        } else {
            0.0
        };
        let total_s = 2.0 * ramp_s + cruise_s;
        let along = |t: f64| -> f64 {
            if t <= ramp_s {
                0.5 * a * t * t
            } else if t <= ramp_s + cruise_s {
                ramp_um + peak * (t - ramp_s)
            } else {
                let left = (total_s - t).max(0.0);
                length - 0.5 * a * left * left
            }
        };
        let periods = (total_s / timing.dt_s).ceil().max(1.0) as usize;
        let direction = if length > 0.0 {
            (to - from) / length
        } else {
            Vector2::zero()
        };
        for k in 1..=periods {
            let s = if k == periods {
                length
            } else {
                along(k as f64 * timing.dt_s).min(length)
            };
            samples.push(RefSample {
                point: from + direction * s,
                leg,
                dwell: false,
            });
        }
        samples.extend((0..timing.dwell_periods).map(|_| RefSample {
            point: to,
            leg,
            dwell: true,
        }));
    }
    samples
}

/// Unsigned distance from `p` to the infinite line through `a` and `b` (`a ≠ b`): the DFTS
/// paper's orthogonal error (§V-B, Fig. 11).
pub fn distance_to_line<S: mm_core::Space>(p: Point2<S>, a: Point2<S>, b: Point2<S>) -> f64 {
    let ab = b - a;
    let length = ab.norm();
    if length == 0.0 {
        return p.distance(&a);
    }
    ab.cross(&(p - a)).abs() / length
}

/// The component of `v` across the line through `a` and `b` (its unsigned orthogonal part).
pub fn across_line<S: mm_core::Space>(v: Vector2<S>, a: Point2<S>, b: Point2<S>) -> f64 {
    let ab = b - a;
    let length = ab.norm();
    if length == 0.0 {
        return v.norm();
    }
    ab.cross(&v).abs() / length
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn segment_names_run_past_z() {
        assert_eq!(segment_name(0), "A");
        assert_eq!(segment_name(25), "Z");
        assert_eq!(segment_name(26), "AA");
    }

    #[test]
    fn a_path_needs_two_distinct_vertices() {
        let one = DftsPath::new("test", Vertices::Px(vec![Point2::new(1.0, 1.0)]));
        assert!(one.unwrap_err().reason.contains("at least 2"));
        let repeated = DftsPath::new(
            "test",
            Vertices::Px(vec![Point2::new(1.0, 1.0), Point2::new(1.0, 1.0)]),
        );
        assert!(repeated.unwrap_err().reason.contains("same point"));
    }

    #[test]
    fn orthogonal_distances() {
        let (a, b) = (Point2::<Px>::new(0.0, 0.0), Point2::<Px>::new(10.0, 0.0));
        assert_eq!(distance_to_line(Point2::new(25.0, -3.0), a, b), 3.0);
        assert_eq!(across_line(Vector2::<Px>::new(5.0, 2.0), a, b), 2.0);
    }

    #[test]
    fn the_reference_starts_and_ends_at_rest_and_dwells() {
        let legs = [(
            Point2::<Um>::new(0.0, 0.0),
            Point2::new(100.0, 0.0),
            Leg::Segment(0),
        )];
        let timing = Timing {
            speed_um_per_s: 25.0,
            transit_speed_um_per_s: 100.0,
            accel_um_per_s2: 200.0,
            dt_s: 1.0 / 60.0,
            dwell_periods: 15,
        };
        let r = sample_legs(&legs, &timing);
        assert_eq!(r.iter().filter(|s| s.dwell).count(), 15);
        let moving: Vec<_> = r.iter().filter(|s| !s.dwell).collect();
        assert_eq!(moving.last().unwrap().point, Point2::new(100.0, 0.0));
        let step = moving[1].point.x - moving[0].point.x;
        assert!(step < 0.1, "starts at rest: {step}");
        // 100 µm at 25 µm/s is 4 s plus the ramps.
        assert!(
            (moving.len() as f64 / 60.0 - 4.125).abs() < 0.05,
            "{}",
            moving.len()
        );
    }
}
