//! The verifier: measures a planned path against the mask it was planned for.
//!
//! Everything is measured on the spline itself, sampled every ≤ [`VERIFY_STEP_PX`] of arc length
//! (not only at control points; the arc between samples is bounded by each segment's largest
//! speed, `3·max|ΔBᵢ|` over its Bézier control points):
//! - **closed**: the output points end where they start, at the spline's start point;
//! - **enclosure**: every pixel centre of the cell lies inside the sampled curve (even–odd);
//! - **clearance**: distance from the curve to the nearest pixel *square* of the cell. Between
//!   two samples `p, q` at arc distance `ℓ`, the distance (1-Lipschitz) is at least
//!   `(c(p) + c(q) − ℓ) / 2`, so the reported minimum is a lower bound over the whole curve;
//! - **other selected cells**: the same clearance to the nearest other selected cell (searched
//!   up to [`PathCheck::neighbour_search_px`]) and how many of their pixels the path encloses;
//! - **curvature**: `|x′y″ − y′x″| / |C′|³` in closed form at every sample (the spline is C², so
//!   its curvature varies continuously between samples ≤ 0.2 px apart);
//! - **simple**: crossings between non-adjacent sample chords;
//! - **view**: how far inside the image rectangle `[−0.5, w − 0.5] × [−0.5, h − 0.5]` it stays.
//!
//! For a whole plan, the least distance between any two paths is measured the same way.

use std::collections::BTreeMap;

use mm_core::{LabelImage, LabelStats, Point2, Px};
use serde::{Deserialize, Serialize};

use crate::geometry::row_crossings;
use crate::params::PlanParams;
use crate::path::CellPath;
use crate::planner::Plan;
use crate::refusal::RefusalReason;
use crate::serde_px;
use crate::smooth::bezier_point_and_curvature;

/// Largest arc length between two samples of the verified curve, px.
pub const VERIFY_STEP_PX: f64 = 0.2;
/// Side of the buckets of the pixel and sample indices, px.
const BUCKET_PX: i64 = 8;
/// Side of the buckets of the chord index of the self-crossing test: a few chords each.
const CHORD_BUCKET_PX: i64 = 1;
/// Relative tolerance on the curvature limit (floating point).
const CURVATURE_TOLERANCE: f64 = 1e-9;
/// Start and end of a path closer than this count as the same point, px.
const CLOSED_TOLERANCE_PX: f64 = 1e-6;

/// What the verifier measured for one path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathCheck {
    /// The path's cell.
    pub cell: u32,
    /// The output points end at their start, which lies on the spline.
    pub closed: bool,
    /// Distance between the first and last output point.
    pub closing_gap_px: f64,
    /// Pixels of the cell.
    pub cell_pixels: usize,
    /// Cell pixels whose centre lies outside the path.
    pub cell_pixels_outside: usize,
    /// Lower bound of the distance from the curve to the cell's pixel squares.
    pub min_clearance_px: f64,
    /// Sample where the clearance is least.
    #[serde(with = "serde_px::point")]
    pub min_clearance_at: Point2<Px>,
    /// Nearest other selected cell within [`PathCheck::neighbour_search_px`], if any.
    pub nearest_neighbour: Option<NeighbourClearance>,
    /// How far other selected cells were searched for.
    pub neighbour_search_px: f64,
    /// Other selected cells with pixels inside the path: `(label, pixels inside)`.
    pub neighbours_enclosed: Vec<(u32, usize)>,
    /// Largest |curvature| on the curve, 1/px.
    pub max_curvature_per_px: f64,
    /// Sample where the curvature is largest.
    #[serde(with = "serde_px::point")]
    pub max_curvature_at: Point2<Px>,
    /// Crossings of the curve with itself.
    pub self_crossings: usize,
    /// Least distance of the curve inside the image rectangle (negative: it leaves the image).
    pub view_inset_px: f64,
    /// Length of the sampled curve.
    pub length_px: f64,
    /// Samples taken.
    pub samples: usize,
}

/// Clearance from a path to the nearest other selected cell.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NeighbourClearance {
    /// The neighbour's label.
    pub neighbour: u32,
    /// Lower bound of the distance from the curve to the neighbour's pixel squares.
    pub clearance_px: f64,
}

impl PathCheck {
    /// The first requirement the path fails, as a refusal reason; `None` when it passes all:
    /// closed, inside the view, encloses its cell and no other selected one, clearance ≥ margin
    /// from its cell and from every other selected cell, curvature ≤ 1 / min_turn_radius, simple.
    pub fn failure(&self, params: &PlanParams) -> Option<RefusalReason> {
        if !self.closed {
            return Some(RefusalReason::NotClosed {
                gap_px: self.closing_gap_px,
            });
        }
        if self.view_inset_px < 0.0 {
            return Some(RefusalReason::LeavesView {
                inset_px: self.view_inset_px,
            });
        }
        if self.cell_pixels_outside > 0 {
            return Some(RefusalReason::NotEnclosed {
                pixels_outside: self.cell_pixels_outside,
                cell_pixels: self.cell_pixels,
            });
        }
        if let Some(&(neighbour, pixels_inside)) = self.neighbours_enclosed.first() {
            return Some(RefusalReason::EnclosesNeighbour {
                neighbour,
                pixels_inside,
            });
        }
        // NaN fails every requirement.
        if self.min_clearance_px.is_nan() || self.min_clearance_px < params.margin_px {
            return Some(RefusalReason::ClearanceNotMet {
                clearance_px: self.min_clearance_px,
                margin_px: params.margin_px,
            });
        }
        if let Some(n) = self.nearest_neighbour {
            if n.clearance_px.is_nan() || n.clearance_px < params.margin_px {
                return Some(RefusalReason::NeighbourClearanceNotMet {
                    neighbour: n.neighbour,
                    clearance_px: n.clearance_px,
                    margin_px: params.margin_px,
                });
            }
        }
        let limit = params.max_curvature_per_px();
        let curvature = self.max_curvature_per_px;
        if curvature.is_nan() || curvature > limit * (1.0 + CURVATURE_TOLERANCE) {
            return Some(RefusalReason::CurvatureNotMet {
                max_curvature_per_px: self.max_curvature_per_px,
                limit_per_px: limit,
            });
        }
        if self.self_crossings > 0 {
            return Some(RefusalReason::SelfIntersecting {
                crossings: self.self_crossings,
            });
        }
        None
    }

    /// Whether the path meets every requirement.
    pub fn passes(&self, params: &PlanParams) -> bool {
        self.failure(params).is_none()
    }
}

/// What the verifier measured for a whole plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanCheck {
    /// One check per cut, in the plan's order.
    pub paths: Vec<PathCheck>,
    /// The closest two paths of different cells, when any come within the search distance.
    pub closest_paths: Option<PathSeparation>,
    /// How far apart paths were searched for close pairs.
    pub separation_search_px: f64,
}

/// The least distance between two paths.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PathSeparation {
    /// One path's cell.
    pub cell_a: u32,
    /// The other's.
    pub cell_b: u32,
    /// Lower bound of the distance between the two curves.
    pub distance_px: f64,
}

impl PlanCheck {
    /// Every path passes and no two come closer than the separation.
    pub fn passes(&self, params: &PlanParams) -> bool {
        self.paths.iter().all(|p| p.passes(params))
            && self
                .closest_paths
                .is_none_or(|s| s.distance_px >= params.separation_px)
    }
}

/// Measures `path` against the cell it encloses in `labels`, treating the labels in `selected`
/// (other than the path's own) as cells it must keep clear of.
pub fn verify_path(labels: &LabelImage, selected: &[u32], path: &CellPath, params: &PlanParams) -> PathCheck {
    Verifier::new(labels, selected).check_path(path, params)
}

/// Measures every path of `plan` against `labels` (with the plan's selection and parameters),
/// and the distances between paths.
pub fn verify_plan(labels: &LabelImage, plan: &Plan) -> PlanCheck {
    Verifier::new(labels, &plan.selected).check_plan(plan)
}

/// A verifier for one label image and selection; reuse it for many paths.
#[derive(Debug)]
pub struct Verifier<'a> {
    labels: &'a LabelImage,
    selected: Vec<u32>,
    stats: BTreeMap<u32, LabelStats>,
    /// Boundary pixels of every selected cell.
    boundaries: BTreeMap<u32, Vec<(i64, i64)>>,
    /// All of them, for the nearest-neighbour search.
    all_boundaries: BucketIndex,
}

impl<'a> Verifier<'a> {
    /// Indexes the boundary pixels of the selected cells (labels not in the image are ignored).
    pub fn new(labels: &'a LabelImage, selected: &[u32]) -> Self {
        let mut selected = selected.to_vec();
        selected.sort_unstable();
        selected.dedup();
        let stats = labels.stats();
        let is_selected = |label: u32| selected.binary_search(&label).is_ok();
        let (w, h) = (labels.width() as i64, labels.height() as i64);
        let data = labels.as_slice();
        let mut boundaries: BTreeMap<u32, Vec<(i64, i64)>> = BTreeMap::new();
        let mut last = (u32::MAX, false);
        for y in 0..h {
            for x in 0..w {
                let label = data[(y * w + x) as usize];
                if label == 0 {
                    continue;
                }
                if last.0 != label {
                    last = (label, is_selected(label));
                }
                if !last.1 {
                    continue;
                }
                let same = |qx: i64, qy: i64| {
                    qx >= 0 && qy >= 0 && qx < w && qy < h && data[(qy * w + qx) as usize] == label
                };
                if !(same(x - 1, y) && same(x + 1, y) && same(x, y - 1) && same(x, y + 1)) {
                    boundaries.entry(label).or_default().push((x, y));
                }
            }
        }
        let all: Vec<(f64, f64, u32)> = boundaries
            .iter()
            .flat_map(|(&label, pixels)| pixels.iter().map(move |&(x, y)| (x as f64, y as f64, label)))
            .collect();
        Self {
            labels,
            selected,
            stats,
            boundaries,
            all_boundaries: BucketIndex::new(&all),
        }
    }

    /// Label of the pixel containing `p`, if inside the image.
    fn label_at(&self, p: Point2<Px>) -> Option<u32> {
        let (x, y) = ((p.x + 0.5).floor(), (p.y + 0.5).floor());
        (x >= 0.0 && y >= 0.0)
            .then(|| self.labels.get(x as u32, y as u32))
            .flatten()
    }

    /// Measures one path (see the module documentation).
    pub fn check_path(&self, path: &CellPath, params: &PlanParams) -> PathCheck {
        let cell_pixels = self.stats.get(&path.cell).map_or(0, |s| s.area);
        let closing_gap_px = match (path.points.first(), path.points.last()) {
            (Some(a), Some(b)) => a.distance(b),
            _ => f64::INFINITY,
        };
        let neighbour_search_px = 2.0 * params.margin_px + params.separation_px + 4.0;
        let Some(curve) = path.curve() else {
            return PathCheck {
                cell: path.cell,
                closed: false,
                closing_gap_px,
                cell_pixels,
                cell_pixels_outside: cell_pixels,
                min_clearance_px: f64::NEG_INFINITY,
                min_clearance_at: path.start,
                nearest_neighbour: None,
                neighbour_search_px,
                neighbours_enclosed: Vec::new(),
                max_curvature_per_px: f64::INFINITY,
                max_curvature_at: path.start,
                self_crossings: 0,
                view_inset_px: f64::NEG_INFINITY,
                length_px: 0.0,
                samples: 0,
            };
        };
        // A curve far outside the image (e.g. a path read from a file for another image) is not
        // sampled: it fails on the view, and sampling it could take unbounded memory.
        let (w, h) = (self.labels.width() as f64, self.labels.height() as f64);
        let control_inset = curve
            .control_points()
            .iter()
            .map(|p| (p.x + 0.5).min(w - 0.5 - p.x).min(p.y + 0.5).min(h - 0.5 - p.y))
            .fold(f64::INFINITY, f64::min);
        if control_inset < -(w + h) {
            return PathCheck {
                cell: path.cell,
                closed: false,
                closing_gap_px,
                cell_pixels,
                cell_pixels_outside: cell_pixels,
                min_clearance_px: f64::NAN,
                min_clearance_at: path.start,
                nearest_neighbour: None,
                neighbour_search_px,
                neighbours_enclosed: Vec::new(),
                max_curvature_per_px: f64::NAN,
                max_curvature_at: path.start,
                self_crossings: 0,
                view_inset_px: control_inset,
                length_px: path.length_px,
                samples: 0,
            };
        }
        let samples = dense_samples(&curve, path.start_parameter);
        let on_curve = curve.point(path.start_parameter).distance(&path.start) < CLOSED_TOLERANCE_PX
            && path
                .points
                .first()
                .is_some_and(|p| p.distance(&path.start) < CLOSED_TOLERANCE_PX);
        let closed = closing_gap_px < CLOSED_TOLERANCE_PX && on_curve;

        let (max_curvature_per_px, max_curvature_at) = samples
            .iter()
            .map(|s| (s.curvature.abs(), s.point))
            .fold((0.0, path.start), |best, c| {
                if c.0.is_nan() || c.0 > best.0 {
                    c
                } else {
                    best
                }
            });

        // Clearance to the own cell; buckets about the size of the margin, so a search looks
        // at a few of them.
        let bucket_px = (params.margin_px.round() as i64).clamp(2, BUCKET_PX);
        let own = BucketIndex::with_bucket(
            &self
                .boundaries
                .get(&path.cell)
                .map(|v| {
                    v.iter()
                        .map(|&(x, y)| (x as f64, y as f64, path.cell))
                        .collect::<Vec<_>>()
                })
                .unwrap_or_default(),
            bucket_px,
        );
        let own_clearance: Vec<f64> = samples
            .iter()
            .map(|s| {
                if self.label_at(s.point) == Some(path.cell) {
                    0.0
                } else {
                    own.nearest_square(s.point, |_| true, f64::INFINITY)
                        .map_or(f64::INFINITY, |n| n.0)
                }
            })
            .collect();
        let (min_clearance_px, least_own) = lower_bound(&samples, &own_clearance);
        let min_clearance_at = samples.get(least_own).map_or(path.start, |s| s.point);

        // Clearance to other selected cells, from their boundary pixels near this path.
        let (bx0, by0, bx1, by1) = samples.iter().fold(
            (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY),
            |b, s| {
                (
                    b.0.min(s.point.x),
                    b.1.min(s.point.y),
                    b.2.max(s.point.x),
                    b.3.max(s.point.y),
                )
            },
        );
        let mut nearby = Vec::new();
        if bx0.is_finite() && bx1.is_finite() {
            let centre = Point2::new(0.5 * (bx0 + bx1), 0.5 * (by0 + by1));
            let radius = 0.5 * (bx1 - bx0).hypot(by1 - by0) + neighbour_search_px + 1.0;
            self.all_boundaries
                .for_each_point_within(centre, radius, |x, y, label| {
                    let inside_box = x >= bx0 - neighbour_search_px - 1.0
                        && x <= bx1 + neighbour_search_px + 1.0
                        && y >= by0 - neighbour_search_px - 1.0
                        && y <= by1 + neighbour_search_px + 1.0;
                    if label != path.cell && inside_box {
                        nearby.push((x, y, label));
                    }
                });
        }
        let others = BucketIndex::with_bucket(&nearby, bucket_px);
        let mut nearest_label = Vec::with_capacity(samples.len());
        let other_clearance: Vec<f64> = samples
            .iter()
            .map(|s| match self.label_at(s.point) {
                Some(l) if l != path.cell && self.is_selected(l) => {
                    nearest_label.push(l);
                    0.0
                }
                _ => match others.nearest_square(s.point, |_| true, neighbour_search_px) {
                    Some((d, l)) => {
                        nearest_label.push(l);
                        d
                    }
                    None => {
                        nearest_label.push(0);
                        f64::INFINITY
                    }
                },
            })
            .collect();
        let (neighbour_bound, least_other) = lower_bound(&samples, &other_clearance);
        let nearest_neighbour = neighbour_bound.is_finite().then(|| NeighbourClearance {
            neighbour: nearest_label.get(least_other).copied().unwrap_or(0),
            clearance_px: neighbour_bound.min(neighbour_search_px),
        });

        let polygon: Vec<Point2<Px>> = samples.iter().map(|s| s.point).collect();
        let (inside_own, neighbours_enclosed) = self.count_inside(&polygon, path.cell);
        let view_inset_px = polygon
            .iter()
            .map(|p| (p.x + 0.5).min(w - 0.5 - p.x).min(p.y + 0.5).min(h - 0.5 - p.y))
            .fold(f64::INFINITY, f64::min);
        let length_px = (0..polygon.len())
            .map(|i| polygon[i].distance(&polygon[(i + 1) % polygon.len()]))
            .sum();
        PathCheck {
            cell: path.cell,
            closed,
            closing_gap_px,
            cell_pixels,
            cell_pixels_outside: cell_pixels.saturating_sub(inside_own),
            min_clearance_px,
            min_clearance_at,
            nearest_neighbour,
            neighbour_search_px,
            neighbours_enclosed,
            max_curvature_per_px,
            max_curvature_at,
            self_crossings: self_crossings(&polygon),
            view_inset_px,
            length_px,
            samples: samples.len(),
        }
    }

    /// Checks every cut of `plan` and the distances between them.
    pub fn check_plan(&self, plan: &Plan) -> PlanCheck {
        let paths = plan
            .cuts
            .iter()
            .map(|c| self.check_path(c, &plan.params))
            .collect();
        let separation_search_px = plan.params.separation_px + 4.0 * VERIFY_STEP_PX + 1.0;
        PlanCheck {
            paths,
            closest_paths: closest_paths(&plan.cuts, separation_search_px),
            separation_search_px,
        }
    }

    fn is_selected(&self, label: u32) -> bool {
        self.selected.binary_search(&label).is_ok()
    }

    /// Pixels of `cell` inside the polygon, and per other selected cell the pixels inside.
    fn count_inside(&self, polygon: &[Point2<Px>], cell: u32) -> (usize, Vec<(u32, usize)>) {
        let (w, h) = (self.labels.width() as i64, self.labels.height() as i64);
        let (y_min, y_max) = polygon
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p.y), b.max(p.y))
            });
        if !(y_min.is_finite() && y_max.is_finite()) {
            return (0, Vec::new());
        }
        let y0 = (y_min.floor() as i64).max(0);
        let y1 = (y_max.ceil() as i64).min(h - 1);
        let data = self.labels.as_slice();
        let mut own = 0;
        let mut others: BTreeMap<u32, usize> = BTreeMap::new();
        for (row, xs) in row_crossings(polygon, y0, y1).into_iter().enumerate() {
            let y = y0 + row as i64;
            for pair in xs.chunks_exact(2) {
                let x0 = (pair[0].ceil() as i64).max(0);
                let x1 = (pair[1].floor() as i64).min(w - 1);
                for x in x0..=x1 {
                    let label = data[(y * w + x) as usize];
                    if label == cell {
                        own += 1;
                    } else if label != 0 && self.is_selected(label) {
                        *others.entry(label).or_default() += 1;
                    }
                }
            }
        }
        (own, others.into_iter().collect())
    }
}

/// One sample of the verified curve.
#[derive(Debug, Clone, Copy)]
struct Sample {
    point: Point2<Px>,
    curvature: f64,
    /// Upper bound of the arc length to the next sample.
    step: f64,
}

/// Samples ≤ [`VERIFY_STEP_PX`] of arc apart along the spline, from `start` round to it. Each
/// segment is sampled in its own parameter; its speed is at most `3·max|ΔBᵢ|` (the hodograph's
/// control points), which bounds the arc between samples.
fn dense_samples(curve: &crate::smooth::ClosedBSpline, start: f64) -> Vec<Sample> {
    let n = curve.segment_count();
    let (first, t0) = curve.locate(start);
    // Pieces (segment, from t, to t): the rest of the start's segment, the others, then the
    // start segment's beginning.
    let mut pieces: Vec<(usize, f64, f64)> = vec![(first, t0, 1.0)];
    pieces.extend((1..n).map(|k| ((first + k) % n, 0.0, 1.0)));
    if t0 > 0.0 {
        pieces.push((first, 0.0, t0));
    }
    let mut out = Vec::new();
    for (segment, from, to) in pieces {
        let b = curve.bezier(segment);
        let max_speed = 3.0
            * b[0]
                .distance(&b[1])
                .max(b[1].distance(&b[2]))
                .max(b[2].distance(&b[3]));
        let arc_bound = max_speed * (to - from);
        let m = ((arc_bound / VERIFY_STEP_PX).ceil() as usize).max(1);
        for s in 0..m {
            let t = from + (to - from) * s as f64 / m as f64;
            let (point, curvature) = bezier_point_and_curvature(&b, t);
            out.push(Sample {
                point,
                curvature,
                step: arc_bound / m as f64,
            });
        }
    }
    out
}

/// Lower bound of a 1-Lipschitz function over the closed curve from its values at the samples,
/// and the index of the sample with the least value.
fn lower_bound(samples: &[Sample], values: &[f64]) -> (f64, usize) {
    let n = samples.len();
    let mut bound = f64::INFINITY;
    let mut at = 0;
    let mut least = f64::INFINITY;
    for i in 0..n {
        let (a, b) = (values[i], values[(i + 1) % n]);
        if a.is_finite() && b.is_finite() {
            bound = bound.min(0.5 * (a + b - samples[i].step));
        } else if a.is_finite() {
            bound = bound.min(a);
        }
        if a < least {
            least = a;
            at = i;
        }
    }
    (bound.max(0.0).min(least), at)
}

/// Proper crossings between non-adjacent chords of the closed polyline.
fn self_crossings(polygon: &[Point2<Px>]) -> usize {
    let n = polygon.len();
    if n < 4 {
        return 0;
    }
    let chords: Vec<(Point2<Px>, Point2<Px>)> = (0..n).map(|i| (polygon[i], polygon[(i + 1) % n])).collect();
    let mids: Vec<(f64, f64, u32)> = chords
        .iter()
        .enumerate()
        .map(|(i, (a, b))| (0.5 * (a.x + b.x), 0.5 * (a.y + b.y), i as u32))
        .collect();
    let index = BucketIndex::with_bucket(&mids, CHORD_BUCKET_PX);
    let max_chord = chords.iter().map(|(a, b)| a.distance(b)).fold(0.0, f64::max);
    let mut crossings = 0;
    for (i, &(a, b)) in chords.iter().enumerate() {
        index.for_each_within(
            Point2::new(0.5 * (a.x + b.x), 0.5 * (a.y + b.y)),
            max_chord,
            |j| {
                let j = j as usize;
                let adjacent = j == i || (j + 1) % n == i || (i + 1) % n == j;
                if j > i && !adjacent && segments_cross(a, b, chords[j].0, chords[j].1) {
                    crossings += 1;
                }
            },
        );
    }
    crossings
}

pub(crate) fn segments_cross(a: Point2<Px>, b: Point2<Px>, c: Point2<Px>, d: Point2<Px>) -> bool {
    let side = |p: Point2<Px>, q: Point2<Px>, r: Point2<Px>| (q - p).cross(&(r - p));
    let (d1, d2) = (side(c, d, a), side(c, d, b));
    let (d3, d4) = (side(a, b, c), side(a, b, d));
    ((d1 > 0.0) != (d2 > 0.0))
        && ((d3 > 0.0) != (d4 > 0.0))
        && d1 != 0.0
        && d2 != 0.0
        && d3 != 0.0
        && d4 != 0.0
}

/// For every pair of paths `(a, b)` (indices, `a < b`) that come within `search_px`, the lower
/// bound of their distance: least distance between samples minus the sampling step. Only pairs
/// whose bounding boxes come within `search_px` are sampled against each other.
fn pair_distances(cuts: &[CellPath], search_px: f64) -> BTreeMap<(usize, usize), f64> {
    let samples: Vec<Vec<Point2<Px>>> = cuts
        .iter()
        .map(|cut| {
            cut.curve()
                .map(|curve| {
                    dense_samples(&curve, cut.start_parameter)
                        .into_iter()
                        .map(|s| s.point)
                        .collect()
                })
                .unwrap_or_default()
        })
        .collect();
    let boxes: Vec<(f64, f64, f64, f64)> = samples
        .iter()
        .map(|pts| {
            pts.iter().fold(
                (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY),
                |b, p| (b.0.min(p.x), b.1.min(p.y), b.2.max(p.x), b.3.max(p.y)),
            )
        })
        .collect();
    // Sweep over boxes sorted by left edge.
    let mut by_left: Vec<usize> = (0..cuts.len()).filter(|&i| boxes[i].0.is_finite()).collect();
    by_left.sort_by(|&a, &b| boxes[a].0.total_cmp(&boxes[b].0));
    let mut pairs: BTreeMap<(usize, usize), f64> = BTreeMap::new();
    for (k, &a) in by_left.iter().enumerate() {
        for &b in &by_left[k + 1..] {
            if boxes[b].0 > boxes[a].2 + search_px {
                break;
            }
            let apart_y = boxes[b].1 > boxes[a].3 + search_px || boxes[a].1 > boxes[b].3 + search_px;
            if apart_y {
                continue;
            }
            let index = BucketIndex::new(&samples[b].iter().map(|p| (p.x, p.y, 0)).collect::<Vec<_>>());
            let least = samples[a]
                .iter()
                .filter_map(|&p| index.nearest_point(p, |_| true, search_px).map(|n| n.0))
                .fold(f64::INFINITY, f64::min);
            if least.is_finite() {
                pairs.insert((a.min(b), a.max(b)), (least - VERIFY_STEP_PX).max(0.0));
            }
        }
    }
    pairs
}

/// The closest two paths, if any come within `search_px`.
fn closest_paths(cuts: &[CellPath], search_px: f64) -> Option<PathSeparation> {
    pair_distances(cuts, search_px)
        .into_iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|((a, b), distance_px)| PathSeparation {
            cell_a: cuts[a].cell,
            cell_b: cuts[b].cell,
            distance_px,
        })
}

/// Pairs of paths `(a, b, distance)` closer than `separation_px`, closest first.
pub(crate) fn close_pairs(cuts: &[CellPath], separation_px: f64) -> Vec<(usize, usize, f64)> {
    let mut pairs: Vec<(usize, usize, f64)> =
        pair_distances(cuts, separation_px + 2.0 * VERIFY_STEP_PX + 1.0)
            .into_iter()
            .filter(|&(_, d)| d < separation_px)
            .map(|((a, b), d)| (a, b, d))
            .collect();
    pairs.sort_by(|x, y| x.2.total_cmp(&y.2));
    pairs
}

/// Points in square buckets, for nearest searches.
#[derive(Debug, Default)]
struct BucketIndex {
    bucket_px: i64,
    x0: i64,
    y0: i64,
    columns: i64,
    rows: i64,
    /// Start of each bucket's points in `points`; one more entry than buckets.
    starts: Vec<usize>,
    points: Vec<(f64, f64, u32)>,
}

impl BucketIndex {
    fn new(points: &[(f64, f64, u32)]) -> Self {
        Self::with_bucket(points, BUCKET_PX)
    }

    fn with_bucket(points: &[(f64, f64, u32)], bucket_px: i64) -> Self {
        if points.is_empty() {
            return Self::default();
        }
        let bucket_of = |v: f64| (v.round() as i64).div_euclid(bucket_px);
        let (mut bx0, mut by0, mut bx1, mut by1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for &(x, y, _) in points {
            let (bx, by) = (bucket_of(x), bucket_of(y));
            (bx0, by0, bx1, by1) = (bx0.min(bx), by0.min(by), bx1.max(bx), by1.max(by));
        }
        let (columns, rows) = (bx1 - bx0 + 1, by1 - by0 + 1);
        let bucket =
            |&(x, y, _): &(f64, f64, u32)| ((bucket_of(y) - by0) * columns + bucket_of(x) - bx0) as usize;
        let mut starts = vec![0usize; (columns * rows) as usize + 1];
        for p in points {
            starts[bucket(p) + 1] += 1;
        }
        for i in 1..starts.len() {
            starts[i] += starts[i - 1];
        }
        let mut fill = starts.clone();
        let mut sorted = vec![(0.0, 0.0, 0); points.len()];
        for p in points {
            let b = bucket(p);
            sorted[fill[b]] = *p;
            fill[b] += 1;
        }
        Self {
            bucket_px,
            x0: bx0,
            y0: by0,
            columns,
            rows,
            starts,
            points: sorted,
        }
    }

    /// Calls `f` with every point (`x`, `y`, id) in buckets that may lie within `radius` of `p`.
    fn for_each_point_within(&self, p: Point2<Px>, radius: f64, mut f: impl FnMut(f64, f64, u32)) {
        if self.points.is_empty() {
            return;
        }
        let reach = (radius / self.bucket_px as f64).ceil() as i64 + 1;
        let (qx, qy) = (
            (p.x.round() as i64).div_euclid(self.bucket_px) - self.x0,
            (p.y.round() as i64).div_euclid(self.bucket_px) - self.y0,
        );
        for by in (qy - reach).max(0)..=(qy + reach).min(self.rows - 1) {
            for bx in (qx - reach).max(0)..=(qx + reach).min(self.columns - 1) {
                let b = (by * self.columns + bx) as usize;
                for &(x, y, id) in &self.points[self.starts[b]..self.starts[b + 1]] {
                    f(x, y, id);
                }
            }
        }
    }

    /// Calls `f` with the id of every point in buckets that may lie within `radius` of `p`.
    fn for_each_within(&self, p: Point2<Px>, radius: f64, mut f: impl FnMut(u32)) {
        if self.points.is_empty() {
            return;
        }
        let reach = (radius / self.bucket_px as f64).ceil() as i64 + 1;
        let (qx, qy) = (
            (p.x.round() as i64).div_euclid(self.bucket_px) - self.x0,
            (p.y.round() as i64).div_euclid(self.bucket_px) - self.y0,
        );
        for by in (qy - reach).max(0)..=(qy + reach).min(self.rows - 1) {
            for bx in (qx - reach).max(0)..=(qx + reach).min(self.columns - 1) {
                let b = (by * self.columns + bx) as usize;
                for &(_, _, id) in &self.points[self.starts[b]..self.starts[b + 1]] {
                    f(id);
                }
            }
        }
    }

    /// Nearest point by the squared metric `metric2` among those whose id passes `accept`,
    /// within `max_distance`; `slack` is how much closer than its centre a point's shape can be
    /// (½ for pixel squares). Returns the distance (not squared) and the id.
    fn nearest(
        &self,
        p: Point2<Px>,
        metric2: impl Fn(f64, f64) -> f64,
        slack: f64,
        accept: impl Fn(u32) -> bool,
        max_distance: f64,
    ) -> Option<(f64, u32)> {
        if self.points.is_empty() {
            return None;
        }
        let (qx, qy) = (
            (p.x.round() as i64).div_euclid(self.bucket_px) - self.x0,
            (p.y.round() as i64).div_euclid(self.bucket_px) - self.y0,
        );
        let last_ring = [qx, self.columns - 1 - qx, qy, self.rows - 1 - qy]
            .into_iter()
            .map(i64::abs)
            .max()
            .unwrap_or(0)
            + 1;
        let max2 = max_distance * max_distance;
        let mut best: Option<(f64, u32)> = None;
        for ring in 0..=last_ring {
            // Every point in this ring is at least this far from p.
            let floor = (((ring - 1).max(0) * self.bucket_px) as f64 - slack).max(0.0);
            if floor * floor > best.map_or(max2, |b| b.0.min(max2)) {
                break;
            }
            for by in (qy - ring)..=(qy + ring) {
                if by < 0 || by >= self.rows {
                    continue;
                }
                let on_edge_row = by == qy - ring || by == qy + ring;
                let step = if on_edge_row { 1 } else { (2 * ring).max(1) };
                let mut bx = qx - ring;
                while bx <= qx + ring {
                    if bx >= 0 && bx < self.columns {
                        let b = (by * self.columns + bx) as usize;
                        for &(x, y, id) in &self.points[self.starts[b]..self.starts[b + 1]] {
                            let d2 = metric2(x, y);
                            if d2 <= max2 && best.is_none_or(|bst| d2 < bst.0) && accept(id) {
                                best = Some((d2, id));
                            }
                        }
                    }
                    bx += step;
                }
            }
        }
        best.map(|(d2, id)| (d2.sqrt(), id))
    }

    /// Nearest pixel square (point = pixel centre).
    fn nearest_square(
        &self,
        p: Point2<Px>,
        accept: impl Fn(u32) -> bool,
        max_distance: f64,
    ) -> Option<(f64, u32)> {
        let metric2 = |x: f64, y: f64| {
            let dx = ((p.x - x).abs() - 0.5).max(0.0);
            let dy = ((p.y - y).abs() - 0.5).max(0.0);
            dx * dx + dy * dy
        };
        self.nearest(p, metric2, 0.5, accept, max_distance)
    }

    /// Nearest point.
    fn nearest_point(
        &self,
        p: Point2<Px>,
        accept: impl Fn(u32) -> bool,
        max_distance: f64,
    ) -> Option<(f64, u32)> {
        self.nearest(
            p,
            |x, y| (p.x - x).powi(2) + (p.y - y).powi(2),
            0.0,
            accept,
            max_distance,
        )
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn bucket_search_matches_brute_force() {
        let pts: Vec<(f64, f64, u32)> = (0..300)
            .map(|i| (((i * 37) % 101) as f64, ((i * 53) % 89) as f64, i % 3))
            .collect();
        let index = BucketIndex::new(&pts);
        for q in [(-20.0, 5.0), (50.3, 44.7), (130.0, 120.0), (7.6, 80.2)] {
            let p = Point2::new(q.0, q.1);
            let brute = pts
                .iter()
                .filter(|t| t.2 != 1)
                .map(|t| {
                    ((p.x - t.0).abs() - 0.5)
                        .max(0.0)
                        .hypot(((p.y - t.1).abs() - 0.5).max(0.0))
                })
                .fold(f64::INFINITY, f64::min);
            let found = index.nearest_square(p, |id| id != 1, f64::INFINITY).unwrap().0;
            assert!((found - brute).abs() < 1e-12, "{q:?}: {found} vs {brute}");
        }
    }

    #[test]
    fn crossing_chords_are_counted() {
        let bow = [
            Point2::new(0.0, 0.0),
            Point2::new(4.0, 4.0),
            Point2::new(4.0, 0.0),
            Point2::new(0.0, 4.0),
        ];
        assert_eq!(self_crossings(&bow), 1);
        let square = [
            Point2::new(0.0, 0.0),
            Point2::new(4.0, 0.0),
            Point2::new(4.0, 4.0),
            Point2::new(0.0, 4.0),
        ];
        assert_eq!(self_crossings(&square), 0);
    }
}
