//! The outline of one cell's cut: Algorithm 1's `Enclose` and `Split` on distance fields.
//!
//! Working on the exact Euclidean distance field `d_cell` of the cell's pixel centres, sampled
//! on a grid of `k` points per pixel around the cell:
//! 1. **Offset and enclose.** The region `E₁ = {d_cell ≤ a + ρ}` is the cell dilated by a disc;
//!    eroding it by `ρ` gives the morphological *closing* of the offset cell `{d_cell ≤ a}`,
//!    which bends inwards with radius ≥ `ρ` and fills holes and narrow bays. Where it fills a
//!    pocket it can leave convex corners (points at distance ρ from two parts of `∁E₁`), so it
//!    is then *opened* by `ρ`, which rounds convex parts to radius ≥ `ρ` and keeps
//!    `{d_cell ≤ a}` (a union of discs of radius `a ≥ ρ`, joined in exactly from the field):
//!    the outline keeps at least `a` from every cell pixel. With `ρ` above the turning radius the needle can follow it. Pieces too
//!    far apart for the closing to join are first bridged by straight segments (a minimum
//!    spanning tree), so a cell of several pieces is still enclosed as a whole.
//! 2. **Split.** Where another selected cell is near, the region is cut back to this cell's
//!    side of the shifted bisector `d_other − d_cell ≥ s` (the two paths then keep ≥ `s`
//!    apart: `d_other − d_cell` changes by at most 2 per px), then opened, closed and opened by
//!    `ρ` again so the corners the cut leaves are rounded both ways.
//! 3. The zero level of the final field is traced by marching squares and the outer loop kept.
//!
//! The construction aims at the guarantees; the verifier ([`crate::verify`]) checks them on the
//! smoothed curve and refuses a cell that misses any.
//!
//! Erosions and dilations use the signed distance to the *sub-pixel* zero level of the previous
//! field ([`crate::contour`]), not the distance to grid points inside a threshold: the latter
//! leaves a staircase ripple of ≈ 0.5 px that the spline turns into curvature spikes.
//!
//! `a = max(margin + √½ + safety, ρ + 0.1) + the spline's shrinkage h²/(6a)`: √½ because the
//! margin is measured to pixel squares while the field is to pixel centres. `ρ = 1.12 ×
//! turning radius + safety / 2`.

use std::f64::consts::FRAC_1_SQRT_2;

use mm_core::{Point2, Px};

use crate::contour::{outer_loop, signed_distance, zero_loops, Side};
use crate::field::{DistanceTransform, Grid, FAR};
use crate::params::PlanParams;
use crate::refusal::RefusalReason;

/// Distance added to every guaranteed length to absorb sampling of the grid, the contour and
/// the spline (px).
pub(crate) const SAFETY_PX: f64 = 0.25;
/// The construction aims at a turning radius this much larger than required, relative, so
/// resampling noise keeps the smoothed curve within the limit.
const RADIUS_SLACK: f64 = 0.12;
/// Grid points per turning radius wanted along each axis; sets `k` with the next constant.
const GRID_POINTS_PER_RADIUS: f64 = 6.0;
/// Grid steps per control-point spacing, at least: resampling a polyline traced on the grid
/// leaves relative curvature noise ≈ (h / spacing)² / 2, 6 % at this ratio.
const GRID_POINTS_PER_CONTROL_SPACING: f64 = 3.0;
/// Least `a − ρ`: the opening erodes the offset cell down to within `a − ρ` of its pixel
/// centres (grid points, so even a one-pixel line stays sampled); it must stay positive.
const OPENING_BAND_PX: f64 = 0.1;
/// Finest grid: 4 points per pixel.
const MAX_POINTS_PER_PX: usize = 4;
/// Chord length the levels of the enclosing step are resampled to before distances are taken
/// from them (the split step keeps every marching-squares segment).
const OFFSET_CHORD_PX: f64 = 1.0;
/// Largest grid for one cell; coarser sampling beyond (memory bound).
const MAX_GRID_POINTS: usize = 4_000_000;

/// Lengths of the construction, derived from the parameters.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Geometry {
    /// `a`: offset of the outline from pixel centres.
    pub offset_px: f64,
    /// `ρ`: radius of the closing/opening.
    pub radius_px: f64,
    /// `s`: shift of the bisector towards this cell.
    pub shift_px: f64,
    /// Least centre distance to another selected cell that can be planned.
    pub required_gap_px: f64,
    /// Window border around the cell's bounding box, px: far enough that a selected pixel
    /// outside the window cannot change the region.
    pub pad_px: i64,
    /// Window border when no other selected cell lies within `pad_px`: the offset region
    /// alone, `a + ρ`, and two pixels.
    pub isolated_pad_px: i64,
    /// Grid points per pixel.
    pub points_per_px: usize,
    /// Control-point spacing of the smoothing spline.
    pub control_spacing_px: f64,
}

impl Geometry {
    /// The lengths for validated `params`.
    pub fn new(params: &PlanParams) -> Self {
        let radius_px = params.min_turn_radius_px * (1.0 + RADIUS_SLACK) + 0.5 * SAFETY_PX;
        let points_per_px = (GRID_POINTS_PER_RADIUS / params.min_turn_radius_px)
            .max(GRID_POINTS_PER_CONTROL_SPACING / params.control_spacing_px)
            .ceil()
            .clamp(1.0, MAX_POINTS_PER_PX as f64) as usize;
        let needed = params.margin_px + FRAC_1_SQRT_2 + SAFETY_PX;
        let base = needed.max(radius_px + OPENING_BAND_PX);
        // A uniform cubic B-spline sits inside a convex arc of radius R by ≈ h²/(6R).
        let shrink = params.control_spacing_px.powi(2) / (6.0 * base);
        let offset_px = base + shrink;
        let shift_px = params.separation_px + 2.0 * SAFETY_PX;
        let reach = offset_px + radius_px;
        Self {
            offset_px,
            radius_px,
            shift_px,
            required_gap_px: 2.0 * needed + shift_px,
            pad_px: (2.0 * reach + shift_px + 3.0).ceil() as i64,
            isolated_pad_px: (reach + 2.0).ceil() as i64,
            points_per_px,
            control_spacing_px: params.control_spacing_px,
        }
    }

    /// Pixels `(x0, y0, x1, y1)` of the window around a bounding box.
    pub fn window(&self, bbox: (i64, i64, i64, i64)) -> (i64, i64, i64, i64) {
        let (x0, y0, x1, y1) = bbox;
        (
            x0 - self.pad_px,
            y0 - self.pad_px,
            x1 + self.pad_px,
            y1 + self.pad_px,
        )
    }

    fn grid(&self, bbox: (i64, i64, i64, i64), isolated: bool) -> Grid {
        let pad = if isolated {
            self.isolated_pad_px
        } else {
            self.pad_px
        };
        let (x0, y0, x1, y1) = (bbox.0 - pad, bbox.1 - pad, bbox.2 + pad, bbox.3 + pad);
        let mut k = self.points_per_px;
        while k > 1 && Grid::covering(x0, y0, x1, y1, k).len() > MAX_GRID_POINTS {
            k -= 1;
        }
        Grid::covering(x0, y0, x1, y1, k)
    }
}

/// One cell to outline: its pixels, and the pixels of other selected cells in its window.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CellInput<'a> {
    /// Pixel centres `(x, y)` of the cell.
    pub pixels: &'a [(i64, i64)],
    /// `(min_x, min_y, max_x, max_y)` of the pixels.
    pub bbox: (i64, i64, i64, i64),
    /// `(x, y, label)` of other selected cells' pixels within [`Geometry::window`].
    pub others: &'a [(i64, i64, u32)],
}

/// Buffers reused from cell to cell.
#[derive(Debug, Default)]
pub(crate) struct Workspace {
    transform: DistanceTransform,
    to_cell: Vec<f64>,
    to_others: Vec<f64>,
    field: Vec<f64>,
    scratch: Vec<f64>,
}

/// The outline (closed polyline, clockwise on screen) of the region to cut around the cell.
pub(crate) fn cell_outline(
    cell: &CellInput<'_>,
    geometry: &Geometry,
    work: &mut Workspace,
) -> Result<Vec<Point2<Px>>, RefusalReason> {
    let grid = geometry.grid(cell.bbox, cell.others.is_empty());
    let n = grid.len();
    let rho = geometry.radius_px;
    let reach = geometry.offset_px + rho;

    let mut columns = sites(
        &mut work.to_cell,
        &grid,
        cell.pixels.iter().map(|&(x, y)| grid.index_of_pixel(x, y)),
    );
    for index in bridge_sites(cell.pixels, &grid) {
        work.to_cell[index] = 0.0;
        let column = index % grid.nx;
        columns = columns.start.min(column)..columns.end.max(column + 1);
    }
    work.transform.distance_px(&mut work.to_cell, &grid, columns);

    let has_others = !cell.others.is_empty();
    if has_others {
        let columns = sites(
            &mut work.to_others,
            &grid,
            cell.others.iter().map(|&(x, y, _)| grid.index_of_pixel(x, y)),
        );
        work.transform.distance_px(&mut work.to_others, &grid, columns);
        check_gap(cell, &grid, &work.to_others, geometry)?;
    }

    // Step 1: closing of the offset cell (E₁ = {d_cell ≤ a + ρ} eroded by ρ), then opening by
    // ρ: the closing bends inwards no tighter than ρ but, where it fills a pocket, leaves convex
    // corners (points ρ from two parts of ∁E₁); the opening rounds them and keeps {d_cell ≤ a}.
    // The two erosions are one by 2ρ.
    work.scratch.clear();
    work.scratch.extend(work.to_cell.iter().map(|&d| reach - d));
    // Levels resampled to 1 px chords: ∂E₁ is made of arcs of radius a + ρ (1/8/(a + ρ) px
    // off) and inward kinks, which chords cut outwards, the safe side; the eroded level's error
    // only moves the pocket fills, as {d_cell ≤ a} is joined in exactly below.
    morphology(
        &mut work.scratch,
        &mut work.field,
        &grid,
        &[-2.0 * rho, rho],
        Some(OFFSET_CHORD_PX),
    );
    // The eroded set hugs the pixel centres within a − ρ, traced coarsely; the part of the
    // opening it stands for is exactly {d_cell ≤ a}, so take that from the exact field (the
    // union of two ρ-open sets is ρ-open).
    for (f, &d) in work.field.iter_mut().zip(&work.to_cell) {
        *f = f.max(geometry.offset_px - d);
    }

    // Step 2: split along the shifted bisector, then open, close and open by ρ.
    if has_others {
        let (to_cell, to_others, shift) = (&work.to_cell, &work.to_others, geometry.shift_px);
        let territory = |i: usize| 0.5 * (to_others[i] - to_cell[i] - shift);
        let clipped = (0..n).any(|i| work.field[i] >= 0.0 && territory(i) < 0.0);
        if clipped {
            for i in 0..n {
                work.scratch[i] = work.field[i].min(territory(i));
            }
            morphology(
                &mut work.scratch,
                &mut work.field,
                &grid,
                &[-rho, 2.0 * rho, -2.0 * rho, rho],
                None,
            );
        }
    }

    // The window border is outside by construction; make sure every loop closes.
    for i in 0..grid.nx {
        work.field[i] = work.field[i].min(-1.0);
        work.field[(grid.ny - 1) * grid.nx + i] = work.field[(grid.ny - 1) * grid.nx + i].min(-1.0);
    }
    for j in 0..grid.ny {
        work.field[j * grid.nx] = work.field[j * grid.nx].min(-1.0);
        work.field[j * grid.nx + grid.nx - 1] = work.field[j * grid.nx + grid.nx - 1].min(-1.0);
    }
    outer_loop(zero_loops(&work.field, &grid)).ok_or(RefusalReason::NoOutline)
}

/// Erodes (negative) or dilates (positive) the region `input ≥ 0` by each distance in turn,
/// each time as the signed distance to the previous zero level; the result is in `output`
/// (`input` is clobbered). Each level may be resampled to chords of `chord_px`.
fn morphology(
    input: &mut Vec<f64>,
    output: &mut Vec<f64>,
    grid: &Grid,
    shifts_px: &[f64],
    chord_px: Option<f64>,
) {
    let step_px = grid.step_px();
    for &shift in shifts_px {
        let chord = chord_px;
        let side = if shift < 0.0 { Side::Inside } else { Side::Outside };
        let settled = shift.abs() - 2.0 * step_px;
        signed_distance(
            input,
            grid,
            shift.abs() + 2.0 * step_px,
            chord,
            side,
            settled,
            output,
        );
        output.iter_mut().for_each(|v| *v += shift);
        std::mem::swap(input, output);
    }
    std::mem::swap(input, output);
}

/// Fills `field` with [`FAR`], then 0 at the given indices; returns the grid columns they span.
fn sites(
    field: &mut Vec<f64>,
    grid: &Grid,
    indices: impl Iterator<Item = Option<usize>>,
) -> std::ops::Range<usize> {
    field.clear();
    field.resize(grid.len(), FAR);
    let mut columns = grid.nx..0;
    for i in indices.flatten() {
        field[i] = 0.0;
        let column = i % grid.nx;
        columns = columns.start.min(column)..columns.end.max(column + 1);
    }
    columns
}

/// Refuses the cell when another selected cell is nearer than the required gap.
fn check_gap(
    cell: &CellInput<'_>,
    grid: &Grid,
    to_others: &[f64],
    geometry: &Geometry,
) -> Result<(), RefusalReason> {
    let closest = cell
        .pixels
        .iter()
        .filter_map(|&(x, y)| grid.index_of_pixel(x, y).map(|i| (to_others[i], (x, y))))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let Some((gap_px, (x, y))) = closest else {
        return Ok(());
    };
    if gap_px >= geometry.required_gap_px {
        return Ok(());
    }
    let neighbour = cell
        .others
        .iter()
        .min_by_key(|&&(ox, oy, _)| (ox - x).pow(2) + (oy - y).pow(2))
        .map_or(0, |&(_, _, label)| label);
    Err(RefusalReason::NeighbourTooClose {
        neighbour,
        gap_px,
        required_gap_px: geometry.required_gap_px,
    })
}

/// Grid points along straight bridges joining the cell's 8-connected pieces (a minimum spanning
/// tree over the pieces, each edge between their closest pixels), so the closing encloses all
/// pieces in one loop.
fn bridge_sites(pixels: &[(i64, i64)], grid: &Grid) -> Vec<usize> {
    let pieces = pieces(pixels);
    if pieces.len() < 2 {
        return Vec::new();
    }
    // Prim's algorithm over pieces; distances between pieces by brute force over their pixels
    // (pieces beyond the first are rare and small).
    let closest = |a: &[(i64, i64)], b: &[(i64, i64)]| {
        let mut best = (i64::MAX, (0, 0), (0, 0));
        for &p in a {
            for &q in b {
                let d = (p.0 - q.0).pow(2) + (p.1 - q.1).pow(2);
                if d < best.0 {
                    best = (d, p, q);
                }
            }
        }
        best
    };
    let mut in_tree = vec![false; pieces.len()];
    in_tree[0] = true;
    let mut out = Vec::new();
    for _ in 1..pieces.len() {
        let mut best = (i64::MAX, (0, 0), (0, 0), 0);
        for (a, _) in in_tree.iter().enumerate().filter(|(_, &t)| t) {
            for (b, _) in in_tree.iter().enumerate().filter(|(_, &t)| !t) {
                let (d, p, q) = closest(&pieces[a], &pieces[b]);
                if d < best.0 {
                    best = (d, p, q, b);
                }
            }
        }
        in_tree[best.3] = true;
        let (p, q) = (best.1, best.2);
        let length = ((q.0 - p.0) as f64).hypot((q.1 - p.1) as f64);
        let steps = (length * grid.k as f64 * 2.0).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let x = p.0 as f64 + t * (q.0 - p.0) as f64;
            let y = p.1 as f64 + t * (q.1 - p.1) as f64;
            out.extend(grid.index_near(x, y));
        }
    }
    out
}

/// The number of 8-connected pieces of each label of `labels` (background 0 left out),
/// ascending by label: a label with more than one is split ([`RefusalReason::SplitIntoParts`]).
pub fn mask_parts(labels: &mm_core::LabelImage) -> Vec<(u32, usize)> {
    let mut pixels: std::collections::BTreeMap<u32, Vec<(i64, i64)>> = std::collections::BTreeMap::new();
    let width = labels.width() as usize;
    for (index, &label) in labels.as_slice().iter().enumerate() {
        if label != 0 {
            let (x, y) = (index % width, index / width);
            pixels.entry(label).or_default().push((x as i64, y as i64));
        }
    }
    pixels
        .into_iter()
        .map(|(label, pixels)| (label, pieces(&pixels).len()))
        .collect()
}

/// The 8-connected pieces of a pixel set.
fn pieces(pixels: &[(i64, i64)]) -> Vec<Vec<(i64, i64)>> {
    let Some(&(first_x, first_y)) = pixels.first() else {
        return Vec::new();
    };
    let (mut x0, mut y0, mut x1, mut y1) = (first_x, first_y, first_x, first_y);
    for &(x, y) in pixels {
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    let w = (x1 - x0 + 1) as usize;
    let h = (y1 - y0 + 1) as usize;
    // 0: not in the cell, 1: unvisited, 2: visited.
    let mut state = vec![0u8; w * h];
    for &(x, y) in pixels {
        state[(y - y0) as usize * w + (x - x0) as usize] = 1;
    }
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for &(x, y) in pixels {
        let i = (y - y0) as usize * w + (x - x0) as usize;
        if state[i] != 1 {
            continue;
        }
        state[i] = 2;
        stack.push((x, y));
        let mut piece = Vec::new();
        while let Some((px, py)) = stack.pop() {
            piece.push((px, py));
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (qx, qy) = (px + dx, py + dy);
                    if qx < x0 || qy < y0 || qx > x1 || qy > y1 {
                        continue;
                    }
                    let j = (qy - y0) as usize * w + (qx - x0) as usize;
                    if state[j] == 1 {
                        state[j] = 2;
                        stack.push((qx, qy));
                    }
                }
            }
        }
        out.push(piece);
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn disc(cx: i64, cy: i64, r: i64) -> Vec<(i64, i64)> {
        let mut v = Vec::new();
        for y in cy - r..=cy + r {
            for x in cx - r..=cx + r {
                if (x - cx).pow(2) + (y - cy).pow(2) <= r * r {
                    v.push((x, y));
                }
            }
        }
        v
    }

    fn bbox(p: &[(i64, i64)]) -> (i64, i64, i64, i64) {
        p.iter()
            .fold((i64::MAX, i64::MAX, i64::MIN, i64::MIN), |b, &(x, y)| {
                (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y))
            })
    }

    #[test]
    fn an_isolated_disc_gets_a_concentric_outline_at_the_offset() {
        let params = PlanParams::new(3.0, 3.0);
        let geometry = Geometry::new(&params);
        let pixels = disc(50, 50, 6);
        let input = CellInput {
            pixels: &pixels,
            bbox: bbox(&pixels),
            others: &[],
        };
        let outline = cell_outline(&input, &geometry, &mut Workspace::default()).unwrap();
        for p in &outline {
            let d = pixels
                .iter()
                .map(|&(x, y)| p.distance(&Point2::new(x as f64, y as f64)))
                .fold(f64::INFINITY, f64::min);
            // The opening traces arcs of radius a − ρ ≈ 0.6 px on a 0.5 px grid: ≈ h²/(8R) inside.
            assert!(
                d >= geometry.offset_px - 0.1 && d <= geometry.offset_px + 0.5,
                "{d}"
            );
        }
    }

    #[test]
    fn two_pieces_far_apart_get_one_outline_around_both() {
        let params = PlanParams::new(2.0, 2.0);
        let geometry = Geometry::new(&params);
        let mut pixels = disc(20, 20, 3);
        pixels.extend(disc(60, 24, 3));
        assert_eq!(pieces(&pixels).len(), 2);
        let input = CellInput {
            pixels: &pixels,
            bbox: bbox(&pixels),
            others: &[],
        };
        let outline = cell_outline(&input, &geometry, &mut Workspace::default()).unwrap();
        for &(x, y) in &pixels {
            assert!(crate::geometry::contains(
                &outline,
                Point2::new(x as f64, y as f64)
            ));
        }
    }

    #[test]
    fn a_touching_selected_neighbour_is_refused_with_its_label_and_gap() {
        let params = PlanParams::new(3.0, 3.0);
        let geometry = Geometry::new(&params);
        let pixels = disc(30, 30, 5);
        let others: Vec<(i64, i64, u32)> = disc(41, 30, 5).into_iter().map(|(x, y)| (x, y, 9)).collect();
        let input = CellInput {
            pixels: &pixels,
            bbox: bbox(&pixels),
            others: &others,
        };
        let refused = cell_outline(&input, &geometry, &mut Workspace::default()).unwrap_err();
        assert!(
            matches!(refused, RefusalReason::NeighbourTooClose { neighbour: 9, gap_px, .. } if gap_px == 1.0),
            "{refused:?}"
        );
    }
}
