//! A dish or slide with debris at low magnification: the DFTS adverse case (5x, ~3.5 µm/px).
//!
//! # Model
//! Everything is a grey absorber summed in optical density over a smooth, uneven background,
//! `T_c = T_bg(x) · exp(-(n + b·tint_c))`: `n` the neutral density of fibres, bubbles and cells,
//! `b` the density of debris, which is slightly brown (absorbs blue a little more).
//! * Debris: irregular blobs (random low-order harmonic outlines), log-uniform sizes so that
//!   small ones dominate, some in clumps, darker towards their refracting edge.
//! * Fibres: thin curved threads (a random walk of headings), partly outside the view.
//! * Bubbles and droplets: a bright centre (they focus light; `T` may reach 1) inside a thick dark
//!   refraction rim, thinner for oil droplets.
//! * Cells: round, translucent, with a slightly darker rim.
//!
//! # Labels
//! The round cells are labelled `1..=n` in placement order (they never overlap each other or a
//! bubble, so each mask is a digital disk, 4-connected); debris, fibres and bubbles are not cells
//! and stay 0. With `cell_count = 0`, `labels` is empty.
//!
//! [`ClutterParams::clean`] is the nearly clean dish of the DFTS clean-background scene.

use serde::{Deserialize, Serialize};

use super::tissue::{cell_truths, check_order, check_range, CoarseField, Outline, Tile};
use super::{ParamError, SpecimenImage};
use crate::rng::SimRng;

/// Extra absorption of debris per channel (R, G, B), scaled by `debris_tint`.
const DEBRIS_TINT_RGB: [f64; 3] = [0.0, 0.4, 1.0];
/// Share of debris that comes as a clump of several blobs.
const CLUMP_FRACTION: f64 = 0.3;
const CLUMP_BLOBS_MAX: u64 = 5;
/// Outline irregularity of debris (relative radius amplitude).
const DEBRIS_IRREGULARITY: f64 = 0.35;
/// Largest elongation of a debris blob (long over short axis).
const DEBRIS_ELONGATION_MAX: f64 = 3.0;
/// Grain of the texture inside debris and cells.
const GRAIN_UM: f64 = 4.0;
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
/// Plane waves summed for the background unevenness.
const BACKGROUND_WAVES: usize = 6;

/// Parameters of the cluttered dish.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClutterParams {
    /// Mean transmittance of the empty dish (0.05 to 1).
    pub background_transmittance: f64,
    /// Relative amplitude of the smooth background unevenness (0 to 0.5).
    pub background_unevenness: f64,
    /// Wavelength of the background unevenness, µm (10 to 100000).
    pub background_scale_um: f64,
    /// Debris particles per mm² (0 to 1000).
    pub debris_per_mm2: f64,
    /// Smallest debris size (equivalent diameter), µm (0.5 to 2000).
    pub debris_size_min_um: f64,
    /// Largest debris size, µm (0.5 to 2000, at least the minimum).
    pub debris_size_max_um: f64,
    /// Optical density of the darkest debris (0 to 5).
    pub debris_od: f64,
    /// Brownish tint of debris: extra blue (and some green) absorption, relative (0 to 1).
    pub debris_tint: f64,
    /// Number of fibres (0 to 100).
    pub fibre_count: u32,
    /// Shortest fibre, µm (1 to 100000).
    pub fibre_length_min_um: f64,
    /// Longest fibre, µm (1 to 100000, at least the minimum).
    pub fibre_length_max_um: f64,
    /// Mean fibre width, µm (0.1 to 100).
    pub fibre_width_um: f64,
    /// Optical density of a fibre (0 to 5).
    pub fibre_od: f64,
    /// Number of air bubbles and oil droplets (0 to 100).
    pub bubble_count: u32,
    /// Smallest bubble diameter, µm (1 to 10000).
    pub bubble_diameter_min_um: f64,
    /// Largest bubble diameter, µm (1 to 10000, at least the minimum).
    pub bubble_diameter_max_um: f64,
    /// Optical density of a bubble's dark rim (0 to 5).
    pub bubble_rim_od: f64,
    /// Number of round cells (0 to 10000; fewer when the dish is full).
    pub cell_count: u32,
    /// Smallest cell diameter, µm (1 to 500).
    pub cell_diameter_min_um: f64,
    /// Largest cell diameter, µm (1 to 500, at least the minimum).
    pub cell_diameter_max_um: f64,
    /// Optical density of a cell's body (0 to 5).
    pub cell_od: f64,
    /// Extra optical density of a cell's rim (0 to 5).
    pub cell_rim_od: f64,
    /// Scale of every object's optical density: 1 as given, 0 invisible (0 to 10).
    pub contrast: f64,
}

impl Default for ClutterParams {
    /// The DFTS adverse case: a dirty dish with debris, fibres, a few bubbles and cells.
    fn default() -> Self {
        Self {
            background_transmittance: 0.85,
            background_unevenness: 0.04,
            background_scale_um: 1500.0,
            debris_per_mm2: 15.0,
            debris_size_min_um: 4.0,
            debris_size_max_um: 150.0,
            debris_od: 1.2,
            debris_tint: 0.15,
            fibre_count: 4,
            fibre_length_min_um: 300.0,
            fibre_length_max_um: 1500.0,
            fibre_width_um: 5.0,
            fibre_od: 0.5,
            bubble_count: 3,
            bubble_diameter_min_um: 60.0,
            bubble_diameter_max_um: 400.0,
            bubble_rim_od: 1.2,
            cell_count: 25,
            cell_diameter_min_um: 12.0,
            cell_diameter_max_um: 30.0,
            cell_od: 0.08,
            cell_rim_od: 0.3,
            contrast: 1.0,
        }
    }
}

impl ClutterParams {
    /// A nearly clean dish: the smooth background and a few small particles.
    pub fn clean() -> Self {
        Self {
            background_unevenness: 0.03,
            debris_per_mm2: 0.5,
            debris_size_max_um: 20.0,
            fibre_count: 0,
            bubble_count: 0,
            cell_count: 0,
            ..Self::default()
        }
    }

    /// Checks every field against its documented range, naming the first offending key.
    pub fn validate(&self) -> Result<(), ParamError> {
        let ranges: [(&'static str, f64, f64, f64); 22] = [
            (
                "background_transmittance",
                self.background_transmittance,
                0.05,
                1.0,
            ),
            ("background_unevenness", self.background_unevenness, 0.0, 0.5),
            ("background_scale_um", self.background_scale_um, 10.0, 100_000.0),
            ("debris_per_mm2", self.debris_per_mm2, 0.0, 1000.0),
            ("debris_size_min_um", self.debris_size_min_um, 0.5, 2000.0),
            ("debris_size_max_um", self.debris_size_max_um, 0.5, 2000.0),
            ("debris_od", self.debris_od, 0.0, 5.0),
            ("debris_tint", self.debris_tint, 0.0, 1.0),
            ("fibre_count", f64::from(self.fibre_count), 0.0, 100.0),
            ("fibre_length_min_um", self.fibre_length_min_um, 1.0, 100_000.0),
            ("fibre_length_max_um", self.fibre_length_max_um, 1.0, 100_000.0),
            ("fibre_width_um", self.fibre_width_um, 0.1, 100.0),
            ("fibre_od", self.fibre_od, 0.0, 5.0),
            ("bubble_count", f64::from(self.bubble_count), 0.0, 100.0),
            (
                "bubble_diameter_min_um",
                self.bubble_diameter_min_um,
                1.0,
                10_000.0,
            ),
            (
                "bubble_diameter_max_um",
                self.bubble_diameter_max_um,
                1.0,
                10_000.0,
            ),
            ("bubble_rim_od", self.bubble_rim_od, 0.0, 5.0),
            ("cell_count", f64::from(self.cell_count), 0.0, 10_000.0),
            ("cell_diameter_min_um", self.cell_diameter_min_um, 1.0, 500.0),
            ("cell_diameter_max_um", self.cell_diameter_max_um, 1.0, 500.0),
            ("cell_od", self.cell_od, 0.0, 5.0),
            ("cell_rim_od", self.cell_rim_od, 0.0, 5.0),
        ];
        for (key, value, min, max) in ranges {
            check_range(key, value, min, max)?;
        }
        check_range("contrast", self.contrast, 0.0, 10.0)?;
        let pairs = [
            (
                ("debris_size_min_um", self.debris_size_min_um),
                ("debris_size_max_um", self.debris_size_max_um),
            ),
            (
                ("fibre_length_min_um", self.fibre_length_min_um),
                ("fibre_length_max_um", self.fibre_length_max_um),
            ),
            (
                ("bubble_diameter_min_um", self.bubble_diameter_min_um),
                ("bubble_diameter_max_um", self.bubble_diameter_max_um),
            ),
            (
                ("cell_diameter_min_um", self.cell_diameter_min_um),
                ("cell_diameter_max_um", self.cell_diameter_max_um),
            ),
        ];
        pairs
            .into_iter()
            .try_for_each(|(lower, upper)| check_order(lower, upper))
    }
}

/// Optical density layers being painted, row-major.
struct Layers {
    width: usize,
    height: usize,
    neutral: Vec<f32>,
    debris: Vec<f32>,
}

/// Which optical density layer an object adds to.
#[derive(Clone, Copy)]
enum Layer {
    Neutral,
    Debris,
}

impl Layers {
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

/// Generates a `width × height` cluttered dish at `um_per_px`, consuming `rng` deterministically.
///
/// About 40 ms for 1280×1024 at 3.5 µm/px with the defaults.
///
/// # Panics
/// If `um_per_px` is not finite and positive, or `params` fails [`ClutterParams::validate`]
/// (checked in debug builds; release builds may give a meaningless scene).
pub fn generate_clutter(
    params: &ClutterParams,
    width: usize,
    height: usize,
    um_per_px: f64,
    rng: &mut SimRng,
) -> SpecimenImage {
    assert!(
        um_per_px.is_finite() && um_per_px > 0.0,
        "um_per_px must be positive, got {um_per_px}"
    );
    debug_assert_eq!(params.validate(), Ok(()));
    let n = width * height;
    if n == 0 {
        return super::blank(width, height, params.background_transmittance as f32);
    }
    let p = params;
    let px = |um: f64| um / um_per_px;
    let (w, h) = (width as f64, height as f64);
    let k = p.contrast;
    let mut layers = Layers {
        width,
        height,
        neutral: vec![0.0; n],
        debris: vec![0.0; n],
    };
    let grain = Tile::new(rng, px(GRAIN_UM), 2);

    // Unevenness as a few random plane waves: smooth and isotropic (value noise shows its grid on
    // an empty background), bounded by `background_unevenness` after normalising.
    let waves: Vec<(f64, f64, f64, f64)> = (0..BACKGROUND_WAVES)
        .map(|_| {
            let k = std::f64::consts::TAU / (px(p.background_scale_um) * rng.range(0.6, 1.4));
            let a = rng.range(0.0, std::f64::consts::TAU);
            (
                k * a.cos(),
                k * a.sin(),
                rng.range(0.0, std::f64::consts::TAU),
                rng.range(0.5, 1.0),
            )
        })
        .collect();
    let norm: f64 = waves.iter().map(|w| w.3).sum();
    let background = CoarseField::new(w, h, (0.05 * px(p.background_scale_um)).max(1.0), |x, y| {
        let wave: f64 = waves
            .iter()
            .map(|&(kx, ky, phase, a)| a * (kx * x + ky * y + phase).cos())
            .sum();
        p.background_transmittance * (1.0 + p.background_unevenness * wave / norm)
    });

    // Bubbles first: cells are kept out of them.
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

    // Cells: non-overlapping disks (dart throwing), labelled in placement order.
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

    // Debris: log-uniform sizes, some in clumps.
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
            paint_blob(&mut layers, &grain, (bx, by, br), od, rng);
        }
    }

    if p.fibre_count > 0 {
        let mut fibres = FibreCoverage {
            stamp: vec![u32::MAX; n],
            coverage: vec![0.0; n],
            next_id: 0,
        };
        for _ in 0..p.fibre_count {
            paint_fibre(&mut layers, &mut fibres, p, um_per_px, rng);
        }
    }

    let tint: [f32; 3] = DEBRIS_TINT_RGB.map(|t| (1.0 + p.debris_tint * t) as f32);
    let background = background.upsample(width, height);
    let mut transmittance_rgb = vec![0.0f32; 3 * n];
    for idx in 0..n {
        let (neutral, debris) = (layers.neutral[idx], layers.debris[idx]);
        for c in 0..3 {
            let t = background[idx] * (-(neutral + debris * tint[c])).exp();
            transmittance_rgb[3 * idx + c] = t.clamp(f32::MIN_POSITIVE, 1.0);
        }
    }
    let cells = if labels.is_empty() {
        Vec::new()
    } else {
        cell_truths(&labels, width, height, placed.len(), um_per_px)
    };
    SpecimenImage {
        width,
        height,
        transmittance_rgb,
        labels,
        cells,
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

fn smoothstep(edge0: f64, edge1: f64, x: f64) -> f64 {
    let t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(params: &ClutterParams, seed: u64) -> SpecimenImage {
        generate_clutter(params, 640, 512, 3.5, &mut SimRng::new(seed, 0))
    }

    fn grey(image: &SpecimenImage) -> Vec<f32> {
        image
            .transmittance_rgb
            .chunks(3)
            .map(|t| (t[0] + t[1] + t[2]) / 3.0)
            .collect()
    }

    #[test]
    fn same_seed_same_image_different_seed_different() {
        let p = ClutterParams::default();
        let (a, b, c) = (scene(&p, 3), scene(&p, 3), scene(&p, 4));
        assert_eq!(a.transmittance_rgb, b.transmittance_rgb);
        assert_eq!((&a.labels, &a.cells), (&b.labels, &b.cells));
        assert_ne!(a.transmittance_rgb, c.transmittance_rgb);
    }

    #[test]
    fn default_dish_has_dark_debris_and_is_grey() {
        let p = ClutterParams::default();
        let image = scene(&p, 1);
        let g = grey(&image);
        assert!(image.transmittance_rgb.iter().all(|t| *t > 0.0 && *t <= 1.0));
        let dark = g
            .iter()
            .filter(|&&t| f64::from(t) < 0.5 * p.background_transmittance)
            .count();
        assert!(dark > 200, "{dark} dark pixels");
        // Grey-ish: channels differ by a few per cent at most, on average.
        let tint: f32 = image
            .transmittance_rgb
            .chunks(3)
            .map(|t| (t[0] - t[2]).abs())
            .sum::<f32>()
            / g.len() as f32;
        assert!(tint < 0.03, "mean |R - B| = {tint}");
    }

    #[test]
    fn no_objects_leave_the_smooth_background() {
        let p = ClutterParams {
            debris_per_mm2: 0.0,
            fibre_count: 0,
            bubble_count: 0,
            cell_count: 0,
            ..ClutterParams::default()
        };
        let image = scene(&p, 1);
        assert!(image.labels.is_empty() && image.cells.is_empty());
        let g = grey(&image);
        let (lo, hi) = g
            .iter()
            .fold((f32::MAX, f32::MIN), |(lo, hi), &t| (lo.min(t), hi.max(t)));
        let spread = f64::from(hi - lo) / p.background_transmittance;
        assert!(spread <= 2.0 * p.background_unevenness + 1e-3, "spread {spread}");
        // Smooth: neighbouring pixels differ by far less than the total unevenness.
        let step = g
            .chunks(image.width)
            .flat_map(|row| row.windows(2).map(|w| (w[1] - w[0]).abs()))
            .fold(0.0f32, f32::max);
        assert!(step < 0.002, "largest step {step}");
    }

    #[test]
    fn clean_dish_is_nearly_uniform() {
        let p = ClutterParams::clean();
        let g = grey(&scene(&p, 1));
        let clear = g
            .iter()
            .filter(|&&t| (f64::from(t) / p.background_transmittance - 1.0).abs() <= 0.05)
            .count();
        assert!(
            clear as f64 > 0.995 * g.len() as f64,
            "{clear} of {} pixels are background",
            g.len()
        );
    }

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

    #[test]
    fn validate_names_the_bad_key() {
        assert_eq!(ClutterParams::default().validate(), Ok(()));
        assert_eq!(ClutterParams::clean().validate(), Ok(()));
        let bad = |edit: fn(&mut ClutterParams)| {
            let mut p = ClutterParams::default();
            edit(&mut p);
            p.validate().unwrap_err().key
        };
        assert_eq!(bad(|p| p.debris_size_min_um = 500.0), "debris_size_min_um");
        assert_eq!(bad(|p| p.debris_per_mm2 = -1.0), "debris_per_mm2");
        assert_eq!(
            bad(|p| p.background_transmittance = 1.5),
            "background_transmittance"
        );
        assert_eq!(bad(|p| p.contrast = f64::NAN), "contrast");
    }

    #[test]
    #[ignore = "writes /tmp/clutter_preview.ppm for viewing"]
    fn preview() {
        let large = |p: &ClutterParams| generate_clutter(p, 1280, 1024, 3.5, &mut SimRng::new(1, 0));
        super::super::tissue::tests::write_ppm("/tmp/clutter_preview.ppm", &large(&ClutterParams::default()));
        super::super::tissue::tests::write_ppm(
            "/tmp/clutter_clean_preview.ppm",
            &large(&ClutterParams::clean()),
        );
    }
}
