//! Shared helpers for mm-plan's integration tests: fixtures, simulator scenes, and an
//! independent oracle (brute force, no code shared with the verifier).
#![allow(dead_code, clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use mm_core::{LabelImage, LabelStats, Point2, Px};
use mm_plan::{CellPath, PlanParams, RefusalReason};
use mm_sim::{Scene, SimConfig, Simulator};

/// The eight DSB2018 H&E label images, `(short id, labels)`.
pub fn dsb_tiles() -> Vec<(String, LabelImage)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/dsb2018_he");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let img = image::open(&p).unwrap().into_luma16();
            let (w, h) = img.dimensions();
            let labels =
                LabelImage::from_vec(w, h, img.into_raw().into_iter().map(u32::from).collect()).unwrap();
            (p.file_stem().unwrap().to_string_lossy().into_owned(), labels)
        })
        .collect()
}

/// A simulated tissue scene's true labels and its needle's planning parameters.
pub struct TissueScene {
    pub labels: LabelImage,
    pub params: PlanParams,
    pub um_per_px: f64,
}

/// Turning radius the tissue tests ask for: 2 µm.
pub const TISSUE_TURN_RADIUS_UM: f64 = 2.0;

/// One seed's scene, filled in by the first test that needs it.
type SceneSlot = Arc<OnceLock<Arc<TissueScene>>>;

/// The scene of `seed`, generated once per test binary and shared by its tests.
pub fn cached_tissue_scene(seed: u64) -> Arc<TissueScene> {
    static CACHE: OnceLock<Mutex<BTreeMap<u64, SceneSlot>>> = OnceLock::new();
    let slot = CACHE
        .get_or_init(|| Mutex::new(BTreeMap::new()))
        .lock()
        .unwrap()
        .entry(seed)
        .or_default()
        .clone();
    slot.get_or_init(|| Arc::new(tissue_scene(seed))).clone()
}

/// The default tissue scene (1280 × 1024, 40x) for `seed`. Margin = needle width where it
/// crosses the 5 µm section (tip diameter plus the taper over the section's depth) plus the
/// simulator's damage tolerance as clearance: (1.12 + 1.0) µm = 10.5 px.
pub fn tissue_scene(seed: u64) -> TissueScene {
    let config = SimConfig::for_scene(Scene::Tissue);
    let (w, h) = (config.camera.width_px, config.camera.height_px);
    let needle = &config.needle;
    let needle_width_um = 2.0
        * (needle.tip_radius_um
            + config.specimen.thickness_um * needle.taper_half_angle_deg.to_radians().tan());
    let clearance_um = config.cutting.damage_tolerance_um;
    let sim = Simulator::new(config, seed).unwrap();
    let um_per_px = sim.um_per_px();
    let labels = LabelImage::from_vec(w, h, sim.ground_truth().labels()).unwrap();
    let params = PlanParams::for_needle(
        needle_width_um / um_per_px,
        clearance_um / um_per_px,
        TISSUE_TURN_RADIUS_UM / um_per_px,
    );
    TissueScene {
        labels,
        params,
        um_per_px,
    }
}

/// The variant name of a refusal reason (`"TouchesBorder"`, …).
pub fn kind(reason: &RefusalReason) -> &'static str {
    match reason {
        RefusalReason::TouchesBorder { .. } => "TouchesBorder",
        RefusalReason::TooSmall { .. } => "TooSmall",
        RefusalReason::NeighbourTooClose { .. } => "NeighbourTooClose",
        RefusalReason::LeavesView { .. } => "LeavesView",
        RefusalReason::NotClosed { .. } => "NotClosed",
        RefusalReason::NotEnclosed { .. } => "NotEnclosed",
        RefusalReason::ClearanceNotMet { .. } => "ClearanceNotMet",
        RefusalReason::NeighbourClearanceNotMet { .. } => "NeighbourClearanceNotMet",
        RefusalReason::EnclosesNeighbour { .. } => "EnclosesNeighbour",
        RefusalReason::CurvatureNotMet { .. } => "CurvatureNotMet",
        RefusalReason::SelfIntersecting { .. } => "SelfIntersecting",
        RefusalReason::TooCloseToPath { .. } => "TooCloseToPath",
        RefusalReason::NoOutline => "NoOutline",
        RefusalReason::SplitIntoParts { .. } => "SplitIntoParts",
    }
}

/// Counts of refusal kinds.
pub fn tally<'a>(reasons: impl IntoIterator<Item = &'a RefusalReason>) -> BTreeMap<&'static str, usize> {
    let mut t = BTreeMap::new();
    for r in reasons {
        *t.entry(kind(r)).or_default() += 1;
    }
    t
}

/// Pixel centres of `label`.
pub fn pixels_of(labels: &LabelImage, label: u32) -> Vec<(i64, i64)> {
    let w = labels.width() as usize;
    labels
        .as_slice()
        .iter()
        .enumerate()
        .filter(|&(_, &l)| l == label)
        .map(|(i, _)| ((i % w) as i64, (i / w) as i64))
        .collect()
}

/// Pixels of `label` with a 4-neighbour of another label (or the image edge).
pub fn boundary_of(labels: &LabelImage, label: u32) -> Vec<(i64, i64)> {
    let same = |x: i64, y: i64| x >= 0 && y >= 0 && labels.get(x as u32, y as u32) == Some(label);
    pixels_of(labels, label)
        .into_iter()
        .filter(|&(x, y)| !(same(x - 1, y) && same(x + 1, y) && same(x, y - 1) && same(x, y + 1)))
        .collect()
}

/// Squared distance from `p` to the square of pixel `(x, y)`.
pub fn square_distance2(p: Point2<Px>, (x, y): (i64, i64)) -> f64 {
    let dx = ((p.x - x as f64).abs() - 0.5).max(0.0);
    let dy = ((p.y - y as f64).abs() - 0.5).max(0.0);
    dx * dx + dy * dy
}

/// Winding number of the closed polyline around `p` (non-zero: inside).
pub fn winding(polygon: &[Point2<Px>], p: Point2<Px>) -> i32 {
    let n = polygon.len();
    let mut w = 0;
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        let left = (b.x - a.x) * (p.y - a.y) - (p.x - a.x) * (b.y - a.y);
        if a.y <= p.y {
            if b.y > p.y && left > 0.0 {
                w += 1;
            }
        } else if b.y <= p.y && left < 0.0 {
            w -= 1;
        }
    }
    w
}

/// How many of `pixels` have winding number zero around the closed polyline: per row, the
/// signed crossings of the row's centre line swept from the left.
pub fn unwound(polygon: &[Point2<Px>], pixels: &[(i64, i64)]) -> usize {
    let mut rows: BTreeMap<i64, Vec<i64>> = BTreeMap::new();
    for &(x, y) in pixels {
        rows.entry(y).or_default().push(x);
    }
    let n = polygon.len();
    let mut outside = 0;
    for (y, mut xs) in rows {
        let yf = y as f64;
        let mut crossings: Vec<(f64, i32)> = (0..n)
            .filter_map(|i| {
                let (a, b) = (polygon[i], polygon[(i + 1) % n]);
                let upward = a.y <= yf && b.y > yf;
                let downward = a.y > yf && b.y <= yf;
                (upward || downward).then(|| {
                    let x = a.x + (yf - a.y) / (b.y - a.y) * (b.x - a.x);
                    (x, if upward { 1 } else { -1 })
                })
            })
            .collect();
        crossings.sort_by(|p, q| p.0.total_cmp(&q.0));
        xs.sort_unstable();
        let (mut k, mut wind) = (0, 0);
        for x in xs {
            while k < crossings.len() && crossings[k].0 < x as f64 {
                wind += crossings[k].1;
                k += 1;
            }
            if wind == 0 {
                outside += 1;
            }
        }
    }
    outside
}

/// What the oracle measured on a path's output points.
#[derive(Debug)]
pub struct Oracle {
    /// Least distance from any output point to the cell's pixel squares.
    pub min_clearance_px: f64,
    /// Least distance from any output point to another selected cell's pixel squares.
    pub min_neighbour_clearance_px: f64,
    /// Cell pixels not enclosed (winding number zero).
    pub pixels_outside: usize,
    /// Largest turning angle between consecutive output chords divided by their mean length
    /// (a discrete curvature), 1/px.
    pub max_discrete_curvature: f64,
}

/// Brute-force measurements of `path.points` against `labels`, the cell, and `others`.
pub fn oracle(labels: &LabelImage, path: &CellPath, others: &[u32]) -> Oracle {
    let points = &path.points;
    let boundary = boundary_of(labels, path.cell);
    let least2 = |set: &[(i64, i64)]| {
        let mut best = f64::INFINITY;
        for &p in points {
            for &q in set {
                best = best.min(square_distance2(p, q));
            }
        }
        best.sqrt()
    };
    let min_clearance_px = least2(&boundary);
    let (x0, x1, y0, y1) = points.iter().fold(
        (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY),
        |b, p| (b.0.min(p.x), b.1.max(p.x), b.2.min(p.y), b.3.max(p.y)),
    );
    let near: Vec<(i64, i64)> = others
        .iter()
        .filter(|&&o| o != path.cell)
        .flat_map(|&o| boundary_of(labels, o))
        .filter(|&(x, y)| {
            let reach = 50.0;
            (x as f64) > x0 - reach
                && (x as f64) < x1 + reach
                && (y as f64) > y0 - reach
                && (y as f64) < y1 + reach
        })
        .collect();
    let min_neighbour_clearance_px = least2(&near);
    let polygon = &points[..points.len() - 1];
    let pixels_outside = unwound(polygon, &pixels_of(labels, path.cell));
    let n = polygon.len();
    let max_discrete_curvature = (0..n)
        .map(|i| {
            let (a, b, c) = (polygon[(i + n - 1) % n], polygon[i], polygon[(i + 1) % n]);
            let (u, v) = (b - a, c - b);
            let turn = u.cross(&v).atan2(u.dot(&v)).abs();
            turn / (0.5 * (u.norm() + v.norm()))
        })
        .fold(0.0, f64::max);
    Oracle {
        min_clearance_px,
        min_neighbour_clearance_px,
        pixels_outside,
        max_discrete_curvature,
    }
}

/// `labels` cut to the window `s`'s box `± pad` (clipped to the image) with only `cell` kept:
/// the cell as if it were the only one selected. Returns the crop and its origin.
pub fn alone(labels: &LabelImage, cell: u32, s: &LabelStats, pad: u32) -> (LabelImage, (u32, u32)) {
    let x0 = s.min_x.saturating_sub(pad);
    let y0 = s.min_y.saturating_sub(pad);
    let x1 = (s.max_x + pad).min(labels.width() - 1);
    let y1 = (s.max_y + pad).min(labels.height() - 1);
    let mut crop = LabelImage::zeros(x1 - x0 + 1, y1 - y0 + 1).unwrap();
    for y in y0..=y1 {
        for x in x0..=x1 {
            if labels.get(x, y) == Some(cell) {
                crop.set(x - x0, y - y0, cell);
            }
        }
    }
    (crop, (x0, y0))
}

/// Gap between the nearest pixel centres of two labels, brute force.
pub fn centre_gap(labels: &LabelImage, a: u32, b: u32) -> f64 {
    let (pa, pb) = (boundary_of(labels, a), boundary_of(labels, b));
    let mut best = i64::MAX;
    for &(x, y) in &pa {
        for &(u, v) in &pb {
            best = best.min((x - u).pow(2) + (y - v).pow(2));
        }
    }
    (best as f64).sqrt()
}
