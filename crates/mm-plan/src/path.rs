//! The planned cut around one cell: a closed smooth curve with a start point and a direction.

use mm_core::{Point2, Px, Vector2};
use serde::{Deserialize, Serialize};

use crate::geometry::{closed_length, resample_closed, signed_area};
use crate::serde_px;
use crate::smooth::ClosedBSpline;

/// Sub-steps per spline segment when measuring arc length for the output points.
const ARC_LENGTH_SUBSTEPS: usize = 16;

/// Where a path's cell came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PathSource {
    /// A label of a segmentation mask.
    Mask,
    /// Points clicked along the outline (manual mode).
    Manual,
}

/// A closed cutting path around one cell, in the image frame.
///
/// The curve is the closed uniform cubic B-spline of [`CellPath::control_points`] (see
/// [`crate::smooth`]), run **clockwise on screen** (x right, y down), starting at its
/// **topmost point** (smallest y; the leftmost of equals), where the direction of travel is
/// +x. [`CellPath::points`] samples it from the start every ≤ `sample_spacing_px` of arc
/// length, and repeats the start at the end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellPath {
    /// The cell's label (or the id given to a manual outline).
    pub cell: u32,
    /// Mask or manual.
    pub source: PathSource,
    /// Control points of the closed cubic B-spline, clockwise on screen.
    #[serde(with = "serde_px::points")]
    pub control_points: Vec<Point2<Px>>,
    /// Spline parameter of the start (segment index + local parameter).
    pub start_parameter: f64,
    /// Where the cut begins and ends (lower here, lift here).
    #[serde(with = "serde_px::point")]
    pub start: Point2<Px>,
    /// Unit direction of travel at the start.
    #[serde(with = "serde_px::vector")]
    pub start_direction: Vector2<Px>,
    /// Points along the curve from the start, at equal arc-length spacing; the last equals the
    /// first.
    #[serde(with = "serde_px::points")]
    pub points: Vec<Point2<Px>>,
    /// Length of the closed curve.
    pub length_px: f64,
}

impl CellPath {
    /// The spline the path follows.
    pub fn curve(&self) -> Option<ClosedBSpline> {
        ClosedBSpline::new(self.control_points.clone())
    }

    /// The same curve started where it runs most nearly across `axis` (an image direction; its
    /// sign does not matter), sampled every ≤ `sample_spacing_px`; `None` when the axis is zero
    /// or the control points no longer make a spline. For a tilted needle whose shank lies
    /// along `axis`: the cut is lowered into the section there, and where the needle moves
    /// along its own shank at the start and the end of a lap, the shank lies over the groove
    /// it has just cut, which hides the tool from the tracker.
    pub fn started_across(&self, axis: Vector2<Px>, sample_spacing_px: f64) -> Option<CellPath> {
        let axis = axis.normalized()?;
        let spline = self.curve()?;
        let steps = spline.segment_count() * ARC_LENGTH_SUBSTEPS;
        let mut best = (f64::INFINITY, self.start_parameter);
        for k in 0..steps {
            let u = self.start_parameter + k as f64 / ARC_LENGTH_SUBSTEPS as f64;
            if let Some(t) = spline.tangent(u) {
                let along = t.dot(&axis).abs();
                // The first of equals, so a symmetric figure keeps a predictable start.
                if along < best.0 - 1e-9 {
                    best = (along, u);
                }
            }
        }
        let start = best.1.rem_euclid(spline.segment_count() as f64);
        Some(path_from_spline_at(
            self.cell,
            self.source,
            spline,
            start,
            sample_spacing_px,
        ))
    }
}

/// The path through an outline (closed polyline, any orientation): uniform resampling to
/// control points every ≈ `control_spacing_px` (Algorithm 1, `Sample`), then the B-spline
/// (`BezierSpline`), oriented clockwise and started at its topmost point. `None` when the
/// outline is too short for a spline.
pub fn path_from_outline(
    cell: u32,
    source: PathSource,
    outline: &[Point2<Px>],
    control_spacing_px: f64,
    sample_spacing_px: f64,
) -> Option<CellPath> {
    let length = closed_length(outline);
    let count = ((length / control_spacing_px).round() as usize).max(2 * ClosedBSpline::MIN_CONTROL_POINTS);
    let mut control = resample_closed(outline, count);
    if signed_area(&control) < 0.0 {
        control.reverse();
    }
    let spline = ClosedBSpline::new(control)?;
    Some(path_from_spline(cell, source, spline, sample_spacing_px))
}

/// Start, direction and output points of a clockwise spline, started at its topmost point.
pub(crate) fn path_from_spline(
    cell: u32,
    source: PathSource,
    spline: ClosedBSpline,
    sample_spacing_px: f64,
) -> CellPath {
    let start_parameter = spline.topmost_parameter();
    path_from_spline_at(cell, source, spline, start_parameter, sample_spacing_px)
}

/// Direction and output points of a clockwise spline started at `start_parameter`.
fn path_from_spline_at(
    cell: u32,
    source: PathSource,
    spline: ClosedBSpline,
    start_parameter: f64,
    sample_spacing_px: f64,
) -> CellPath {
    let n = spline.segment_count();
    // Arc length table from the start, in fine parameter steps.
    let steps = n * ARC_LENGTH_SUBSTEPS;
    let du = 1.0 / ARC_LENGTH_SUBSTEPS as f64;
    let mut table = Vec::with_capacity(steps + 1);
    let mut length = 0.0;
    let mut previous = spline.point(start_parameter);
    table.push((0.0, 0.0));
    for s in 1..=steps {
        let offset = s as f64 * du;
        let p = spline.point(start_parameter + offset);
        length += p.distance(&previous);
        previous = p;
        table.push((offset, length));
    }
    let count = ((length / sample_spacing_px).ceil() as usize).max(ClosedBSpline::MIN_CONTROL_POINTS);
    let mut points = Vec::with_capacity(count + 1);
    let mut row = 0;
    for k in 0..count {
        let target = k as f64 * length / count as f64;
        while row + 1 < table.len() && table[row + 1].1 < target {
            row += 1;
        }
        let (u0, s0) = table[row];
        let (u1, s1) = table[(row + 1).min(table.len() - 1)];
        let t = if s1 > s0 { (target - s0) / (s1 - s0) } else { 0.0 };
        points.push(spline.point(start_parameter + u0 + t * (u1 - u0)));
    }
    let start = spline.point(start_parameter);
    points.push(start);
    let start_direction = spline.tangent(start_parameter).unwrap_or(Vector2::new(1.0, 0.0));
    CellPath {
        cell,
        source,
        start_parameter,
        start,
        start_direction,
        points,
        length_px: length,
        control_points: spline.control_points().to_vec(),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::f64::consts::TAU;

    #[test]
    fn a_circle_outline_runs_clockwise_from_the_top() {
        // Counter-clockwise on screen on purpose: the path must turn it round.
        let outline: Vec<Point2<Px>> = (0..100)
            .map(|i| {
                let a = -(i as f64) / 100.0 * TAU;
                Point2::new(50.0 + 8.0 * a.cos(), 40.0 + 8.0 * a.sin())
            })
            .collect();
        let path = path_from_outline(7, PathSource::Mask, &outline, 1.5, 1.0).unwrap();
        assert!(
            path.start.distance(&Point2::new(50.0, 32.0)) < 0.1,
            "{:?}",
            path.start
        );
        assert!(path.start_direction.x > 0.999);
        assert_eq!(path.points.first(), path.points.last());
        // The spline sits inside its control points by ≈ h²/(6R) = 0.05 px.
        let expected = TAU * (8.0 - 1.5f64.powi(2) / 48.0);
        assert!((path.length_px - expected).abs() < 0.05, "{}", path.length_px);
        let spacing: Vec<f64> = path.points.windows(2).map(|w| w[0].distance(&w[1])).collect();
        assert!(spacing.iter().all(|&s| s <= 1.0 && s > 0.95), "{spacing:?}");
        assert!(signed_area(&path.points) > 0.0);
    }

    #[test]
    fn a_path_started_across_the_shank_is_the_same_curve_from_where_it_crosses_it() {
        let outline: Vec<Point2<Px>> = (0..64)
            .map(|k| {
                let a = TAU * k as f64 / 64.0;
                Point2::new(50.0 + 20.0 * a.cos(), 40.0 + 20.0 * a.sin())
            })
            .collect();
        let path = path_from_outline(3, PathSource::Manual, &outline, 3.0, 1.0).unwrap();
        // A shank pointing up and to the right, 30° above the x axis.
        let axis = Vector2::<Px>::new(0.866, -0.5);
        let across = path.started_across(axis * 7.0, 1.0).unwrap();
        assert!(
            across.start_direction.dot(&axis).abs() < 0.01,
            "{:?}",
            across.start_direction
        );
        // On a circle that is where the radius runs along the shank.
        let radial = (across.start - Point2::new(50.0, 40.0)) / 20.0;
        assert!(radial.dot(&axis).abs() > 0.99, "start {:?}", across.start);
        assert!((across.length_px - path.length_px).abs() < 1e-6);
        assert_eq!(across.points.first(), across.points.last());
        assert_eq!(across.control_points, path.control_points);
        for p in &across.points {
            let d = (p.to_vector() - Vector2::new(50.0, 40.0)).norm();
            assert!((d - 20.0).abs() < 0.1, "{p:?} is {d} px from the centre");
        }
        assert!(path.started_across(Vector2::zero(), 1.0).is_none());
    }
}
