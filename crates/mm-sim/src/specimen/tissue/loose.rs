//! Loose connective tissue: sparse cells among pale wavy fibres with wide clear spaces,
//! lumina (round or oval empty spaces) lined by flat cells, and red blood cells.
//!
//! Lumina are ellipses placed by dart throwing until they take `lumen_fraction` of the field.
//! Flat lining cells follow each rim in its elliptical chart ([`Chart::Rim`]). Oval cells are
//! scattered between them with a wide gap. Red blood cells are small anucleate discs of bright
//! eosin with a paler centre (biconcave), clustered inside the lumina, a few outside; they may
//! overlap one another but never a cell, and carry no label ([`Matter::RedCell`]).
//!
//! [`Matter::RedCell`]: crate::specimen::Matter::RedCell

use super::bodies::{paint_bodies, Body, BodyLook, Chart, FlowCoords, NucleusPlace, Paints, Placer};
use super::stain::{Canvas, Staining};
use super::tear::Tears;
use super::TissueParams;
use crate::rng::SimRng;
use crate::specimen::noise::{smoothstep, TILE_SIZE};

/// Lumina keep at least this much tissue between them.
const LUMEN_SPACING_UM: f64 = 12.0;
/// Lumina are up to this elongated.
const LUMEN_ASPECT_MAX: f64 = 1.5;
/// Lining cells: arc length and thickness along the rim, and the gap between neighbours.
const LINING_LENGTH_UM: (f64, f64) = (12.0, 28.0);
const LINING_THICKNESS_UM: (f64, f64) = (2.5, 4.0);
const LINING_GAP_UM: (f64, f64) = (1.0, 5.0);
/// Lining cells are blunt, flattened ovals.
const LINING_PROFILE: f64 = 0.6;
/// Scattered cells: elongation, width profile and the clear space kept around each.
const CELL_ASPECT: (f64, f64) = (1.2, 2.5);
const CELL_PROFILE: (f64, f64) = (0.5, 0.8);
const CELL_GAP_UM: f64 = 4.0;
/// Red cells: sd of the diameter, largest elongation, the share placed outside lumina, the
/// closest two may come (fraction of the diameter), the dip of the pale centre.
const RED_CELL_DIAMETER_SD_UM: f64 = 0.4;
const RED_CELL_ASPECT_MAX: f64 = 1.15;
const RED_CELL_SCATTERED_SHARE: f64 = 0.08;
const RED_CELL_MIN_SEPARATION: f64 = 0.75;
const RED_CELL_PALLOR: f64 = 0.45;
/// A red cell's haemoglobin density relative to its eosin.
const RED_CELL_HAEMOGLOBIN_SHARE: f64 = 0.5;
/// Fibres: the faint ground substance between strands, and the strands' sharpness (the
/// width of the ridge of the noise's zero crossings, in standard deviations).
const GROUND_SHARE: f64 = 0.06;
const STRAND_SHARPNESS: f64 = 0.12;
/// Fibres run in this many random directions, each family this much longer than its spacing.
const FIBRE_FAMILIES: usize = 3;
const FIBRE_STRETCH: f64 = 5.0;
/// Haematoxylin of the fibres.
const MATRIX_HAEMATOXYLIN_OD: f64 = 0.01;
/// Dart throwing gives up after this many tries per item the target holds.
const TRIES_PER_ITEM: f64 = 40.0;

/// An elliptical lumen, px.
struct Lumen {
    cx: f64,
    cy: f64,
    cos: f64,
    sin: f64,
    semi_major: f64,
    semi_minor: f64,
}

impl Lumen {
    /// The normalised elliptical radius of `(x, y)`: below 1 inside.
    fn rho(&self, x: f64, y: f64) -> f64 {
        let (dx, dy) = (x - self.cx, y - self.cy);
        ((dx * self.cos + dy * self.sin) / self.semi_major)
            .hypot((dy * self.cos - dx * self.sin) / self.semi_minor)
    }

    fn mean_radius(&self) -> f64 {
        (self.semi_major * self.semi_minor).sqrt()
    }

    /// The image point at elliptic angle `angle` and normalised radius `rho`.
    fn point(&self, angle: f64, rho: f64) -> (f64, f64) {
        let (ex, ey) = (
            rho * self.semi_major * angle.cos(),
            rho * self.semi_minor * angle.sin(),
        );
        (
            self.cx + ex * self.cos - ey * self.sin,
            self.cy + ex * self.sin + ey * self.cos,
        )
    }
}

/// A red blood cell, px.
struct RedCell {
    cx: f64,
    cy: f64,
    cos: f64,
    sin: f64,
    semi_major: f64,
    semi_minor: f64,
    eosin_od: f64,
}

/// Paints a loose-tissue section of `width × height` at `um_per_px`; `staining` gives the
/// textures and unevenness, `tears` the torn parts. Returns the canvas and the number of cell
/// ids.
pub(super) fn paint(
    p: &TissueParams,
    width: usize,
    height: usize,
    um_per_px: f64,
    staining: &Staining,
    tears: &Tears,
    rng: &mut SimRng,
) -> (Canvas, usize) {
    let n = width * height;
    let (w, h) = (width as f64, height as f64);
    let px = |um: f64| um / um_per_px;
    let flow = FlowCoords::default();
    let mut placer = Placer::new(width, height);
    let mut looks = Vec::new();
    let cleft_px = px(p.gap_width_um);

    // Lumina, kept free of cells.
    let lumina = place_lumina(p, width, height, um_per_px, rng);
    let mut in_lumen = vec![false; n];
    for lumen in &lumina {
        let reach = lumen.semi_major + 1.0;
        for y in (lumen.cy - reach).max(0.0) as usize..=((lumen.cy + reach).min(h - 1.0).max(0.0) as usize) {
            for x in
                (lumen.cx - reach).max(0.0) as usize..=((lumen.cx + reach).min(w - 1.0).max(0.0) as usize)
            {
                if lumen.rho(x as f64, y as f64) < 1.0 {
                    in_lumen[y * width + x] = true;
                }
            }
        }
    }
    placer.reserved.clone_from(&in_lumen);

    // Flat cells lining each lumen, one after another around the rim.
    for lumen in &lumina {
        let mean_radius = lumen.mean_radius();
        let circumference = std::f64::consts::TAU * mean_radius;
        let mut arc = rng.range(0.0, circumference);
        let end = arc + circumference;
        loop {
            let length = px(rng.range(LINING_LENGTH_UM.0, LINING_LENGTH_UM.1)).min(0.3 * circumference);
            let thickness = px(rng.range(LINING_THICKNESS_UM.0, LINING_THICKNESS_UM.1));
            let gap = px(rng.range(LINING_GAP_UM.0, LINING_GAP_UM.1));
            if arc + length + gap > end {
                break;
            }
            let angle0 = (arc + 0.5 * length) / mean_radius;
            let (half_length, half_width) = (0.5 * length, 0.5 * thickness);
            let mut bounds = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
            for k in 0..=8 {
                let a = angle0 + (f64::from(k) / 8.0 - 0.5) * length / mean_radius;
                let (x, y) = lumen.point(a, 1.0 + thickness / mean_radius);
                bounds = (bounds.0.min(x), bounds.1.min(y), bounds.2.max(x), bounds.3.max(y));
            }
            let margin = thickness + 0.1 * length + 2.0;
            let body = Body {
                chart: Chart::Rim {
                    cx: lumen.cx,
                    cy: lumen.cy,
                    cos: lumen.cos,
                    sin: lumen.sin,
                    semi_major: lumen.semi_major,
                    semi_minor: lumen.semi_minor,
                    angle0,
                },
                v0: half_width,
                half_length,
                half_width,
                profile: LINING_PROFILE,
                bounds: (
                    bounds.0 - margin,
                    bounds.1 - margin,
                    bounds.2 + margin,
                    bounds.3 + margin,
                ),
                centre: lumen.point(angle0, 1.0 + half_width / mean_radius),
            };
            // The flat nucleus bulges the thin cell: nearly its whole thickness.
            let place = NucleusPlace {
                u: rng.range(-0.2, 0.2) * half_length,
                v: half_width,
                semi_along: (2.5 * half_width).min(0.45 * half_length),
                semi_across: 0.75 * half_width,
            };
            if placer.place(body, px(0.5), &flow) {
                looks.push(BodyLook::random(p, place, 0.0, um_per_px, rng));
            }
            arc += length + gap;
        }
    }

    // Sparse oval cells between the lumina, each with wide clear space around it.
    let (d_min, d_max) = (px(p.cell_diameter_min_um), px(p.cell_diameter_max_um));
    let lumen_px = in_lumen.iter().filter(|&&l| l).count();
    let target_px = placer.area_px as f64 + p.loose_cell_fraction * (n - lumen_px) as f64;
    let mean_area = std::f64::consts::PI * (0.25 * (d_min + d_max)).powi(2);
    let tries = (TRIES_PER_ITEM * target_px / mean_area).ceil() as usize + 100;
    let gap_px = cleft_px + px(CELL_GAP_UM);
    for _ in 0..tries {
        if placer.area_px as f64 >= target_px {
            break;
        }
        let diameter = rng
            .gaussian(0.5 * (d_min + d_max), 0.25 * (d_max - d_min))
            .clamp(d_min, d_max);
        let aspect = rng.range(CELL_ASPECT.0, CELL_ASPECT.1);
        let profile = rng.range(CELL_PROFILE.0, CELL_PROFILE.1);
        let area = std::f64::consts::PI * 0.25 * diameter * diameter;
        let half_width = Body::half_width_for(area, aspect, profile);
        let half_length = aspect * half_width;
        let centre = (
            rng.range(-half_length, w + half_length),
            rng.range(-half_length, h + half_length),
        );
        let angle = rng.range(0.0, std::f64::consts::PI);
        let body = Body::straight(centre, angle, half_length, half_width, profile);
        let fraction = rng.range(p.nucleus_fraction_min, p.nucleus_fraction_max);
        let nucleus_aspect = rng.range(1.0, p.nucleus_aspect_max).sqrt();
        let radius = 0.5 * fraction * diameter;
        let place = NucleusPlace {
            u: rng.range(-0.2, 0.2) * half_length,
            v: 0.0,
            semi_along: (radius * nucleus_aspect).min(0.8 * half_length),
            semi_across: (radius / nucleus_aspect).min(0.7 * half_width),
        };
        if placer.place(body, gap_px, &flow) {
            looks.push(BodyLook::random(p, place, cleft_px, um_per_px, rng));
        }
    }

    let red_cells = place_red_cells(p, &lumina, &placer, width, height, um_per_px, rng);

    let owner: Vec<u32> = placer.owner.iter().map(|&o| o.wrapping_sub(1)).collect();
    let section = tears.section(width, height, staining.mottle(), &owner, placer.bodies.len());
    let stain = staining.unevenness(width, height);
    let mottle = staining.mottle();

    // Pale wavy fibre strands over a faint ground: in each of a few directions, the zero
    // crossings of the blotchy texture stretched along it.
    let families: Vec<(f64, f64, i64)> = (0..FIBRE_FAMILIES)
        .map(|_| {
            let a = rng.range(0.0, std::f64::consts::PI);
            (a.cos(), a.sin(), rng.below(TILE_SIZE as u64) as i64)
        })
        .collect();
    let mut canvas = Canvas::new(n);
    for idx in 0..n {
        if section.present[idx] == 0.0 || in_lumen[idx] {
            continue;
        }
        let (x, y) = ((idx % width) as f64, (idx / width) as f64);
        let strands = families
            .iter()
            .map(|&(c, s, offset)| {
                let (u, v) = (x * c + y * s, y * c - x * s);
                let t = mottle.sample(u / FIBRE_STRETCH + offset as f64, v + 3.0 * offset as f64);
                (-(t / STRAND_SHARPNESS).powi(2)).exp()
            })
            .fold(0.0, f64::max);
        let density = GROUND_SHARE + (1.0 - GROUND_SHARE) * strands;
        let s = f64::from(stain[idx]);
        canvas.eosin[idx] = (s * p.matrix_eosin_od * density) as f32;
        canvas.haematoxylin[idx] = (s * MATRIX_HAEMATOXYLIN_OD * density) as f32;
        canvas.tissue[idx] = density as f32;
    }
    paint_red_cells(&red_cells, &section.present, &stain, width, height, &mut canvas);
    let paints = Paints {
        fine: staining.fine(),
        mottle,
        chromatin: staining.chromatin(),
        stain: &stain,
        present: &section.present,
        flow: &flow,
        membrane_px: px(p.membrane_width_um),
    };
    paint_bodies(p, &placer, &looks, &section.lost, &paints, &mut canvas);
    (canvas, placer.bodies.len())
}

/// Lumina by dart throwing over the view (and a margin) until they take `lumen_fraction`.
fn place_lumina(
    p: &TissueParams,
    width: usize,
    height: usize,
    um_per_px: f64,
    rng: &mut SimRng,
) -> Vec<Lumen> {
    let px = |um: f64| um / um_per_px;
    let (w, h) = (width as f64, height as f64);
    let target = p.lumen_fraction * w * h;
    let (d_min, d_max) = (px(p.lumen_diameter_min_um), px(p.lumen_diameter_max_um));
    let mean_area = std::f64::consts::PI * (0.25 * (d_min + d_max)).powi(2);
    let tries = (TRIES_PER_ITEM * target / mean_area).ceil() as usize;
    let mut lumina: Vec<Lumen> = Vec::new();
    let mut area = 0.0;
    for _ in 0..tries {
        if area >= target {
            break;
        }
        let radius = 0.5 * rng.range(d_min, d_max);
        let aspect = rng.range(1.0, LUMEN_ASPECT_MAX).sqrt();
        let angle = rng.range(0.0, std::f64::consts::PI);
        let (cx, cy) = (
            rng.range(-0.5 * radius, w + 0.5 * radius),
            rng.range(-0.5 * radius, h + 0.5 * radius),
        );
        let lumen = Lumen {
            cx,
            cy,
            cos: angle.cos(),
            sin: angle.sin(),
            semi_major: radius * aspect,
            semi_minor: radius / aspect,
        };
        let clear = lumina
            .iter()
            .all(|o| (o.cx - cx).hypot(o.cy - cy) >= o.semi_major + lumen.semi_major + px(LUMEN_SPACING_UM));
        if clear {
            // The part in view counts towards the target (sampled on a coarse grid).
            let step = (0.1 * radius).max(1.0);
            let (mut inside, mut total) = (0usize, 0usize);
            let mut y = cy - lumen.semi_major;
            while y <= cy + lumen.semi_major {
                let mut x = cx - lumen.semi_major;
                while x <= cx + lumen.semi_major {
                    if lumen.rho(x, y) < 1.0 {
                        total += 1;
                        inside += usize::from((0.0..w).contains(&x) && (0.0..h).contains(&y));
                    }
                    x += step;
                }
                y += step;
            }
            area += std::f64::consts::PI * lumen.semi_major * lumen.semi_minor * inside as f64
                / total.max(1) as f64;
            lumina.push(lumen);
        }
    }
    lumina
}

/// Red cells: clustered in each lumen to cover `red_cell_fill` of it, clear of its lining;
/// a few scattered in the tissue where no cell is near.
fn place_red_cells(
    p: &TissueParams,
    lumina: &[Lumen],
    placer: &Placer,
    width: usize,
    height: usize,
    um_per_px: f64,
    rng: &mut SimRng,
) -> Vec<RedCell> {
    let px = |um: f64| um / um_per_px;
    let mut cells: Vec<RedCell> = Vec::new();
    let draw = |rng: &mut SimRng, cx: f64, cy: f64| {
        let diameter = px(rng
            .gaussian(p.red_cell_diameter_um, RED_CELL_DIAMETER_SD_UM)
            .max(0.6 * p.red_cell_diameter_um));
        let aspect = rng.range(1.0, RED_CELL_ASPECT_MAX).sqrt();
        let angle = rng.range(0.0, std::f64::consts::PI);
        RedCell {
            cx,
            cy,
            cos: angle.cos(),
            sin: angle.sin(),
            semi_major: 0.5 * diameter * aspect,
            semi_minor: 0.5 * diameter / aspect,
            eosin_od: p.red_cell_eosin_od * (0.1 * rng.normal()).exp(),
        }
    };
    let separated = |cells: &[RedCell], c: &RedCell| {
        cells.iter().all(|o| {
            (o.cx - c.cx).hypot(o.cy - c.cy)
                >= RED_CELL_MIN_SEPARATION * (o.semi_major + o.semi_minor).max(c.semi_major + c.semi_minor)
        })
    };
    let radius = 0.5 * px(p.red_cell_diameter_um);
    let mut in_lumina = 0usize;
    for lumen in lumina {
        let mean_radius = lumen.mean_radius();
        let count = (p.red_cell_fill * (mean_radius / radius).powi(2)).round() as usize;
        if count == 0 {
            continue;
        }
        let clusters: Vec<(f64, f64)> = (0..1 + rng.below(2))
            .map(|_| lumen.point(rng.range(0.0, std::f64::consts::TAU), 0.5 * rng.uniform().sqrt()))
            .collect();
        let mut placed = 0;
        for _ in 0..(TRIES_PER_ITEM as usize) * count {
            if placed == count {
                break;
            }
            let (kx, ky) = clusters[rng.below(clusters.len() as u64) as usize];
            let spread = 0.35 * mean_radius;
            let (x, y) = (rng.gaussian(kx, spread), rng.gaussian(ky, spread));
            let cell = draw(rng, x, y);
            // Inside the lumen, clear of the lining.
            let fits = lumen.rho(x, y) <= 1.0 - 1.3 * cell.semi_major / lumen.semi_minor;
            if fits && separated(&cells, &cell) {
                cells.push(cell);
                placed += 1;
            }
        }
        in_lumina += placed;
    }
    let scattered = (RED_CELL_SCATTERED_SHARE * in_lumina as f64).round() as usize;
    let (w, h) = (width as f64, height as f64);
    let mut placed = 0;
    for _ in 0..(TRIES_PER_ITEM as usize) * scattered {
        if placed == scattered {
            break;
        }
        let (x, y) = (rng.range(0.0, w), rng.range(0.0, h));
        let cell = draw(rng, x, y);
        let outside = lumina
            .iter()
            .all(|l| l.rho(cell.cx, cell.cy) > 1.0 + 2.0 * cell.semi_major / l.semi_minor);
        if outside && separated(&cells, &cell) && placer.disc_is_free(cell.cx, cell.cy, cell.semi_major + 1.5)
        {
            cells.push(cell);
            placed += 1;
        }
    }
    cells
}

/// Adds the red cells' eosin (overlapping cells add up) and coverage to `canvas`.
fn paint_red_cells(
    cells: &[RedCell],
    present: &[f32],
    stain: &[f32],
    width: usize,
    height: usize,
    canvas: &mut Canvas,
) {
    for c in cells {
        let reach = c.semi_major + 1.0;
        let (x0, x1) = (
            (c.cx - reach).floor().max(0.0),
            (c.cx + reach).ceil().min(width as f64 - 1.0),
        );
        let (y0, y1) = (
            (c.cy - reach).floor().max(0.0),
            (c.cy + reach).ceil().min(height as f64 - 1.0),
        );
        if x1 < x0 || y1 < y0 {
            continue;
        }
        for y in y0 as usize..=y1 as usize {
            for x in x0 as usize..=x1 as usize {
                let idx = y * width + x;
                if present[idx] == 0.0 {
                    continue;
                }
                let (dx, dy) = (x as f64 - c.cx, y as f64 - c.cy);
                let rho = ((dx * c.cos + dy * c.sin) / c.semi_major)
                    .hypot((dy * c.cos - dx * c.sin) / c.semi_minor);
                let alpha = ((1.0 - rho) * c.semi_minor + 0.5).clamp(0.0, 1.0);
                if alpha <= 0.0 {
                    continue;
                }
                // Biconcave: thinner, so paler, in the centre.
                let thickness = 1.0 - RED_CELL_PALLOR * (1.0 - smoothstep(0.2, 0.85, rho));
                let s = f64::from(stain[idx]);
                canvas.eosin[idx] += (s * c.eosin_od * thickness * alpha) as f32;
                canvas.haemoglobin[idx] +=
                    (RED_CELL_HAEMOGLOBIN_SHARE * c.eosin_od * thickness * alpha) as f32;
                canvas.tissue[idx] = canvas.tissue[idx].max((0.5 * alpha) as f32);
                canvas.red_cell[idx] = canvas.red_cell[idx].max(alpha as f32);
            }
        }
    }
}
