//! Distance fields on a local sampling grid around one cell.
//!
//! The grid covers a window of the image at `k` samples per pixel (`k` = 1, 2 or 4), so fine
//! turning radii are resolved; its points at integer multiples of `k` are pixel centres.

/// Stand-in for "no site": larger than any squared distance on a grid.
pub(crate) const FAR: f64 = mm_core::raster::FAR;

/// A window of the image sampled every `1 / k` px, starting at pixel `(x0, y0)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Grid {
    /// Column of the first grid point, pixels (may lie outside the image).
    pub x0: i64,
    /// Row of the first grid point, pixels.
    pub y0: i64,
    /// Grid points per pixel.
    pub k: usize,
    /// Grid points across.
    pub nx: usize,
    /// Grid points down.
    pub ny: usize,
}

impl Grid {
    /// The grid over pixels `x0..=x1`, `y0..=y1`.
    pub fn covering(x0: i64, y0: i64, x1: i64, y1: i64, k: usize) -> Self {
        Self {
            x0,
            y0,
            k,
            nx: (x1 - x0) as usize * k + 1,
            ny: (y1 - y0) as usize * k + 1,
        }
    }

    /// Number of grid points.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    /// Spacing of grid points, pixels.
    pub fn step_px(&self) -> f64 {
        1.0 / self.k as f64
    }

    /// Grid index of the pixel centre `(x, y)`, or `None` outside the window.
    pub fn index_of_pixel(&self, x: i64, y: i64) -> Option<usize> {
        let (i, j) = ((x - self.x0) * self.k as i64, (y - self.y0) * self.k as i64);
        (i >= 0 && j >= 0 && (i as usize) < self.nx && (j as usize) < self.ny)
            .then(|| j as usize * self.nx + i as usize)
    }

    /// Grid index nearest to the image point `(x, y)`, or `None` outside the window.
    pub fn index_near(&self, x: f64, y: f64) -> Option<usize> {
        let k = self.k as f64;
        let i = ((x - self.x0 as f64) * k).round();
        let j = ((y - self.y0 as f64) * k).round();
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.nx && (j as usize) < self.ny)
            .then(|| j as usize * self.nx + i as usize)
    }

    /// Image position of fractional grid coordinates `(i, j)`.
    pub fn position(&self, i: f64, j: f64) -> (f64, f64) {
        let k = self.k as f64;
        (self.x0 as f64 + i / k, self.y0 as f64 + j / k)
    }
}

/// The distance transform on a [`Grid`] (the transform itself is `mm_core::raster`'s).
#[derive(Debug, Default)]
pub(crate) struct DistanceTransform(mm_core::raster::DistanceTransform);

impl DistanceTransform {
    /// Replaces `field` (0 at sites, [`FAR`] elsewhere; row-major `nx × ny`) by the distance, in
    /// pixels, from every grid point to the nearest site; [`FAR`] when there is none. Columns
    /// outside `site_columns` must hold no site (they are skipped in the first pass).
    pub fn distance_px(&mut self, field: &mut [f64], grid: &Grid, site_columns: std::ops::Range<usize>) {
        self.0.squared(field, grid.nx, grid.ny, site_columns);
        let step = grid.step_px();
        for v in field.iter_mut() {
            *v = v.sqrt() * step;
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn matches_brute_force_on_a_fine_grid() {
        let grid = Grid::covering(-3, 2, 6, 9, 2);
        let sites = [(0i64, 4i64), (3, 7), (5, 2)];
        let mut field = vec![FAR; grid.len()];
        for &(x, y) in &sites {
            field[grid.index_of_pixel(x, y).unwrap()] = 0.0;
        }
        DistanceTransform::default().distance_px(&mut field, &grid, 0..grid.nx);
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let (x, y) = grid.position(i as f64, j as f64);
                let brute = sites
                    .iter()
                    .map(|&(sx, sy)| (x - sx as f64).hypot(y - sy as f64))
                    .fold(f64::INFINITY, f64::min);
                assert!((field[j * grid.nx + i] - brute).abs() < 1e-9, "at {x},{y}");
            }
        }
    }

    #[test]
    fn no_sites_is_far_everywhere() {
        let grid = Grid::covering(0, 0, 3, 3, 1);
        let mut field = vec![FAR; grid.len()];
        DistanceTransform::default().distance_px(&mut field, &grid, 0..grid.nx);
        assert!(field.iter().all(|v| v.is_infinite()));
    }
}
