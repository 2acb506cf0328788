//! The objects in the dish, painted as optical density into [`Layers`]: bubbles and oil
//! droplets, round cells (the only labelled objects), debris blobs and clumps, and fibres.
//!
//! Each `paint_*` draws from the random stream in a fixed order, and the generator calls them in
//! a fixed order (bubbles, cells, debris, fibres): both are part of its output.

use super::ClutterParams;
use crate::rng::SimRng;
use crate::specimen::noise::{smoothstep, Tile};
use crate::specimen::outline::Outline;

/// Share of debris that comes as a clump of several blobs.
const CLUMP_FRACTION: f64 = 0.3;
const CLUMP_BLOBS_MAX: u64 = 5;
/// Outline irregularity of debris (relative radius amplitude).
const DEBRIS_IRREGULARITY: f64 = 0.35;
/// Largest elongation of a debris blob (long over short axis).
const DEBRIS_ELONGATION_MAX: f64 = 3.0;
/// Fibres are drawn as polylines of about this many segments.
const FIBRE_SEGMENTS: usize = 48;
/// Total heading change of a fibre, standard deviation in radians.
const FIBRE_BEND_RAD: f64 = 1.2;
/// Width of a cell's dark rim, µm (at least a pixel is drawn).
const CELL_RIM_UM: f64 = 1.5;
/// Share of bubbles that are oil droplets (thinner, fainter rim).
const DROPLET_FRACTION: f64 = 0.5;
/// Brightening of a bubble centre, as a negative optical density.
const BUBBLE_CENTRE_GAIN: f64 = 0.15;
const MM2_PER_UM2: f64 = 1e-6;
/// Random positions tried for each cell before giving up on it (the dish is full).
const PLACEMENT_TRIES: usize = 30;

/// Optical density layers being painted, row-major.
pub(super) struct Layers {
    width: usize,
    height: usize,
    /// Grey absorbers: fibres, bubbles, cells.
    pub(super) neutral: Vec<f32>,
    /// Debris, which the generator tints.
    pub(super) debris: Vec<f32>,
}

/// Which optical density layer an object adds to.
#[derive(Clone, Copy)]
enum Layer {
    Neutral,
    Debris,
}

impl Layers {
    /// Empty layers for a `width × height` image.
    pub(super) fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            neutral: vec![0.0; n],
            debris: vec![0.0; n],
        }
    }

    /// Adds `od(x, y)` to `layer` at every pixel of the image within `reach` of `(cx, cy)`.
    fn add_near(
        &mut self,
        layer: Layer,
        cx: f64,
        cy: f64,
        reach: f64,
        mut od: impl FnMut(f64, f64, usize) -> f64,
    ) {
        let (w, h) = (self.width as f64, self.height as f64);
        if cx + reach < 0.0 || cy + reach < 0.0 || cx - reach >= w || cy - reach >= h {
            return;
        }
        let (x0, x1) = (
            (cx - reach).max(0.0) as usize,
            ((cx + reach).min(w - 1.0)) as usize,
        );
        let (y0, y1) = (
            (cy - reach).max(0.0) as usize,
            ((cy + reach).min(h - 1.0)) as usize,
        );
        let target = match layer {
            Layer::Neutral => &mut self.neutral,
            Layer::Debris => &mut self.debris,
        };
        for y in y0..=y1 {
            for x in x0..=x1 {
                let idx = y * self.width + x;
                target[idx] += od(x as f64, y as f64, idx) as f32;
            }
        }
    }
}

/// Round cells placed in the dish and their masks.
pub(super) struct PlacedCells {
    /// Row-major, `0` = no cell, `k` = the `k`-th cell placed; empty when none were asked for.
    pub(super) labels: Vec<u32>,
    /// Number of cells placed (fewer than asked when the dish is full).
    pub(super) count: usize,
}

/// Paints the bubbles and oil droplets and returns them as `(cx, cy, radius_px)`.
pub(super) fn paint_bubbles(
    layers: &mut Layers,
    p: &ClutterParams,
    um_per_px: f64,
    rng: &mut SimRng,
) -> Vec<(f64, f64, f64)> {
    let px = |um: f64| um / um_per_px;
    let (w, h) = (layers.width as f64, layers.height as f64);
    let k = p.contrast;
    let mut bubbles = Vec::new();
    for _ in 0..p.bubble_count {
        let r = 0.5 * px(rng.range(p.bubble_diameter_min_um, p.bubble_diameter_max_um));
        let (cx, cy) = (rng.range(0.0, w), rng.range(0.0, h));
        let droplet = rng.uniform() < DROPLET_FRACTION;
        let (rim_start, rim_od, bright) = if droplet {
            (0.78, 0.6 * p.bubble_rim_od, 0.5 * BUBBLE_CENTRE_GAIN)
        } else {
            (0.55, p.bubble_rim_od, BUBBLE_CENTRE_GAIN)
        };
        layers.add_near(Layer::Neutral, cx, cy, r + 1.0, |x, y, _| {
            let s = (x - cx).hypot(y - cy) / r;
            let alpha = ((1.0 - s) * r + 0.5).clamp(0.0, 1.0);
            let od = rim_od * smoothstep(rim_start, 0.95, s) - bright * (1.0 - smoothstep(0.3, rim_start, s));
            k * od * alpha
        });
        bubbles.push((cx, cy, r));
    }
    bubbles
}

/// Paints non-overlapping round cells (dart throwing), kept out of the `bubbles`, labelled in
/// placement order.
pub(super) fn paint_cells(
    layers: &mut Layers,
    grain: &Tile,
    bubbles: &[(f64, f64, f64)],
    p: &ClutterParams,
    um_per_px: f64,
    rng: &mut SimRng,
) -> PlacedCells {
    let px = |um: f64| um / um_per_px;
    let (w, h) = (layers.width as f64, layers.height as f64);
    let k = p.contrast;
    let n = layers.width * layers.height;
    let mut labels = if p.cell_count > 0 {
        vec![0u32; n]
    } else {
        Vec::new()
    };
    let mut placed: Vec<(f64, f64, f64)> = Vec::new();
    // Placed cells bucketed by centre: overlapping cells lie within one bucket of each other.
    let bucket_px = px(p.cell_diameter_max_um) + 1.0;
    let (nbx, nby) = ((w / bucket_px) as usize + 1, (h / bucket_px) as usize + 1);
    let bucket_of = |x: f64, y: f64| ((x / bucket_px) as usize, (y / bucket_px) as usize);
    let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); if p.cell_count > 0 { nbx * nby } else { 0 }];
    let rim_px = px(CELL_RIM_UM).max(0.7);
    for _ in 0..p.cell_count {
        let r = 0.5 * px(rng.range(p.cell_diameter_min_um, p.cell_diameter_max_um));
        let spot = (0..PLACEMENT_TRIES)
            .map(|_| (rng.range(0.0, w), rng.range(0.0, h)))
            .find(|&(x, y)| {
                let clear = |&(ox, oy, or): &(f64, f64, f64)| (x - ox).hypot(y - oy) > r + or + 1.0;
                let (bx, by) = bucket_of(x, y);
                let near = (by.saturating_sub(1)..=(by + 1).min(nby - 1))
                    .flat_map(|j| (bx.saturating_sub(1)..=(bx + 1).min(nbx - 1)).map(move |i| j * nbx + i));
                bubbles.iter().all(clear)
                    && near
                        .flat_map(|b| &buckets[b])
                        .all(|&c| clear(&placed[c as usize]))
            });
        let Some((cx, cy)) = spot else { continue };
        let (bx, by) = bucket_of(cx, cy);
        buckets[by * nbx + bx].push(placed.len() as u32);
        placed.push((cx, cy, r));
        let label = placed.len() as u32;
        // At least the pixel holding the centre belongs to the cell, however small it is.
        let label_r = r.max(0.75);
        let offset = rng.below(4096) as i64;
        layers.add_near(Layer::Neutral, cx, cy, r + 2.0 * rim_px + 1.0, |x, y, idx| {
            let rho = (x - cx).hypot(y - cy);
            let alpha = ((r - rho) + 0.5).clamp(0.0, 1.0);
            let body = p.cell_od * (1.0 + 0.3 * f64::from(grain.at(x as i64 + offset, y as i64)));
            let rim = p.cell_rim_od * (-((rho - r + 0.5 * rim_px) / rim_px).powi(2)).exp();
            if rho <= label_r {
                labels[idx] = label;
            }
            k * (body * alpha + rim)
        });
    }
    PlacedCells {
        labels,
        count: placed.len(),
    }
}

/// Paints debris: log-uniform sizes, some in clumps.
pub(super) fn paint_debris(
    layers: &mut Layers,
    grain: &Tile,
    p: &ClutterParams,
    um_per_px: f64,
    rng: &mut SimRng,
) {
    let px = |um: f64| um / um_per_px;
    let (w, h) = (layers.width as f64, layers.height as f64);
    let k = p.contrast;
    let area_mm2 = w * h * um_per_px * um_per_px * MM2_PER_UM2;
    let debris_count = (p.debris_per_mm2 * area_mm2).round() as usize;
    let (ln_min, ln_max) = (p.debris_size_min_um.ln(), p.debris_size_max_um.ln());
    for _ in 0..debris_count {
        let r = 0.5 * px(rng.range(ln_min, ln_max).exp());
        let (cx, cy) = (rng.range(0.0, w), rng.range(0.0, h));
        let od = k * p.debris_od * rng.range(0.3, 1.0);
        let blobs = if rng.uniform() < CLUMP_FRACTION {
            2 + rng.below(CLUMP_BLOBS_MAX - 1)
        } else {
            1
        };
        for b in 0..blobs {
            let (bx, by, br) = if b == 0 {
                (cx, cy, r)
            } else {
                let a = rng.range(0.0, std::f64::consts::TAU);
                (cx + r * a.cos(), cy + r * a.sin(), r * rng.range(0.3, 0.8))
            };
            paint_blob(layers, grain, (bx, by, br), od, rng);
        }
    }
}

/// One irregular, possibly elongated debris blob `(cx, cy, radius_px)` of peak density `od`.
fn paint_blob(layers: &mut Layers, grain: &Tile, (cx, cy, r): (f64, f64, f64), od: f64, rng: &mut SimRng) {
    let outline = Outline::random(rng, DEBRIS_IRREGULARITY);
    let stretch = rng.range(1.0, DEBRIS_ELONGATION_MAX).sqrt();
    let angle = rng.range(0.0, std::f64::consts::PI);
    let (cos, sin) = (angle.cos(), angle.sin());
    let offset = rng.below(4096) as i64;
    // Sub-pixel particles keep their integrated density instead of filling a whole pixel.
    let od = od * (r / 0.75).powi(2).min(1.0);
    layers.add_near(
        Layer::Debris,
        cx,
        cy,
        r * stretch * outline.max_radius() + 1.0,
        |x, y, _| {
            let (dx, dy) = (x - cx, y - cy);
            let (u, v) = ((dx * cos + dy * sin) / stretch, (dy * cos - dx * sin) * stretch);
            let rho = u.hypot(v);
            let (c, s) = if rho > 1e-9 {
                (u / rho, v / rho)
            } else {
                (1.0, 0.0)
            };
            let boundary = r * outline.radius(c, s);
            let alpha = (boundary - rho + 0.5).clamp(0.0, 1.0);
            if alpha <= 0.0 {
                return 0.0;
            }
            // Thick particles refract most at their edge.
            let edge = 0.75 + 0.35 * smoothstep(0.5, 1.0, rho / boundary);
            let texture = 1.0 + 0.25 * f64::from(grain.at(x as i64 + offset, y as i64 - offset));
            (od * alpha * edge * texture).max(0.0)
        },
    );
}

/// Paints the fibres, if any.
pub(super) fn paint_fibres(layers: &mut Layers, p: &ClutterParams, um_per_px: f64, rng: &mut SimRng) {
    let n = layers.width * layers.height;
    if p.fibre_count > 0 {
        let mut fibres = FibreCoverage {
            stamp: vec![u32::MAX; n],
            coverage: vec![0.0; n],
            next_id: 0,
        };
        for _ in 0..p.fibre_count {
            paint_fibre(layers, &mut fibres, p, um_per_px, rng);
        }
    }
}

/// One thin curved fibre crossing (part of) the view.
fn paint_fibre(
    layers: &mut Layers,
    fibres: &mut FibreCoverage,
    p: &ClutterParams,
    um_per_px: f64,
    rng: &mut SimRng,
) {
    let (w, h) = (layers.width as f64, layers.height as f64);
    let length = rng.range(p.fibre_length_min_um, p.fibre_length_max_um) / um_per_px;
    let half_width = 0.5 * p.fibre_width_um * rng.range(0.6, 1.4) / um_per_px;
    let step = length / FIBRE_SEGMENTS as f64;
    let bend_per_step = FIBRE_BEND_RAD / (FIBRE_SEGMENTS as f64).sqrt();
    let heading = rng.range(0.0, std::f64::consts::TAU);
    // Start mid-fibre in view and grow both ways, so every fibre crosses the view somewhere.
    let start = (rng.range(0.0, w), rng.range(0.0, h));
    let mut grow = |sign: f64| {
        let (mut a, mut at) = (heading, start);
        (0..FIBRE_SEGMENTS / 2)
            .map(|_| {
                a += rng.gaussian(0.0, bend_per_step);
                at = (at.0 + sign * step * a.cos(), at.1 + sign * step * a.sin());
                at
            })
            .collect::<Vec<_>>()
    };
    let mut points = grow(-1.0);
    points.reverse();
    points.push(start);
    points.extend(grow(1.0));

    let od = p.contrast * p.fibre_od * (half_width * 2.0).min(1.0);
    let reach = half_width + 1.5;
    let fibre = fibres.next_id;
    fibres.next_id += 1;
    for seg in points.windows(2) {
        let ((ax, ay), (qx, qy)) = (seg[0], seg[1]);
        let (x0, x1) = (ax.min(qx) - reach, ax.max(qx) + reach);
        let (y0, y1) = (ay.min(qy) - reach, ay.max(qy) + reach);
        if x1 < 0.0 || y1 < 0.0 || x0 > w - 1.0 || y0 > h - 1.0 {
            continue;
        }
        let (dx, dy) = (qx - ax, qy - ay);
        let len2 = (dx * dx + dy * dy).max(1e-12);
        for y in y0.max(0.0) as usize..=y1.min(h - 1.0) as usize {
            for x in x0.max(0.0) as usize..=x1.min(w - 1.0) as usize {
                let (px, py) = (x as f64 - ax, y as f64 - ay);
                let t = ((px * dx + py * dy) / len2).clamp(0.0, 1.0);
                let coverage = (half_width + 0.5 - (px - t * dx).hypot(py - t * dy)).clamp(0.0, 1.0) as f32;
                if coverage <= 0.0 {
                    continue;
                }
                // Where segments of one fibre overlap (its joints), only the larger coverage counts.
                let idx = y * layers.width + x;
                let before = if fibres.stamp[idx] == fibre {
                    fibres.coverage[idx]
                } else {
                    0.0
                };
                if coverage > before {
                    layers.neutral[idx] += od as f32 * (coverage - before);
                    (fibres.stamp[idx], fibres.coverage[idx]) = (fibre, coverage);
                }
            }
        }
    }
}

/// Which fibre last painted each pixel, and how much of the pixel it covered.
struct FibreCoverage {
    stamp: Vec<u32>,
    coverage: Vec<f32>,
    next_id: u32,
}

#[cfg(test)]
mod tests {
    use super::super::tests::scene;
    use super::super::ClutterParams;

    #[test]
    fn cells_are_labelled_as_disks() {
        let image = scene(&ClutterParams::default(), 2);
        assert!(!image.cells.is_empty());
        for (k, cell) in image.cells.iter().enumerate() {
            assert_eq!(cell.id as usize, k + 1);
            assert_eq!(
                cell.area_px,
                image.labels.iter().filter(|&&l| l == cell.id).count()
            );
            assert!(cell.area_px > 0);
            assert!(
                cell.touches_border || (8.0..=35.0).contains(&cell.diameter_um),
                "{cell:?}"
            );
        }
    }
}
