//! Manual mode: points clicked along a cell's outline become a cell mask, planned like any
//! other.
//!
//! The clicks (in order around the cell) are interpolated by a closed cubic spline that passes
//! through every click (the paper's "spline interpolation"); the pixels inside it, and every
//! pixel the interpolated outline passes through, form the cell. The cut is then planned from
//! that mask with the same margin and turning-radius guarantees, and verified against it, so it
//! keeps the margin from every click and from the whole interpolated outline (to within
//! [`OUTLINE_STEP_PX`] / 2).

use mm_core::{LabelImage, Point2, Px};

use crate::error::PlanError;
use crate::geometry::{row_crossings, signed_area};
use crate::params::PlanParams;
use crate::path::{CellPath, PathSource};
use crate::planner::{plan, Selection};
use crate::smooth::ClosedBSpline;
use crate::verify::segments_cross;

/// The first pair of non-adjacent edges of the closed polygon `points` that cross, as the
/// indices of their first points.
fn first_crossing(points: &[Point2<Px>]) -> Option<(usize, usize)> {
    let n = points.len();
    let edge = |i: usize| (points[i], points[(i + 1) % n]);
    for i in 0..n {
        for j in i + 2..n {
            if i == 0 && j == n - 1 {
                continue; // adjacent through the closing edge
            }
            let ((a, b), (c, d)) = (edge(i), edge(j));
            if segments_cross(a, b, c, d) {
                return Some((i, j));
            }
        }
    }
    None
}

/// Fewest distinct clicks that outline a cell.
pub const MIN_MANUAL_POINTS: usize = 3;
/// Clicks closer than this to the previous one are the same click, px.
pub const DUPLICATE_CLICK_PX: f64 = 0.5;
/// Smallest area an outline must enclose, px².
pub const MIN_OUTLINE_AREA_PX2: f64 = 1.0;
/// Spacing of the samples of the interpolated outline that mark its pixels, px.
pub const OUTLINE_STEP_PX: f64 = 0.25;
/// Largest view accepted (pixels), so a typo cannot allocate gigabytes.
const MAX_VIEW_PIXELS: u64 = 1 << 28;

/// The mask manual mode plans from: a `width × height` label image with the cell of the
/// interpolated outline of `clicks` labelled `cell`.
pub fn manual_outline_labels(
    cell: u32,
    clicks: &[Point2<Px>],
    width: u32,
    height: u32,
) -> Result<LabelImage, PlanError> {
    if cell == 0 {
        return Err(PlanError::BackgroundSelected);
    }
    if width == 0 || height == 0 || width as u64 * height as u64 > MAX_VIEW_PIXELS {
        return Err(PlanError::InvalidView { width, height });
    }
    if let Some((index, p)) = clicks.iter().enumerate().find(|(_, p)| !p.is_finite()) {
        return Err(PlanError::NonFinitePoint {
            index,
            x: p.x,
            y: p.y,
        });
    }
    let in_view = |p: &Point2<Px>| {
        p.x >= -0.5 && p.y >= -0.5 && p.x <= width as f64 - 0.5 && p.y <= height as f64 - 0.5
    };
    if let Some((index, p)) = clicks.iter().enumerate().find(|(_, p)| !in_view(p)) {
        return Err(PlanError::ClickOutsideView {
            index,
            x: p.x,
            y: p.y,
            width,
            height,
        });
    }
    let mut distinct: Vec<Point2<Px>> = Vec::with_capacity(clicks.len());
    for &p in clicks {
        if distinct
            .last()
            .is_none_or(|q| q.distance(&p) >= DUPLICATE_CLICK_PX)
        {
            distinct.push(p);
        }
    }
    while distinct.len() > 1 && distinct[0].distance(&distinct[distinct.len() - 1]) < DUPLICATE_CLICK_PX {
        distinct.pop();
    }
    if distinct.len() < MIN_MANUAL_POINTS {
        return Err(PlanError::TooFewPoints {
            count: distinct.len(),
            min: MIN_MANUAL_POINTS,
        });
    }
    if let Some((first, second)) = first_crossing(&distinct) {
        return Err(PlanError::SelfCrossingOutline {
            first: first + 1,
            second: second + 1,
        });
    }
    if distinct.len() < ClosedBSpline::MIN_CONTROL_POINTS {
        // A triangle of clicks: add the edge midpoints so the cubic has enough points.
        let n = distinct.len();
        distinct = (0..n)
            .flat_map(|i| {
                let (a, b) = (distinct[i], distinct[(i + 1) % n]);
                [a, a + (b - a) * 0.5]
            })
            .collect();
    }
    let spline = ClosedBSpline::interpolating(&distinct).ok_or(PlanError::TooFewPoints {
        count: distinct.len(),
        min: MIN_MANUAL_POINTS,
    })?;
    let outline = sample_outline(&spline);
    let area_px2 = signed_area(&outline).abs();
    if area_px2.is_nan() || area_px2 < MIN_OUTLINE_AREA_PX2 {
        return Err(PlanError::DegenerateOutline {
            area_px2,
            min_area_px2: MIN_OUTLINE_AREA_PX2,
        });
    }
    let mut labels =
        LabelImage::zeros(width, height).map_err(|_| PlanError::InvalidView { width, height })?;
    let (y_min, y_max) = outline
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.y), b.max(p.y))
        });
    let y0 = (y_min.floor() as i64).max(0);
    let y1 = (y_max.ceil() as i64).min(height as i64 - 1);
    for (row, xs) in row_crossings(&outline, y0, y1).into_iter().enumerate() {
        for pair in xs.chunks_exact(2) {
            let x0 = (pair[0].ceil() as i64).max(0);
            let x1 = (pair[1].floor() as i64).min(width as i64 - 1);
            for x in x0..=x1 {
                labels.set(x as u32, (y0 + row as i64) as u32, cell);
            }
        }
    }
    for p in &outline {
        let (x, y) = ((p.x + 0.5).floor(), (p.y + 0.5).floor());
        if x >= 0.0 && y >= 0.0 {
            labels.set(x as u32, y as u32, cell);
        }
    }
    Ok(labels)
}

/// A closed cut around the cell outlined by `clicks` in a `width × height` view, with the
/// margin and turning-radius guarantees of [`plan`]; `cell` is the id the path carries.
/// A well-formed outline that cannot be cut safely (touching the view's border, too small)
/// is [`PlanError::Unplannable`] with the reason.
pub fn plan_manual(
    cell: u32,
    clicks: &[Point2<Px>],
    width: u32,
    height: u32,
    params: &PlanParams,
) -> Result<CellPath, PlanError> {
    params.validate()?;
    let labels = manual_outline_labels(cell, clicks, width, height)?;
    let mut planned = plan(&labels, &Selection::Cells(vec![cell]), params, None)?;
    if let Some(mut path) = planned.cuts.pop() {
        path.source = PathSource::Manual;
        return Ok(path);
    }
    let reason = planned
        .refused
        .pop()
        .map_or(crate::RefusalReason::NoOutline, |r| r.reason);
    Err(PlanError::Unplannable { cell, reason })
}

/// Points along the closed spline at most [`OUTLINE_STEP_PX`] apart.
fn sample_outline(spline: &ClosedBSpline) -> Vec<Point2<Px>> {
    let mut out = Vec::new();
    for segment in 0..spline.segment_count() {
        let b = spline.bezier(segment);
        let polygon_length = b[0].distance(&b[1]) + b[1].distance(&b[2]) + b[2].distance(&b[3]);
        let m = ((polygon_length / OUTLINE_STEP_PX).ceil() as usize).max(1);
        out.extend((0..m).map(|s| spline.point(segment as f64 + s as f64 / m as f64)));
    }
    out
}
