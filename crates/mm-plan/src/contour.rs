//! Iso-lines of a sampled field by marching squares (Algorithm 1, `findContours`, at sub-pixel
//! precision): closed loops where the field crosses zero, the region being `field ≥ 0`.

use mm_core::{Point2, Px};

use crate::field::Grid;
use crate::geometry::{closed_length, resample_closed, signed_area};

/// Edges of one marching-squares cell: top, right, bottom, left.
#[derive(Clone, Copy)]
enum Edge {
    Top,
    Right,
    Bottom,
    Left,
}

/// The loops of the zero level of `field` (row-major over `grid`), in image coordinates. The
/// grid's outermost points must lie outside (`< 0`) so every loop closes.
pub(crate) fn zero_loops(field: &[f64], grid: &Grid) -> Vec<Vec<Point2<Px>>> {
    chain(&zero_segments(field, grid), field, grid)
}

/// Marching-squares segments of the zero level, as pairs of crossed grid edges.
fn zero_segments(field: &[f64], grid: &Grid) -> Vec<[usize; 2]> {
    let (nx, ny) = (grid.nx, grid.ny);
    // Edge ids: horizontal edge from (i, j) to (i+1, j) is 2·(j·nx + i); vertical edge from
    // (i, j) to (i, j+1) is 2·(j·nx + i) + 1.
    let mut segments: Vec<[usize; 2]> = Vec::new();
    let mut top: Vec<bool> = Vec::with_capacity(nx);
    let mut bottom: Vec<bool> = field[..nx].iter().map(|&f| f >= 0.0).collect();
    for j in 0..ny.saturating_sub(1) {
        std::mem::swap(&mut top, &mut bottom);
        bottom.clear();
        bottom.extend(field[(j + 1) * nx..(j + 2) * nx].iter().map(|&f| f >= 0.0));
        for i in 0..nx - 1 {
            let (c0, c1, c2, c3) = (top[i], top[i + 1], bottom[i + 1], bottom[i]);
            if c0 == c1 && c1 == c2 && c2 == c3 {
                continue;
            }
            let case = c0 as u8 | (c1 as u8) << 1 | (c2 as u8) << 2 | (c3 as u8) << 3;
            let edge = |side: Edge| match side {
                Edge::Top => 2 * (j * nx + i),
                Edge::Right => 2 * (j * nx + i + 1) + 1,
                Edge::Bottom => 2 * ((j + 1) * nx + i),
                Edge::Left => 2 * (j * nx + i) + 1,
            };
            let centre_inside = || {
                let sum = field[j * nx + i]
                    + field[j * nx + i + 1]
                    + field[(j + 1) * nx + i + 1]
                    + field[(j + 1) * nx + i];
                sum >= 0.0
            };
            let mut push = |a: Edge, b: Edge| segments.push([edge(a), edge(b)]);
            use Edge::*;
            match case {
                1 | 14 => push(Top, Left),
                2 | 13 => push(Top, Right),
                3 | 12 => push(Left, Right),
                4 | 11 => push(Right, Bottom),
                6 | 9 => push(Top, Bottom),
                7 | 8 => push(Left, Bottom),
                5 => {
                    // Saddle, corners 0 and 2 inside: joined through the centre or not.
                    if centre_inside() {
                        push(Top, Right);
                        push(Bottom, Left);
                    } else {
                        push(Top, Left);
                        push(Right, Bottom);
                    }
                }
                _ => {
                    // 10: corners 1 and 3 inside.
                    if centre_inside() {
                        push(Top, Left);
                        push(Right, Bottom);
                    } else {
                        push(Top, Right);
                        push(Bottom, Left);
                    }
                }
            }
        }
    }
    segments
}

/// Replaces `out` by the signed distance (px) from every grid point to the zero level of
/// `field` (positive where `field ≥ 0`), exact to the marching-squares polyline within
/// `band_px` and clamped to `±band_px` beyond. Unlike the distance to a thresholded set of grid
/// points, this has no staircase: its level sets are smooth to ≈ h²/(8R), which keeps the
/// curvature of the smoothed path free of grid ripple.
///
/// With `max_segment_px`, each loop of the level is first resampled to chords of at most that
/// length (loops shorter than [`MIN_RESAMPLED_VERTICES`] chords are kept as they are): fewer
/// segments for the same band, at a chord error of `max_segment² / (8R)` on arcs of radius `R`.
///
/// Only what the next step needs is measured in full: beyond two grid steps of the level, points
/// on the other side than `side` keep `∓band_px`, which has the right sign; and a point once
/// found nearer than `settled_px` keeps that value (the next level lies farther, so only its
/// side matters).
pub(crate) fn signed_distance(
    field: &[f64],
    grid: &Grid,
    band_px: f64,
    max_segment_px: Option<f64>,
    side: Side,
    settled_px: f64,
    out: &mut Vec<f64>,
) {
    let k = grid.k as f64;
    let band = band_px * k;
    let settled2 = (settled_px.max(0.0) * k).powi(2);
    // Squared distances in grid units while accumulating; signed px at the end.
    out.clear();
    out.resize(field.len(), band * band);
    let mut add =
        |a: (f64, f64), b: (f64, f64)| add_segment(&mut out[..], field, grid, band, side, settled2, a, b);
    match max_segment_px {
        None => {
            for [e1, e2] in zero_segments(field, grid) {
                add(
                    crossing_in_grid(e1, field, grid),
                    crossing_in_grid(e2, field, grid),
                );
            }
        }
        Some(max_segment) => {
            let to_grid = |p: Point2<Px>| ((p.x - grid.x0 as f64) * k, (p.y - grid.y0 as f64) * k);
            for polyline in zero_loops(field, grid) {
                let length = closed_length(&polyline);
                let chords = (length / max_segment).ceil() as usize;
                let polyline = if chords >= MIN_RESAMPLED_VERTICES && chords < polyline.len() {
                    resample_closed(&polyline, chords)
                } else {
                    polyline
                };
                let n = polyline.len();
                for i in 0..n {
                    add(to_grid(polyline[i]), to_grid(polyline[(i + 1) % n]));
                }
            }
        }
    }
    for (v, &f) in out.iter_mut().zip(field) {
        let d = v.sqrt() / k;
        *v = if f >= 0.0 { d } else { -d };
    }
}

/// Fewest chords a loop is resampled to.
const MIN_RESAMPLED_VERTICES: usize = 12;
/// Grid steps around a segment measured on both sides of the level, so marching squares can
/// interpolate across it.
const BOTH_SIDES_STEPS: f64 = 2.0;

/// Which side of the zero level a signed distance is needed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Side {
    /// `field ≥ 0`: for an erosion.
    Inside,
    /// `field < 0`: for a dilation.
    Outside,
}

/// Lowers the squared distances in `out` (grid units) within `band` of the segment `a–b`, on
/// `side` (and on both sides within [`BOTH_SIDES_STEPS`]), except where already below
/// `settled2`.
#[allow(clippy::too_many_arguments)]
fn add_segment(
    out: &mut [f64],
    field: &[f64],
    grid: &Grid,
    band: f64,
    side: Side,
    settled2: f64,
    a: (f64, f64),
    b: (f64, f64),
) {
    let (nx, ny) = (grid.nx, grid.ny);
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let length2 = dx * dx + dy * dy;
    let inverse_length2 = if length2 > 0.0 { 1.0 / length2 } else { 0.0 };
    // Every point within `band` of the segment lies in the disc around its midpoint.
    let (mx, my) = (0.5 * (a.0 + b.0), 0.5 * (a.1 + b.1));
    let reach = band + 0.5 * length2.sqrt();
    let near = BOTH_SIDES_STEPS + 0.5 * length2.sqrt();
    let j0 = (my - reach).floor().max(0.0) as usize;
    let j1 = ((my + reach).ceil().max(0.0) as usize).min(ny - 1);
    for j in j0..=j1 {
        let py = j as f64 - a.1;
        let half = (reach * reach - (j as f64 - my).powi(2)).max(0.0).sqrt();
        let i0 = (mx - half).floor().max(0.0) as usize;
        let i1 = ((mx + half).ceil().max(0.0) as usize).min(nx - 1);
        let row_start = j * nx;
        let row_near = (j as f64 - my).abs() <= near;
        for i in i0..=i1 {
            let wanted = (field[row_start + i] >= 0.0) == (side == Side::Inside);
            if !(wanted || row_near && (i as f64 - mx).abs() <= near) {
                continue;
            }
            let best = &mut out[row_start + i];
            if *best <= settled2 {
                continue;
            }
            let px = i as f64 - a.0;
            let t = ((px * dx + py * dy) * inverse_length2).clamp(0.0, 1.0);
            let (ex, ey) = (px - t * dx, py - t * dy);
            let d2 = ex * ex + ey * ey;
            if d2 < *best {
                *best = d2;
            }
        }
    }
}

/// Joins segments that share an edge crossing into closed loops.
fn chain(segments: &[[usize; 2]], field: &[f64], grid: &Grid) -> Vec<Vec<Point2<Px>>> {
    // Every crossed edge belongs to exactly two segments (one per adjacent cell).
    let mut ends: Vec<(usize, usize)> = segments
        .iter()
        .enumerate()
        .flat_map(|(s, &[a, b])| [(a, s), (b, s)])
        .collect();
    ends.sort_unstable();
    let other_segment = |edge: usize, not: usize| -> Option<usize> {
        let start = ends.partition_point(|&(e, _)| e < edge);
        ends[start..]
            .iter()
            .take_while(|&&(e, _)| e == edge)
            .map(|&(_, s)| s)
            .find(|&s| s != not)
    };
    let mut used = vec![false; segments.len()];
    let mut loops = Vec::new();
    for first in 0..segments.len() {
        if used[first] {
            continue;
        }
        used[first] = true;
        let [start_edge, mut edge] = segments[first];
        let mut vertices = vec![crossing(start_edge, field, grid)];
        let mut current = first;
        while edge != start_edge {
            vertices.push(crossing(edge, field, grid));
            let Some(next) = other_segment(edge, current) else {
                break;
            };
            if used[next] {
                break;
            }
            used[next] = true;
            let [a, b] = segments[next];
            edge = if a == edge { b } else { a };
            current = next;
        }
        if vertices.len() >= 3 {
            loops.push(vertices);
        }
    }
    loops
}

/// Where the field crosses zero along an edge, by linear interpolation.
fn crossing(edge: usize, field: &[f64], grid: &Grid) -> Point2<Px> {
    let (i, j) = crossing_in_grid(edge, field, grid);
    let (x, y) = grid.position(i, j);
    Point2::new(x, y)
}

/// The crossing on an edge in fractional grid coordinates.
fn crossing_in_grid(edge: usize, field: &[f64], grid: &Grid) -> (f64, f64) {
    let nx = grid.nx;
    let node = edge / 2;
    let (i, j) = (node % nx, node / nx);
    let (di, dj) = if edge.is_multiple_of(2) { (1, 0) } else { (0, 1) };
    let a = field[j * nx + i];
    let b = field[(j + dj) * nx + i + di];
    let t = if a != b {
        (a / (a - b)).clamp(0.0, 1.0)
    } else {
        0.5
    };
    (i as f64 + t * di as f64, j as f64 + t * dj as f64)
}

/// The loop enclosing the largest area (the outer contour of the largest region; holes and
/// small islands are dropped), oriented clockwise on screen.
pub(crate) fn outer_loop(loops: Vec<Vec<Point2<Px>>>) -> Option<Vec<Point2<Px>>> {
    let mut best = loops
        .into_iter()
        .map(|l| (signed_area(&l), l))
        .max_by(|a, b| a.0.abs().total_cmp(&b.0.abs()))?;
    if best.0 < 0.0 {
        best.1.reverse();
    }
    Some(best.1)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::geometry::signed_area;

    #[test]
    fn a_disc_gives_one_circle_of_the_right_radius() {
        let grid = Grid::covering(0, 0, 20, 20, 2);
        let field: Vec<f64> = (0..grid.len())
            .map(|n| {
                let (x, y) = grid.position((n % grid.nx) as f64, (n / grid.nx) as f64);
                6.0 - (x - 10.0).hypot(y - 10.0)
            })
            .collect();
        let loops = zero_loops(&field, &grid);
        assert_eq!(loops.len(), 1);
        let outer = outer_loop(loops).unwrap();
        for p in &outer {
            assert!((p.distance(&Point2::new(10.0, 10.0)) - 6.0).abs() < 0.02);
        }
        let area = signed_area(&outer);
        assert!(
            area > 0.0 && (area - std::f64::consts::PI * 36.0).abs() < 1.0,
            "{area}"
        );
    }

    #[test]
    fn signed_distance_of_a_disc_is_exact_within_the_band() {
        let grid = Grid::covering(0, 0, 30, 30, 2);
        let disc = |n: usize| {
            let (x, y) = grid.position((n % grid.nx) as f64, (n / grid.nx) as f64);
            8.0 - (x - 15.0).hypot(y - 15.0)
        };
        // A field with the same zero level but the wrong scale: the distance must not care.
        let field: Vec<f64> = (0..grid.len()).map(|n| 3.0 * disc(n)).collect();
        let mut sd = Vec::new();
        signed_distance(&field, &grid, 4.0, None, Side::Inside, 0.0, &mut sd);
        for (n, &d) in sd.iter().enumerate() {
            let exact = disc(n).clamp(-4.0, 4.0);
            if exact > -1.0 {
                assert!((d - exact).abs() < 0.01, "{d} vs {exact}");
            } else {
                assert!(d < 0.0);
            }
        }
        // Resampled to 1 px chords on a radius of 8: 1/64 px, plus the trace's own h²/(8R).
        signed_distance(&field, &grid, 4.0, Some(1.0), Side::Inside, 0.0, &mut sd);
        for (n, &d) in sd.iter().enumerate() {
            let exact = disc(n).clamp(-4.0, 4.0);
            if exact > -1.0 {
                assert!((d - exact).abs() < 0.025, "{d} vs {exact}");
            }
        }
    }

    #[test]
    fn a_ring_gives_two_loops_and_the_outer_is_kept() {
        let grid = Grid::covering(0, 0, 30, 30, 1);
        let field: Vec<f64> = (0..grid.len())
            .map(|n| {
                let (x, y) = grid.position((n % grid.nx) as f64, (n / grid.nx) as f64);
                let r = (x - 15.0).hypot(y - 15.0);
                (r - 5.0).min(11.0 - r)
            })
            .collect();
        let loops = zero_loops(&field, &grid);
        assert_eq!(loops.len(), 2);
        let outer = outer_loop(loops).unwrap();
        assert!(outer.iter().all(|p| p.distance(&Point2::new(15.0, 15.0)) > 10.5));
    }
}
