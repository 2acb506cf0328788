//! Harris corner response (DFTS eq. 1–3) with reusable buffers, the strongest-response search
//! with sub-pixel refinement, and non-maximum suppression for the top N corners.
//!
//! For every pixel the structure tensor
//! `S = Σ_window [Ix², IxIy; IxIy, Iy²]` is summed from 3×3 Sobel gradients over a
//! `block × block` window, and the response is `C = det(S) − k·trace²(S)` (eq. 3), which equals
//! `λ₁λ₂ − k(λ₁ + λ₂)²` of the eigenvalues of `S` (eq. 1) without computing them. `C` is large
//! and positive at corners, negative along edges and near zero in flat regions.
//!
//! The arithmetic follows `cv2.cornerHarris(src, blockSize, ksize = 3, k)`: gradients scaled by
//! `1 / (4 · block · 255)` for 8-bit input (`1 / (4 · block)` for `f32` input), the window sum
//! is an unnormalised box filter anchored at `block / 2`, and every border is
//! `BORDER_REFLECT_101`. The response image is computed in one streaming pass, row by row, so
//! the working set is a few rows, not a few full-size planes.

use mm_core::{ImageView, Point2, Px};

use crate::error::VisionError;
use crate::filters::{reflect_101, Plane};

/// Largest window accepted (bigger windows blur corners away and cost block² per pixel).
pub const MAX_BLOCK_SIZE: u32 = 31;
/// `k` must stay below 1/4: for `k ≥ 0.25` no tensor can give a positive response.
pub const MAX_K: f64 = 0.25;
/// Sobel aperture weight of the 3×3 kernel, `2^(3 − 1)`, part of OpenCV's gradient scale.
const SOBEL_3_WEIGHT: f32 = 4.0;
/// Full scale of 8-bit samples, part of OpenCV's gradient scale for 8-bit input.
const U8_FULL_SCALE: f32 = 255.0;

/// Parameters of the Harris response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HarrisParams {
    /// The sensitivity `k` of eq. 1/3 (typically 0.04–0.06).
    pub k: f64,
    /// Side of the square window the structure tensor is summed over, pixels.
    pub block_size: u32,
}

impl HarrisParams {
    /// OpenCV's usual choice in examples and the DFTS baseline: `k = 0.04`, 2×2 window.
    pub const OPENCV_BASELINE: HarrisParams = HarrisParams {
        k: 0.04,
        block_size: 2,
    };

    /// Validated parameters: `k` finite in `[0, 0.25)`, block size `1..=31`.
    pub fn new(k: f64, block_size: u32) -> Result<Self, VisionError> {
        let params = Self { k, block_size };
        params.validate()?;
        Ok(params)
    }

    /// Checks the ranges (see [`HarrisParams::new`]).
    pub fn validate(&self) -> Result<(), VisionError> {
        if !(self.k.is_finite() && (0.0..MAX_K).contains(&self.k)) {
            return Err(VisionError::InvalidParameter {
                name: "harris k",
                value: self.k,
                reason: "must be a finite number in [0, 0.25)",
            });
        }
        if !(1..=MAX_BLOCK_SIZE).contains(&self.block_size) {
            return Err(VisionError::InvalidParameter {
                name: "harris block_size",
                value: f64::from(self.block_size),
                reason: "must be 1..=31 pixels",
            });
        }
        Ok(())
    }

    /// Where, relative to a response sample, its window is centred: `−0.5` px in x and y for
    /// even block sizes (the window covers offsets `−block/2 ..= block/2 − 1`), 0 for odd ones.
    pub fn window_centre_offset(&self) -> f64 {
        if self.block_size & 1 == 0 {
            -0.5
        } else {
            0.0
        }
    }
}

impl Default for HarrisParams {
    /// `k = 0.04` with a 3×3 window: odd, so responses are centred on their pixel.
    fn default() -> Self {
        Self {
            k: 0.04,
            block_size: 3,
        }
    }
}

/// One product row (`Ix²`, `IxIy`, `Iy²`), summed horizontally over the window, tagged with
/// the source row it came from.
#[derive(Clone, Debug, Default)]
struct ProductRow {
    source_row: Option<usize>,
    xx: Vec<f32>,
    xy: Vec<f32>,
    yy: Vec<f32>,
}

/// The Harris operator with its scratch rows; reuse one per image stream.
#[derive(Clone, Debug)]
pub struct Harris {
    params: HarrisParams,
    /// Cache of horizontally summed product rows, slot = row mod len (block + 2 slots hold every
    /// row one output row needs, borders included).
    products: Vec<ProductRow>,
    /// Vertical Sobel passes of one row (smooth, diff), padded by a column each side, and the
    /// gradient rows.
    input: [Vec<f32>; 2],
    gx: Vec<f32>,
    gy: Vec<f32>,
    /// Product rows (`Ix²`, `IxIy`, `Iy²`) padded for the horizontal window.
    padded: [Vec<f32>; 3],
    /// Window sums of one output row.
    acc: [Vec<f32>; 3],
}

impl Harris {
    /// An operator for validated `params`.
    pub fn new(params: HarrisParams) -> Result<Self, VisionError> {
        params.validate()?;
        let slots = params.block_size as usize + 2;
        Ok(Self {
            params,
            products: vec![ProductRow::default(); slots],
            input: Default::default(),
            gx: Vec::new(),
            gy: Vec::new(),
            padded: Default::default(),
            acc: Default::default(),
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> HarrisParams {
        self.params
    }

    /// Harris response of an 8-bit grey image into `out` (resized), matching
    /// `cv2.cornerHarris(src, block_size, 3, k)` to float rounding (relative difference below
    /// 1e-5 of the largest response in the tests).
    pub fn response_u8_into(
        &mut self,
        src: &ImageView<'_, u8>,
        out: &mut Plane<f32>,
    ) -> Result<(), VisionError> {
        let scale = 1.0 / (SOBEL_3_WEIGHT * self.params.block_size as f32 * U8_FULL_SCALE);
        self.response_generic(src, f32::from, scale, out)
    }

    /// Harris response of an `f32` image (`cv2.cornerHarris` on `CV_32F`: gradients scaled by
    /// `1 / (4 · block)`).
    pub fn response_f32_into(
        &mut self,
        src: &ImageView<'_, f32>,
        out: &mut Plane<f32>,
    ) -> Result<(), VisionError> {
        let scale = 1.0 / (SOBEL_3_WEIGHT * self.params.block_size as f32);
        self.response_generic(src, |v| v, scale, out)
    }

    fn response_generic<T: Copy>(
        &mut self,
        src: &ImageView<'_, T>,
        to_f32: impl Fn(T) -> f32 + Copy,
        scale: f32,
        out: &mut Plane<f32>,
    ) -> Result<(), VisionError> {
        if src.channels() != 1 {
            return Err(VisionError::InvalidParameter {
                name: "harris channels",
                value: f64::from(src.channels()),
                reason: "expected a single-channel image",
            });
        }
        let (w, h) = (src.width() as usize, src.height() as usize);
        out.resize(src.width(), src.height())?;
        let block = self.params.block_size as usize;
        let anchor = block / 2;
        for row in &mut self.products {
            row.source_row = None;
            row.xx.resize(w, 0.0);
            row.xy.resize(w, 0.0);
            row.yy.resize(w, 0.0);
        }
        for r in &mut self.input {
            r.resize(w + 2, 0.0);
        }
        self.gx.resize(w, 0.0);
        self.gy.resize(w, 0.0);
        for p in &mut self.padded {
            p.resize(w + block - 1, 0.0);
        }
        for a in &mut self.acc {
            a.resize(w, 0.0);
        }
        let k = self.params.k as f32;
        let slots = self.products.len();
        for y in 0..h {
            // Make sure every product row of this output row's window is in the cache.
            for j in 0..block {
                let source = reflect_101(y as isize + j as isize - anchor as isize, h);
                if self.products[source % slots].source_row != Some(source) {
                    self.compute_product_row(src, to_f32, scale, source);
                }
            }
            self.sum_window_rows(y, h, out.row_mut(y as u32), k);
        }
        Ok(())
    }

    /// Sums the block's product rows for output row `y` and writes the response into `out`.
    fn sum_window_rows(&mut self, y: usize, h: usize, out: &mut [f32], k: f32) {
        let block = self.params.block_size as usize;
        let anchor = block / 2;
        let slots = self.products.len();
        let row_of = |j: usize| reflect_101(y as isize + j as isize - anchor as isize, h) % slots;
        let response = |o: &mut f32, a: f32, b: f32, c: f32| {
            // Eq. 3: det(S) − k·trace²(S).
            let trace = a + c;
            *o = a * c - b * b - k * trace * trace;
        };
        // The common windows get one fused pass; larger ones accumulate row by row.
        match block {
            1 => {
                let p = &self.products[row_of(0)];
                for (o, ((&a, &b), &c)) in out.iter_mut().zip(p.xx.iter().zip(&p.xy).zip(&p.yy)) {
                    response(o, a, b, c);
                }
            }
            2 => {
                let (p, q) = (&self.products[row_of(0)], &self.products[row_of(1)]);
                let rows =
                    p.xx.iter()
                        .zip(&p.xy)
                        .zip(&p.yy)
                        .zip(q.xx.iter().zip(&q.xy).zip(&q.yy));
                for (o, (((&a0, &b0), &c0), ((&a1, &b1), &c1))) in out.iter_mut().zip(rows) {
                    response(o, a0 + a1, b0 + b1, c0 + c1);
                }
            }
            3 => {
                let (p, q, r) = (
                    &self.products[row_of(0)],
                    &self.products[row_of(1)],
                    &self.products[row_of(2)],
                );
                let rows =
                    p.xx.iter()
                        .zip(&p.xy)
                        .zip(&p.yy)
                        .zip(q.xx.iter().zip(&q.xy).zip(&q.yy))
                        .zip(r.xx.iter().zip(&r.xy).zip(&r.yy));
                for (o, ((((&a0, &b0), &c0), ((&a1, &b1), &c1)), ((&a2, &b2), &c2))) in
                    out.iter_mut().zip(rows)
                {
                    response(o, a0 + a1 + a2, b0 + b1 + b2, c0 + c1 + c2);
                }
            }
            _ => {
                let [acc_xx, acc_xy, acc_yy] = &mut self.acc;
                acc_xx.fill(0.0);
                acc_xy.fill(0.0);
                acc_yy.fill(0.0);
                for j in 0..block {
                    let p = &self.products[row_of(j)];
                    for ((((ax, ay), az), &v), (&u, &t)) in acc_xx
                        .iter_mut()
                        .zip(acc_xy.iter_mut())
                        .zip(acc_yy.iter_mut())
                        .zip(&p.xx)
                        .zip(p.xy.iter().zip(&p.yy))
                    {
                        *ax += v;
                        *ay += u;
                        *az += t;
                    }
                }
                for (o, ((&a, &b), &c)) in out
                    .iter_mut()
                    .zip(acc_xx.iter().zip(acc_xy.iter()).zip(acc_yy.iter()))
                {
                    response(o, a, b, c);
                }
            }
        }
    }

    /// Sobel gradients of source row `r`, their products, summed horizontally over the block,
    /// into the cache slot of `r`.
    fn compute_product_row<T: Copy>(
        &mut self,
        src: &ImageView<'_, T>,
        to_f32: impl Fn(T) -> f32 + Copy,
        scale: f32,
        r: usize,
    ) {
        let (w, h) = (src.width() as usize, src.height() as usize);
        let above = src.row(reflect_101(r as isize - 1, h) as u32);
        let here = src.row(r as u32);
        let below = src.row(reflect_101(r as isize + 1, h) as u32);
        // Separable Sobel, vertical pass first: smooth = a + 2m + b and diff = b − a per
        // column, into rows padded by one column each side (index x + 1 is column x).
        let [smooth, diff] = &mut self.input;
        for (((s, d), (&a, &m)), &b) in smooth[1..w + 1]
            .iter_mut()
            .zip(diff[1..w + 1].iter_mut())
            .zip(above.iter().zip(here))
            .zip(below)
        {
            let (a, m, b) = (to_f32(a), to_f32(m), to_f32(b));
            *s = a + 2.0 * m + b;
            *d = b - a;
        }
        if w == 1 {
            smooth[0] = smooth[1];
            smooth[2] = smooth[1];
            diff[0] = diff[1];
            diff[2] = diff[1];
        } else {
            smooth[0] = smooth[2];
            smooth[w + 1] = smooth[w - 1];
            diff[0] = diff[2];
            diff[w + 1] = diff[w - 1];
        }
        // Horizontal pass: gx = [−1 0 1] on smooth, gy = [1 2 1] on diff.
        for (((gx, gy), (sl, sr)), ((dl, dm), dr)) in self
            .gx
            .iter_mut()
            .zip(self.gy.iter_mut())
            .zip(smooth[..w].iter().zip(&smooth[2..w + 2]))
            .zip(diff[..w].iter().zip(&diff[1..w + 1]).zip(&diff[2..w + 2]))
        {
            *gx = (sr - sl) * scale;
            *gy = (dl + 2.0 * dm + dr) * scale;
        }
        let block = self.params.block_size as usize;
        let anchor = block / 2;
        let [pxx, pxy, pyy] = &mut self.padded;
        for ((((xx, xy), yy), &gx), &gy) in pxx[anchor..anchor + w]
            .iter_mut()
            .zip(pxy[anchor..anchor + w].iter_mut())
            .zip(pyy[anchor..anchor + w].iter_mut())
            .zip(&self.gx)
            .zip(&self.gy)
        {
            *xx = gx * gx;
            *xy = gx * gy;
            *yy = gy * gy;
        }
        // Reflect-101 padding of the product row for the horizontal window.
        for p in (0..anchor).chain(anchor + w..w + block - 1) {
            let src_index = anchor + reflect_101(p as isize - anchor as isize, w);
            pxx[p] = pxx[src_index];
            pxy[p] = pxy[src_index];
            pyy[p] = pyy[src_index];
        }
        let slots = self.products.len();
        let slot = &mut self.products[r % slots];
        slot.source_row = Some(r);
        for (dst, padded) in [
            (&mut slot.xx, &*pxx),
            (&mut slot.xy, &*pxy),
            (&mut slot.yy, &*pyy),
        ] {
            match block {
                1 => dst.copy_from_slice(&padded[..w]),
                2 => {
                    for (d, (&a, &b)) in dst.iter_mut().zip(padded[..w].iter().zip(&padded[1..w + 1])) {
                        *d = a + b;
                    }
                }
                3 => {
                    let shifted = padded[..w].iter().zip(&padded[1..w + 1]).zip(&padded[2..w + 2]);
                    for (d, ((&a, &b), &c)) in dst.iter_mut().zip(shifted) {
                        *d = a + b + c;
                    }
                }
                _ => {
                    dst.copy_from_slice(&padded[..w]);
                    for i in 1..block {
                        for (d, &v) in dst.iter_mut().zip(&padded[i..i + w]) {
                            *d += v;
                        }
                    }
                }
            }
        }
    }
}

/// A corner: its position in the image (sub-pixel) and its Harris response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corner {
    /// Position, image frame (window-centre corrected, see
    /// [`HarrisParams::window_centre_offset`]).
    pub position: Point2<Px>,
    /// Response `C` at the pixel maximum (eq. 3).
    pub response: f32,
}

/// Where to look for corners in a response image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeakSearch {
    /// Pixels this close to the image border are ignored (the response there sees reflected
    /// data, and a tool's shank leaving the image makes a false corner).
    pub border_margin_px: u32,
    /// Only responses above this count (0 keeps corners, drops edges and flat areas).
    pub min_response: f32,
    /// Window-centre correction added to every position (see
    /// [`HarrisParams::window_centre_offset`]).
    pub centre_offset_px: f64,
}

impl PeakSearch {
    /// A search matching `params` with the given border margin, keeping positive responses.
    pub fn for_params(params: &HarrisParams, border_margin_px: u32) -> Self {
        Self {
            border_margin_px,
            min_response: 0.0,
            centre_offset_px: params.window_centre_offset(),
        }
    }
}

fn search_bounds(response: &Plane<f32>, margin: u32) -> Option<(u32, u32, u32, u32)> {
    let (w, h) = (response.width(), response.height());
    let x0 = margin;
    let y0 = margin;
    let x1 = w.checked_sub(margin)?;
    let y1 = h.checked_sub(margin)?;
    (x0 < x1 && y0 < y1).then_some((x0, y0, x1, y1))
}

/// Sub-pixel offset of a peak from three samples along one axis: the vertex of the parabola
/// through them, limited to ±0.5 px (beyond that the neighbour would have been the peak).
fn parabola_offset(left: f32, centre: f32, right: f32) -> f64 {
    let curvature = f64::from(left) - 2.0 * f64::from(centre) + f64::from(right);
    if curvature >= 0.0 || !curvature.is_finite() {
        return 0.0;
    }
    (0.5 * (f64::from(left) - f64::from(right)) / curvature).clamp(-0.5, 0.5)
}

/// Sub-pixel position of the response peak at integer pixel `(x, y)`: separable quadratic fit
/// through the pixel and its 4-neighbours (reflected at the border), plus the window-centre
/// correction.
pub fn refine_peak(response: &Plane<f32>, x: u32, y: u32, centre_offset_px: f64) -> Point2<Px> {
    let (w, h) = (response.width() as usize, response.height() as usize);
    let at = |xx: isize, yy: isize| {
        let xr = reflect_101(xx, w);
        let yr = reflect_101(yy, h);
        response.as_slice()[yr * w + xr]
    };
    let (xi, yi) = (x as isize, y as isize);
    let c = at(xi, yi);
    let dx = parabola_offset(at(xi - 1, yi), c, at(xi + 1, yi));
    let dy = parabola_offset(at(xi, yi - 1), c, at(xi, yi + 1));
    Point2::new(
        f64::from(x) + dx + centre_offset_px,
        f64::from(y) + dy + centre_offset_px,
    )
}

/// The strongest response above `search.min_response` outside the border margin (eq. 3's
/// `max`), refined to sub-pixel; `None` when there is none.
pub fn strongest_corner(response: &Plane<f32>, search: &PeakSearch) -> Option<Corner> {
    let (x0, y0, x1, y1) = search_bounds(response, search.border_margin_px)?;
    let mut best: Option<(u32, u32, f32)> = None;
    for y in y0..y1 {
        let row = &response.row(y)[x0 as usize..x1 as usize];
        // The row's maximum in a branch-free pass first; most rows hold no new best.
        let row_max = row
            .iter()
            .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m });
        if !(row_max > search.min_response && best.is_none_or(|(_, _, b)| row_max > b)) {
            continue;
        }
        // `position` finds the first of equal maxima (row-major), as numpy's argmax does.
        if let Some(i) = row.iter().position(|&v| v == row_max) {
            best = Some((x0 + i as u32, y, row_max));
        }
    }
    best.map(|(x, y, v)| Corner {
        position: refine_peak(response, x, y, search.centre_offset_px),
        response: v,
    })
}

/// Candidates of [`strongest_corners`], kept between calls to avoid allocating.
#[derive(Clone, Debug, Default)]
pub struct CornerScratch {
    candidates: Vec<(u32, u32, f32)>,
}

/// Up to `max_corners` local maxima (3×3) of the response, strongest first, no two closer
/// than `min_distance_px` (greedy suppression, as `cv2.goodFeaturesToTrack`), each refined to
/// sub-pixel, written into `out` (cleared first).
pub fn strongest_corners(
    response: &Plane<f32>,
    search: &PeakSearch,
    max_corners: usize,
    min_distance_px: f64,
    scratch: &mut CornerScratch,
    out: &mut Vec<Corner>,
) -> Result<(), VisionError> {
    if !(min_distance_px.is_finite() && min_distance_px >= 0.0) {
        return Err(VisionError::InvalidParameter {
            name: "min_distance_px",
            value: min_distance_px,
            reason: "must be a finite, non-negative distance",
        });
    }
    out.clear();
    let candidates = &mut scratch.candidates;
    candidates.clear();
    let Some((x0, y0, x1, y1)) = search_bounds(response, search.border_margin_px) else {
        return Ok(());
    };
    let (w, h) = (response.width() as usize, response.height() as usize);
    let data = response.as_slice();
    for y in y0..y1 {
        for x in x0..x1 {
            let v = data[y as usize * w + x as usize];
            if v <= search.min_response {
                continue;
            }
            let mut is_max = true;
            'neighbours: for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    let (xx, yy) = (x as isize + dx, y as isize + dy);
                    if (dx, dy) == (0, 0) || xx < 0 || yy < 0 || xx >= w as isize || yy >= h as isize {
                        continue;
                    }
                    let n = data[yy as usize * w + xx as usize];
                    // Ties: the first in row-major order wins, so a plateau yields one corner.
                    if n > v || (n == v && (dy < 0 || (dy == 0 && dx < 0))) {
                        is_max = false;
                        break 'neighbours;
                    }
                }
            }
            if is_max {
                candidates.push((x, y, v));
            }
        }
    }
    candidates.sort_by(|a, b| b.2.total_cmp(&a.2));
    let min_d2 = min_distance_px * min_distance_px;
    for &(x, y, v) in candidates.iter() {
        if out.len() >= max_corners {
            break;
        }
        let position = refine_peak(response, x, y, search.centre_offset_px);
        let far = out.iter().all(|c: &Corner| {
            let (ddx, ddy) = (c.position.x - position.x, c.position.y - position.y);
            ddx * ddx + ddy * ddy >= min_d2
        });
        if far {
            out.push(Corner {
                position,
                response: v,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(data: &[u8], w: u32, h: u32) -> ImageView<'_, u8> {
        ImageView::from_slice(data, w, h, 1).unwrap()
    }

    /// Straightforward per-pixel Harris (gradients, then window sums with reflection), the
    /// oracle for the streaming implementation.
    fn harris_oracle(data: &[u8], w: usize, h: usize, params: HarrisParams) -> Vec<f32> {
        let px = |x: isize, y: isize| f32::from(data[reflect_101(y, h) * w + reflect_101(x, w)]);
        let b = params.block_size as usize;
        let scale = 1.0 / (4.0 * b as f32 * 255.0);
        let grad = |x: isize, y: isize| {
            let gx = (px(x + 1, y - 1) - px(x - 1, y - 1))
                + 2.0 * (px(x + 1, y) - px(x - 1, y))
                + (px(x + 1, y + 1) - px(x - 1, y + 1));
            let gy = (px(x - 1, y + 1) + 2.0 * px(x, y + 1) + px(x + 1, y + 1))
                - (px(x - 1, y - 1) + 2.0 * px(x, y - 1) + px(x + 1, y - 1));
            (gx * scale, gy * scale)
        };
        let anchor = (b / 2) as isize;
        let mut out = vec![0.0; w * h];
        for y in 0..h as isize {
            for x in 0..w as isize {
                let (mut a, mut bb, mut c) = (0.0f32, 0.0f32, 0.0f32);
                for j in 0..b as isize {
                    for i in 0..b as isize {
                        let xx = reflect_101(x - anchor + i, w) as isize;
                        let yy = reflect_101(y - anchor + j, h) as isize;
                        let (gx, gy) = grad(xx, yy);
                        a += gx * gx;
                        bb += gx * gy;
                        c += gy * gy;
                    }
                }
                out[y as usize * w + x as usize] = a * c - bb * bb - params.k as f32 * (a + c) * (a + c);
            }
        }
        out
    }

    fn square_image(w: usize, h: usize, x0: usize, y0: usize, side: usize) -> Vec<u8> {
        let mut data = vec![20u8; w * h];
        for y in y0..y0 + side {
            for x in x0..x0 + side {
                data[y * w + x] = 220;
            }
        }
        data
    }

    #[test]
    fn parameters_are_validated() {
        assert!(HarrisParams::new(f64::NAN, 3).is_err());
        assert!(HarrisParams::new(-0.01, 3).is_err());
        assert!(HarrisParams::new(0.25, 3).is_err());
        assert!(HarrisParams::new(0.04, 0).is_err());
        assert!(HarrisParams::new(0.04, 32).is_err());
        assert!(matches!(
            Harris::new(HarrisParams {
                k: f64::INFINITY,
                block_size: 3
            }),
            Err(VisionError::InvalidParameter { name: "harris k", .. })
        ));
        assert!(HarrisParams::new(0.04, 2).is_ok());
    }

    #[test]
    fn streaming_response_equals_the_direct_form() {
        let (w, h) = (19, 13);
        let data: Vec<u8> = (0..w * h).map(|i| ((i * 7919) % 251) as u8).collect();
        for block in [1, 2, 3, 4, 5] {
            let params = HarrisParams::new(0.05, block).unwrap();
            let mut harris = Harris::new(params).unwrap();
            let mut out = Plane::default();
            harris
                .response_u8_into(&view(&data, w as u32, h as u32), &mut out)
                .unwrap();
            let oracle = harris_oracle(&data, w, h, params);
            let peak = oracle.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            for (a, b) in out.as_slice().iter().zip(&oracle) {
                assert!((a - b).abs() <= 1e-5 * peak, "block {block}: {a} vs {b}");
            }
        }
    }

    /// `cv2.cornerHarris(img, block, 3, 0.04)` of this 9×7 image (numpy `arange(63) * 37 % 256`,
    /// a 3×3 square of 240 at columns 3..6, rows 2..5), printed by OpenCV 5.1 to 7 digits.
    /// Measured difference: below 1e-6 of the largest response; on 1280×1024 random and
    /// simulator frames below 2e-6 (and the same arg-max).
    #[test]
    fn matches_opencv_corner_harris_on_a_literal_image() {
        let mut data: Vec<u8> = (0..63u32).map(|i| (i * 37 % 256) as u8).collect();
        for y in 2..5 {
            for x in 3..6 {
                data[y * 9 + x] = 240;
            }
        }
        let block2: [f32; 63] = [
            3.743553e-03,
            3.743553e-03,
            4.757275e-03,
            4.205449e-03,
            5.12049e-03,
            1.084584e-03,
            -1.283739e-04,
            6.707399e-04,
            6.890606e-04,
            3.743553e-03,
            3.743553e-03,
            4.757275e-03,
            4.205449e-03,
            5.12049e-03,
            1.084584e-03,
            -1.283739e-04,
            6.707399e-04,
            6.890606e-04,
            4.934935e-04,
            4.934935e-04,
            9.028869e-03,
            9.942135e-03,
            5.841636e-03,
            1.267665e-03,
            7.719357e-03,
            -3.246402e-04,
            -9.117411e-04,
            2.35482e-04,
            2.35482e-04,
            7.77254e-03,
            -7.555364e-04,
            1.218449e-03,
            5.258468e-03,
            1.971989e-02,
            3.68803e-03,
            8.355238e-05,
            8.355232e-05,
            8.355232e-05,
            2.265113e-02,
            1.587022e-02,
            6.596299e-03,
            4.538918e-03,
            2.322403e-03,
            -4.369083e-04,
            2.354819e-04,
            -9.117406e-04,
            -9.117406e-04,
            5.112614e-03,
            7.435708e-03,
            1.073107e-03,
            -3.159095e-03,
            -1.063414e-03,
            -5.725354e-04,
            4.934936e-04,
            6.890605e-04,
            6.890605e-04,
            9.375492e-04,
            2.237348e-03,
            2.168761e-03,
            2.218104e-03,
            1.417161e-03,
            4.152103e-03,
            3.743553e-03,
        ];
        let block3: [f32; 63] = [
            4.000859e-03,
            3.860994e-03,
            2.668646e-03,
            7.495892e-03,
            6.043042e-03,
            8.025451e-04,
            1.298415e-03,
            8.349436e-04,
            5.497194e-04,
            2.309836e-03,
            4.89767e-03,
            5.910328e-03,
            6.131925e-03,
            5.481097e-03,
            3.422559e-03,
            4.326308e-03,
            8.140863e-04,
            5.316583e-04,
            2.995366e-04,
            1.202479e-02,
            1.493199e-02,
            1.071834e-02,
            7.875679e-03,
            7.028426e-03,
            9.329163e-03,
            1.155844e-03,
            -5.957449e-05,
            1.241672e-04,
            8.393885e-03,
            9.260863e-03,
            1.169167e-02,
            1.36535e-02,
            1.550398e-02,
            1.381846e-02,
            1.579299e-03,
            1.241672e-04,
            -5.957438e-05,
            1.060963e-02,
            1.291487e-02,
            1.602567e-02,
            7.53813e-03,
            1.619361e-03,
            1.438537e-03,
            9.400655e-04,
            2.995366e-04,
            5.316583e-04,
            3.176348e-03,
            3.589764e-03,
            4.713766e-03,
            3.111148e-03,
            2.755641e-03,
            2.944003e-03,
            2.375277e-03,
            2.309836e-03,
            5.497196e-04,
            8.705201e-04,
            1.691538e-03,
            2.373899e-03,
            1.871245e-03,
            2.081951e-03,
            2.674704e-03,
            3.334917e-03,
            4.00086e-03,
        ];
        for (block, expected) in [(2, block2), (3, block3)] {
            let mut harris = Harris::new(HarrisParams::new(0.04, block).unwrap()).unwrap();
            let mut out = Plane::default();
            harris.response_u8_into(&view(&data, 9, 7), &mut out).unwrap();
            let peak = expected.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            for (i, (a, b)) in out.as_slice().iter().zip(&expected).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-5 * peak,
                    "block {block}, pixel {i}: {a} vs OpenCV {b}"
                );
            }
        }
    }

    #[test]
    fn f32_input_matches_u8_input_up_to_the_8_bit_scale() {
        let (w, h) = (12, 10);
        let data = square_image(w, h, 3, 3, 5);
        let as_f32: Vec<f32> = data.iter().map(|&v| f32::from(v)).collect();
        let mut harris = Harris::new(HarrisParams::default()).unwrap();
        let (mut a, mut b) = (Plane::default(), Plane::default());
        harris
            .response_u8_into(&view(&data, w as u32, h as u32), &mut a)
            .unwrap();
        let fview = ImageView::from_slice(&as_f32, w as u32, h as u32, 1).unwrap();
        harris.response_f32_into(&fview, &mut b).unwrap();
        // Gradients differ by 255, the response (4th power) by 255⁴.
        let factor = 255f32.powi(4);
        for (x, y) in a.as_slice().iter().zip(b.as_slice()) {
            assert!((x * factor - y).abs() <= 1e-3 * y.abs().max(1.0));
        }
    }

    #[test]
    fn corners_of_a_square_are_the_strongest_responses() {
        let (w, h) = (32, 32);
        let data = square_image(w, h, 10, 12, 9);
        let params = HarrisParams::default();
        let mut harris = Harris::new(params).unwrap();
        let mut response = Plane::default();
        harris
            .response_u8_into(&view(&data, w as u32, h as u32), &mut response)
            .unwrap();
        let search = PeakSearch::for_params(&params, 2);
        let mut corners = Vec::new();
        strongest_corners(
            &response,
            &search,
            4,
            3.0,
            &mut CornerScratch::default(),
            &mut corners,
        )
        .unwrap();
        assert_eq!(corners.len(), 4);
        // The square spans pixels 10..=18 × 12..=20; its corners lie half a pixel outside the
        // outermost pixel centres, and the response peaks within a pixel of them.
        let expected = [(9.5, 11.5), (18.5, 11.5), (9.5, 20.5), (18.5, 20.5)];
        for (ex, ey) in expected {
            let near = corners
                .iter()
                .any(|c| (c.position.x - ex).abs() < 1.0 && (c.position.y - ey).abs() < 1.0);
            assert!(near, "no corner near ({ex}, {ey}) in {corners:?}");
        }
        // Edges are negative, flat areas zero.
        assert!(response.get(14, 12).unwrap() < 0.0);
        assert_eq!(response.get(2, 2), Some(0.0));
        let best = strongest_corner(&response, &search).unwrap();
        assert!(corners.iter().any(|c| c.position == best.position));
    }

    #[test]
    fn sub_pixel_refinement_finds_a_parabola_vertex() {
        let mut p = Plane::new(5, 5).unwrap();
        // f(x, y) = 10 − (x − 2.3)² − 2(y − 1.8)² sampled at the integers.
        for y in 0..5u32 {
            for x in 0..5u32 {
                let (dx, dy) = (f64::from(x) - 2.3, f64::from(y) - 1.8);
                p.row_mut(y)[x as usize] = (10.0 - dx * dx - 2.0 * dy * dy) as f32;
            }
        }
        let c = strongest_corner(
            &p,
            &PeakSearch {
                border_margin_px: 0,
                min_response: 0.0,
                centre_offset_px: 0.0,
            },
        )
        .unwrap();
        assert!(
            (c.position.x - 2.3).abs() < 1e-5 && (c.position.y - 1.8).abs() < 1e-5,
            "{c:?}"
        );
    }

    #[test]
    fn even_blocks_are_centre_corrected() {
        let params = HarrisParams::OPENCV_BASELINE;
        assert_eq!(params.window_centre_offset(), -0.5);
        assert_eq!(HarrisParams::default().window_centre_offset(), 0.0);
    }

    #[test]
    fn margin_larger_than_the_image_finds_nothing() {
        let p = Plane::<f32>::new(4, 4).unwrap();
        let search = PeakSearch {
            border_margin_px: 3,
            min_response: 0.0,
            centre_offset_px: 0.0,
        };
        assert_eq!(strongest_corner(&p, &search), None);
        let mut out = vec![];
        strongest_corners(&p, &search, 3, 1.0, &mut CornerScratch::default(), &mut out).unwrap();
        assert!(out.is_empty());
        assert!(
            strongest_corners(&p, &search, 3, f64::NAN, &mut CornerScratch::default(), &mut out).is_err()
        );
    }

    #[test]
    fn tiny_images_do_not_panic() {
        let mut harris = Harris::new(HarrisParams::new(0.04, 5).unwrap()).unwrap();
        let mut out = Plane::default();
        for (w, h) in [(1, 1), (2, 1), (1, 3), (3, 2)] {
            let data = vec![100u8; w * h];
            harris
                .response_u8_into(&view(&data, w as u32, h as u32), &mut out)
                .unwrap();
            assert!(out.as_slice().iter().all(|v| v.is_finite()));
        }
    }
}
