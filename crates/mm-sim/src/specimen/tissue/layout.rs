//! The layout of the section's cells: seeds placed by dart throwing with per-cell target radii,
//! relaxed by capacity-constrained Lloyd iterations into a power diagram (weighted Voronoi), and
//! the per-pixel partition of the image into cells, its borders warped by smooth noise.
//!
//! The partition keeps each pixel's distances to its two nearest borders; staining turns them
//! into membranes with rounded corners.

use super::TissueParams;
use crate::rng::SimRng;
use crate::specimen::noise::{CoarseField, Fbm};

/// Target radii are drawn this fraction of the diameter range inside it, so that the few per cent
/// area-matching error keeps cells within the requested range.
const RANGE_INSET: f64 = 0.06;
/// Dart throwing accepts a seed when every neighbour is at least this fraction of the sum of
/// the two target radii away (1 = disks just touch).
const PACKING: f64 = 0.85;
const PLACEMENT_TRIES: usize = 40;
/// Fraction of the way a Lloyd step moves a seed to its cell's centroid; below 1 keeps some of
/// the irregularity of real tissue.
const LLOYD_RELAX: f64 = 0.7;
/// Gain of the power-weight update; raising a weight by `Δ` grows a cell by about `πΔ/2`.
const AREA_GAIN: f64 = 0.8;
/// Coarse raster step of the layout, as a fraction of the smallest cell radius.
const LAYOUT_STEP_FRACTION: f64 = 0.2;
/// Wavelength of the border warp.
const WARP_WAVELENGTH_UM: f64 = 9.0;

/// A seed of the power diagram: cell `i` owns the points minimising `|x - s_i|² - weight_i`.
#[derive(Clone, Copy, Debug)]
struct Seed {
    x: f64,
    y: f64,
    weight: f64,
    target_area_px: f64,
}

/// Seeds bucketed on a square grid for neighbour queries.
struct SeedGrid {
    x0: f64,
    y0: f64,
    bucket_px: f64,
    nx: usize,
    ny: usize,
    buckets: Vec<Vec<u32>>,
}

impl SeedGrid {
    fn new(x0: f64, y0: f64, width_px: f64, height_px: f64, bucket_px: f64) -> Self {
        let nx = (width_px / bucket_px).ceil().max(1.0) as usize;
        let ny = (height_px / bucket_px).ceil().max(1.0) as usize;
        Self {
            x0,
            y0,
            bucket_px,
            nx,
            ny,
            buckets: vec![Vec::new(); nx * ny],
        }
    }

    fn bucket_of(&self, x: f64, y: f64) -> (usize, usize) {
        let bx = ((x - self.x0) / self.bucket_px)
            .floor()
            .clamp(0.0, (self.nx - 1) as f64);
        let by = ((y - self.y0) / self.bucket_px)
            .floor()
            .clamp(0.0, (self.ny - 1) as f64);
        (bx as usize, by as usize)
    }

    fn insert(&mut self, index: u32, x: f64, y: f64) {
        let (bx, by) = self.bucket_of(x, y);
        self.buckets[by * self.nx + bx].push(index);
    }

    /// Calls `f` with every seed in the 3×3 buckets around `(x, y)`.
    fn for_each_near(&self, x: f64, y: f64, mut f: impl FnMut(u32)) {
        let (bx, by) = self.bucket_of(x, y);
        for ny in by.saturating_sub(1)..=(by + 1).min(self.ny - 1) {
            for nx in bx.saturating_sub(1)..=(bx + 1).min(self.nx - 1) {
                self.buckets[ny * self.nx + nx].iter().for_each(|&i| f(i));
            }
        }
    }

    /// The seed with the least power distance to `(x, y)` among the nearby ones.
    fn owner(&self, seeds: &[Seed], x: f64, y: f64) -> Option<u32> {
        let mut best = (f64::INFINITY, None);
        self.for_each_near(x, y, |i| {
            let s = &seeds[i as usize];
            let power = (x - s.x).powi(2) + (y - s.y).powi(2) - s.weight;
            if power < best.0 {
                best = (power, Some(i));
            }
        });
        best.1
    }
}

/// A cell's extent from the layout raster: centroid, area and pixel bounding box (inclusive,
/// clipped to the image; empty when `x_max < x_min`).
#[derive(Clone, Copy, Debug)]
pub(super) struct CellExtent {
    pub(super) centroid: (f64, f64),
    pub(super) area_px: f64,
    pub(super) x_min: usize,
    pub(super) x_max: usize,
    pub(super) y_min: usize,
    pub(super) y_max: usize,
}

/// The power-diagram layout of the cells over the image plus a margin.
pub(super) struct Layout {
    seeds: Vec<Seed>,
    /// One per seed, in seed order.
    pub(super) extents: Vec<CellExtent>,
    grid: SeedGrid,
}

impl Layout {
    /// Places and relaxes seeds; `pad_px` widens each bounding box (warp, membrane, gap).
    pub(super) fn new(
        p: &TissueParams,
        width: usize,
        height: usize,
        um_per_px: f64,
        pad_px: f64,
        rng: &mut SimRng,
    ) -> Self {
        let r_min = 0.5 * p.cell_diameter_min_um / um_per_px;
        let r_max = 0.5 * p.cell_diameter_max_um / um_per_px;
        let margin = 2.0 * r_max + pad_px;
        let (x0, y0) = (-margin, -margin);
        let (dw, dh) = (width as f64 + 2.0 * margin, height as f64 + 2.0 * margin);

        // Target radii from a normal around the middle of the range, clamped to it, drawn until
        // they tile the domain, then scaled (by slightly less than 1) to tile it exactly.
        let inset = RANGE_INSET * (r_max - r_min);
        let (lo, hi) = (r_min + inset, r_max - inset);
        let mut radii = Vec::new();
        let mut total_area = 0.0;
        while total_area < dw * dh {
            let r = rng.gaussian(0.5 * (lo + hi), 0.25 * (hi - lo)).clamp(lo, hi);
            total_area += std::f64::consts::PI * r * r;
            radii.push(r);
        }
        let scale = (dw * dh / total_area).sqrt();
        // Largest first packs best.
        radii.sort_by(|a, b| b.total_cmp(a));

        let bucket = 2.0 * r_max.max(1.0);
        let mut grid = SeedGrid::new(x0, y0, dw, dh, bucket);
        let mut seeds: Vec<Seed> = Vec::with_capacity(radii.len());
        for r in radii {
            let r = r * scale;
            let mut best = (f64::NEG_INFINITY, 0.0, 0.0);
            for _ in 0..PLACEMENT_TRIES {
                let (x, y) = (rng.range(x0, x0 + dw), rng.range(y0, y0 + dh));
                let mut clearance = f64::INFINITY;
                grid.for_each_near(x, y, |j| {
                    let s = &seeds[j as usize];
                    let gap = ((x - s.x).powi(2) + (y - s.y).powi(2)).sqrt() / (r + s.weight.sqrt());
                    clearance = clearance.min(gap);
                });
                if clearance > best.0 {
                    best = (clearance, x, y);
                }
                if clearance >= PACKING {
                    break;
                }
            }
            grid.insert(seeds.len() as u32, best.1, best.2);
            let target_area_px = std::f64::consts::PI * r * r;
            seeds.push(Seed {
                x: best.1,
                y: best.2,
                weight: r * r,
                target_area_px,
            });
        }

        let step = (LAYOUT_STEP_FRACTION * r_min).max(1.0);
        let raster = Raster {
            x0,
            y0,
            nx: (dw / step).ceil() as usize,
            ny: (dh / step).ceil() as usize,
            step,
        };
        for _ in 0..p.lloyd_iterations {
            let stats = raster.cell_stats(&grid, &seeds);
            for (seed, st) in seeds.iter_mut().zip(&stats) {
                if st.area > 0.0 {
                    seed.x += LLOYD_RELAX * (st.sum_x / st.area - seed.x);
                    seed.y += LLOYD_RELAX * (st.sum_y / st.area - seed.y);
                }
                seed.weight += AREA_GAIN * 2.0 * (seed.target_area_px - st.area) / std::f64::consts::PI;
            }
            grid = SeedGrid::new(x0, y0, dw, dh, bucket);
            for (i, s) in seeds.iter().enumerate() {
                grid.insert(i as u32, s.x, s.y);
            }
        }

        let stats = raster.cell_stats(&grid, &seeds);
        let clip = |v: f64, n: usize| v.clamp(0.0, n as f64 - 1.0) as usize;
        let extents = stats
            .iter()
            .map(|st| {
                let area = st.area.max(f64::MIN_POSITIVE);
                let pad = step + pad_px;
                let (ax, bx) = (st.x_min - pad, st.x_max + pad);
                let (ay, by) = (st.y_min - pad, st.y_max + pad);
                let visible =
                    st.area > 0.0 && bx >= 0.0 && by >= 0.0 && ax < width as f64 && ay < height as f64;
                CellExtent {
                    centroid: (st.sum_x / area, st.sum_y / area),
                    area_px: st.area,
                    x_min: if visible { clip(ax, width) } else { 1 },
                    x_max: if visible { clip(bx, width) } else { 0 },
                    y_min: clip(ay, height),
                    y_max: clip(by, height),
                }
            })
            .collect();
        Self { seeds, extents, grid }
    }

    /// Number of cells (seeds), in view or not.
    pub(super) fn cell_count(&self) -> usize {
        self.seeds.len()
    }

    /// The partition of a `width × height` image at `um_per_px`, its borders made wavy by a
    /// smooth domain warp of amplitude `warp_px`; the warp noise does not repeat over `extent_px`.
    pub(super) fn warped_partition(
        &self,
        width: usize,
        height: usize,
        um_per_px: f64,
        warp_px: f64,
        extent_px: f64,
        rng: &mut SimRng,
    ) -> Partition {
        let px = |um: f64| um / um_per_px;
        let (w, h) = (width as f64, height as f64);
        let warp_step = (0.25 * px(WARP_WAVELENGTH_UM)).max(1.0);
        let warp_noise = (
            Fbm::new(rng, extent_px, px(WARP_WAVELENGTH_UM), 2),
            Fbm::new(rng, extent_px, px(WARP_WAVELENGTH_UM), 2),
        );
        let warp = (
            CoarseField::new(w, h, warp_step, |x, y| warp_noise.0.sample(x, y)),
            CoarseField::new(w, h, warp_step, |x, y| warp_noise.1.sample(x, y)),
        );
        partition(self, width, height, &warp, warp_px)
    }
}

/// Area, first moments and extent of one cell on the layout raster.
#[derive(Clone, Copy)]
struct CellStats {
    area: f64,
    sum_x: f64,
    sum_y: f64,
    x_min: f64,
    x_max: f64,
    y_min: f64,
    y_max: f64,
}

/// The coarse sampling grid of the layout.
struct Raster {
    x0: f64,
    y0: f64,
    nx: usize,
    ny: usize,
    step: f64,
}

impl Raster {
    fn cell_stats(&self, grid: &SeedGrid, seeds: &[Seed]) -> Vec<CellStats> {
        let empty = CellStats {
            area: 0.0,
            sum_x: 0.0,
            sum_y: 0.0,
            x_min: f64::INFINITY,
            x_max: f64::NEG_INFINITY,
            y_min: f64::INFINITY,
            y_max: f64::NEG_INFINITY,
        };
        let mut stats = vec![empty; seeds.len()];
        let cell_area = self.step * self.step;
        for gy in 0..self.ny {
            let y = self.y0 + (gy as f64 + 0.5) * self.step;
            for gx in 0..self.nx {
                let x = self.x0 + (gx as f64 + 0.5) * self.step;
                if let Some(i) = grid.owner(seeds, x, y) {
                    let st = &mut stats[i as usize];
                    st.area += cell_area;
                    st.sum_x += cell_area * x;
                    st.sum_y += cell_area * y;
                    st.x_min = st.x_min.min(x);
                    st.x_max = st.x_max.max(x);
                    st.y_min = st.y_min.min(y);
                    st.y_max = st.y_max.max(y);
                }
            }
        }
        stats
    }
}

/// Per-pixel power-diagram partition: owner and distances to the two nearest borders.
pub(super) struct Partition {
    /// The cell owning each pixel, or [`NO_CELL`].
    pub(super) owner: Vec<u32>,
    /// Distance to the nearest border (in warped coordinates), px; infinite if none nearby.
    pub(super) d1: Vec<f32>,
    /// Distance to the second-nearest border, px.
    pub(super) d2: Vec<f32>,
    /// The neighbours across those borders.
    pub(super) j1: Vec<u32>,
    pub(super) j2: Vec<u32>,
}

/// No cell: an unowned pixel, or no neighbour across a border.
pub(super) const NO_CELL: u32 = u32::MAX;

// One index addresses seven parallel per-pixel buffers; zipped iterators would obscure that.
#[allow(clippy::needless_range_loop)]
fn partition(
    layout: &Layout,
    width: usize,
    height: usize,
    warp: &(CoarseField, CoarseField),
    amp_px: f64,
) -> Partition {
    let n = width * height;
    let amp = amp_px as f32;
    let mut qx = warp.0.upsample(width, height);
    let mut qy = warp.1.upsample(width, height);
    for (idx, (wx, wy)) in qx.iter_mut().zip(qy.iter_mut()).enumerate() {
        *wx = (idx % width) as f32 + amp * (2.0 * *wx - 1.0);
        *wy = (idx / width) as f32 + amp * (2.0 * *wy - 1.0);
    }
    let power = |i: u32, idx: usize| {
        let s = &layout.seeds[i as usize];
        let (dx, dy) = (qx[idx] - s.x as f32, qy[idx] - s.y as f32);
        dx * dx + dy * dy - s.weight as f32
    };
    let mut best = vec![f32::INFINITY; n];
    let mut owner = vec![NO_CELL; n];
    for (i, e) in layout.extents.iter().enumerate() {
        for y in e.y_min..=e.y_max {
            for idx in y * width + e.x_min..=y * width + e.x_max {
                let pd = power(i as u32, idx);
                if pd < best[idx] {
                    best[idx] = pd;
                    owner[idx] = i as u32;
                }
            }
        }
    }
    // Pixels that no bounding box covered (rare: a sliver the coarse raster missed).
    for idx in 0..n {
        if owner[idx] == NO_CELL {
            if let Some(i) = layout
                .grid
                .owner(&layout.seeds, f64::from(qx[idx]), f64::from(qy[idx]))
            {
                owner[idx] = i;
                best[idx] = power(i, idx);
            }
        }
    }
    let mut part = Partition {
        owner,
        d1: vec![f32::INFINITY; n],
        d2: vec![f32::INFINITY; n],
        j1: vec![NO_CELL; n],
        j2: vec![NO_CELL; n],
    };
    for (j, e) in layout.extents.iter().enumerate() {
        let sj = &layout.seeds[j];
        // Neighbouring pixels mostly share an owner: cache the seed separation.
        let mut cached = (NO_CELL, 1.0f32);
        for y in e.y_min..=e.y_max {
            for idx in y * width + e.x_min..=y * width + e.x_max {
                let o = part.owner[idx];
                if o == j as u32 || o == NO_CELL {
                    continue;
                }
                if cached.0 != o {
                    let so = &layout.seeds[o as usize];
                    cached = (o, ((sj.x - so.x).hypot(sj.y - so.y) as f32).max(1e-3));
                }
                let sep = cached.1;
                // Distance to the power bisector: (pd_j - pd_o) / (2 |s_j - s_o|).
                let d = (power(j as u32, idx) - best[idx]) / (2.0 * sep);
                if d < part.d1[idx] {
                    part.d2[idx] = part.d1[idx];
                    part.j2[idx] = part.j1[idx];
                    part.d1[idx] = d;
                    part.j1[idx] = j as u32;
                } else if d < part.d2[idx] {
                    part.d2[idx] = d;
                    part.j2[idx] = j as u32;
                }
            }
        }
    }
    part
}

#[cfg(test)]
mod tests {
    use super::super::tests::scene;
    use super::*;

    #[test]
    fn diameters_are_within_the_range() {
        for (seed, um_per_px) in [(1, 0.2), (2, 0.2), (3, 0.5), (4, 0.5)] {
            let (image, _) = scene(seed, um_per_px);
            let inner: Vec<f64> = image
                .cells
                .iter()
                .filter(|c| !c.touches_border)
                .map(|c| c.diameter_um)
                .collect();
            let in_range = inner.iter().filter(|d| (20.0..=50.0).contains(*d)).count();
            assert!(inner.len() >= 15, "{} inner cells", inner.len());
            assert!(
                in_range as f64 >= 0.9 * inner.len() as f64,
                "{in_range} of {} in 20–50 µm",
                inner.len()
            );
        }
    }

    #[test]
    fn cells_touch_their_neighbours() {
        let p = TissueParams::default();
        let (image, _) = scene(1, 0.2);
        let (w, h) = (image.width as i64, image.height as i64);
        let reach = (2.0 * p.membrane_width_um / 0.2).ceil() as i64;
        let label = |x: i64, y: i64| image.labels[(y * w + x) as usize];
        let (mut edge, mut touching) = (0, 0);
        for y in reach..h - reach {
            for x in reach..w - reach {
                let l = label(x, y);
                if l == 0
                    || [(1, 0), (-1, 0), (0, 1), (0, -1)]
                        .iter()
                        .all(|(dx, dy)| label(x + dx, y + dy) == l)
                {
                    continue;
                }
                edge += 1;
                let near = (-reach..=reach)
                    .any(|dy| (-reach..=reach).any(|dx| ![0, l].contains(&label(x + dx, y + dy))));
                touching += usize::from(near);
            }
        }
        assert!(
            touching as f64 > 0.6 * edge as f64,
            "{touching} of {edge} border pixels touch another cell"
        );
    }
}
