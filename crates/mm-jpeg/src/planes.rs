//! Input rows to component strips: a strip is one row of MCUs (8 or 16 image rows) of each
//! component, 8-bit, padded on the right and below by repeating the last column and row.
//!
//! Colour is JFIF's full-range BT.601 YCbCr (JFIF 1.02, "Conversion to and from RGB") in 16-bit
//! fixed point; 4:2:0 chroma is the mean of each 2x2 block of pixels, which sits between the
//! four luma samples as JFIF sites it.

/// One component's strip of samples, `rows` rows of `width` (a multiple of 64: whole batches
/// of eight blocks).
#[derive(Debug, Default)]
pub struct Plane {
    /// Row-major samples, `width` a row.
    pub samples: Vec<u8>,
    /// Samples a row, padding included.
    pub width: usize,
    /// Rows in the strip.
    pub rows: usize,
}

impl Plane {
    /// Makes room for `rows` rows of `width`, reusing the buffer (it only grows).
    pub fn reshape(&mut self, width: usize, rows: usize) {
        self.width = width;
        self.rows = rows;
        if self.samples.len() < width * rows {
            self.samples.resize(width * rows, 0);
        }
    }

    /// Row `row` of the strip.
    #[inline]
    pub fn row(&self, row: usize) -> &[u8] {
        &self.samples[row * self.width..(row + 1) * self.width]
    }

    fn row_mut(&mut self, row: usize) -> &mut [u8] {
        &mut self.samples[row * self.width..(row + 1) * self.width]
    }
}

/// Copies of `value` to the end of `row` from `filled` on: the right-hand padding.
fn pad(row: &mut [u8], filled: usize) {
    let last = row[filled - 1];
    row[filled..].fill(last);
}

/// `(a · b) >> 16` in 16 bits: the high half of a 16x16-bit product, one SIMD instruction
/// (`pmulhuw`) for eight or sixteen lanes.
#[inline(always)]
fn mul_high(a: u16, b: u16) -> u16 {
    ((u32::from(a) * u32::from(b)) >> 16) as u16
}

/// An 8-bit sample spread over 16 bits, `v · 257` (255 → 65535), written as a shift and an OR
/// so that the compiler keeps it a 16-bit value for [`mul_high`] rather than folding it into
/// a 32-bit product.
#[inline(always)]
fn spread8(v: u8) -> u16 {
    (u16::from(v) << 8) | u16::from(v)
}

/// The sum of four 8-bit samples (0..=1020) spread over 16 bits the same way, `≈ s · 64.06`.
#[inline(always)]
fn spread10(s: u16) -> u16 {
    (s << 6) | (s >> 4)
}

/// The weight `w` for [`mul_high`] of a [`spread8`] sample that yields `w · v` in units of
/// 1/256: `coefficient · 256 · 65536 / 257`.
const fn weight8(coefficient: f64) -> u16 {
    (coefficient * 256.0 * 65536.0 / 257.0 + 0.5) as u16
}

/// The same for the [`spread10`] sum of four samples, yielding the mean's `w · v` in 1/256.
const fn weight10(coefficient: f64) -> u16 {
    (coefficient * 256.0 * 65536.0 / (4.0 * (64.0 + 1.0 / 16.0)) + 0.5) as u16
}

/// JFIF 1.02's full-range BT.601 conversion ("Conversion to and from RGB"):
/// `Y = 0.299 R + 0.587 G + 0.114 B`,
/// `Cb = −0.1687 R − 0.3313 G + 0.5 B + 128`, `Cr = 0.5 R − 0.4187 G − 0.0813 B + 128`.
const Y_R: f64 = 0.299;
const Y_G: f64 = 0.587;
const Y_B: f64 = 0.114;
const CB_R: f64 = 0.168_736;
const CB_G: f64 = 0.331_264;
const CR_G: f64 = 0.418_688;
const CR_B: f64 = 0.081_312;
const HALF: f64 = 0.5;

/// Y of a pixel: the three weighted terms in 1/256 (each truncated, together at most 3/256
/// low), rounded. Greys come out exact: the weights sum to just under 256.
#[inline(always)]
fn luma(r: u8, g: u8, b: u8) -> u8 {
    let sum = mul_high(spread8(r), weight8(Y_R))
        .wrapping_add(mul_high(spread8(g), weight8(Y_G)))
        .wrapping_add(mul_high(spread8(b), weight8(Y_B)));
    (sum.wrapping_add(128) >> 8) as u8
}

/// The offset of Cb and Cr in 1/256, with the rounding half less one unit: with a full half,
/// pure blue (or red) would round to 256. In 16-bit wrapping arithmetic the negative terms
/// may pass below zero on the way; the result never does.
const CHROMA_BASE: u16 = (128 << 8) + 127;

/// Cb and Cr from 16-bit spread R, G and B and their weights.
#[inline(always)]
fn chroma(r: u16, g: u16, b: u16, w: &ChromaWeights) -> (u8, u8) {
    let cb = CHROMA_BASE
        .wrapping_add(mul_high(b, w.half))
        .wrapping_sub(mul_high(r, w.cb_r))
        .wrapping_sub(mul_high(g, w.cb_g));
    let cr = CHROMA_BASE
        .wrapping_add(mul_high(r, w.half))
        .wrapping_sub(mul_high(g, w.cr_g))
        .wrapping_sub(mul_high(b, w.cr_b));
    ((cb >> 8) as u8, (cr >> 8) as u8)
}

struct ChromaWeights {
    half: u16,
    cb_r: u16,
    cb_g: u16,
    cr_g: u16,
    cr_b: u16,
}

const WEIGHTS8: ChromaWeights = ChromaWeights {
    half: weight8(HALF),
    cb_r: weight8(CB_R),
    cb_g: weight8(CB_G),
    cr_g: weight8(CR_G),
    cr_b: weight8(CR_B),
};

const WEIGHTS10: ChromaWeights = ChromaWeights {
    half: weight10(HALF),
    cb_r: weight10(CB_R),
    cb_g: weight10(CB_G),
    cr_g: weight10(CR_G),
    cr_b: weight10(CR_B),
};

/// One RGB row split into R, G and B rows.
#[inline(always)]
fn deinterleave(rgb: &[u8], [r, g, b]: [&mut [u8]; 3]) {
    for (((pixel, r), g), b) in rgb
        .chunks_exact(3)
        .zip(r.iter_mut())
        .zip(g.iter_mut())
        .zip(b.iter_mut())
    {
        *r = pixel[0];
        *g = pixel[1];
        *b = pixel[2];
    }
}

/// A row of Y from rows of R, G, B.
#[inline(always)]
fn luma_row([r, g, b]: [&[u8]; 3], y: &mut [u8]) {
    for (((r, g), b), y) in r.iter().zip(g).zip(b).zip(y.iter_mut()) {
        *y = luma(*r, *g, *b);
    }
}

/// A row of Cb and Cr at full resolution.
#[inline(always)]
fn chroma_row([r, g, b]: [&[u8]; 3], cb: &mut [u8], cr: &mut [u8]) {
    for ((((r, g), b), cb), cr) in r.iter().zip(g).zip(b).zip(cb.iter_mut()).zip(cr.iter_mut()) {
        (*cb, *cr) = chroma(spread8(*r), spread8(*g), spread8(*b), &WEIGHTS8);
    }
}

/// The sum of the 2x2 samples `2i, 2i + 1` of rows `top` and `bottom`, read as one 16-bit
/// word from each row so the pairs come apart with a mask and a shift.
#[inline(always)]
fn sum_2x2(top: &[u8], bottom: &[u8], i: usize) -> u16 {
    let upper = u16::from_le_bytes([top[2 * i], top[2 * i + 1]]);
    let lower = u16::from_le_bytes([bottom[2 * i], bottom[2 * i + 1]]);
    (upper & 0xFF) + (upper >> 8) + (lower & 0xFF) + (lower >> 8)
}

/// A row of Cb and Cr at half resolution from two rows of R, G, B (each `2 · cb.len()` long):
/// the conversion of each 2x2 block's mean.
#[inline(always)]
fn chroma_row_420(top: [&[u8]; 3], bottom: [&[u8]; 3], cb: &mut [u8], cr: &mut [u8]) {
    let n = cb.len().min(cr.len());
    // Slices of known length, so the loop carries no bounds checks.
    let top = top.map(|row| &row[..2 * n]);
    let bottom = bottom.map(|row| &row[..2 * n]);
    let (cb, cr) = (&mut cb[..n], &mut cr[..n]);
    for i in 0..n {
        let sum = |c: usize| spread10(sum_2x2(top[c], bottom[c], i));
        (cb[i], cr[i]) = chroma(sum(0), sum(1), sum(2), &WEIGHTS10);
    }
}

/// R, G and B rows of the image rows a strip is converting (two for 4:2:0), each with room
/// for one more sample than the image is wide: an odd width's last pixel is repeated there
/// so that it pairs with itself.
#[derive(Debug, Default)]
pub struct RgbRows {
    rows: [[Vec<u8>; 3]; 2],
}

impl RgbRows {
    fn reshape(&mut self, width: usize) {
        for row in self.rows.iter_mut().flatten() {
            if row.len() < width + 1 {
                row.resize(width + 1, 0);
            }
        }
    }

    /// Splits `rgb` into row `index`, the last pixel repeated once beyond `width`.
    #[inline(always)]
    fn split(&mut self, index: usize, rgb: &[u8], width: usize) {
        let [r, g, b] = &mut self.rows[index];
        deinterleave(rgb, [&mut r[..width], &mut g[..width], &mut b[..width]]);
        for channel in [r, g, b] {
            channel[width] = channel[width - 1];
        }
    }

    fn channels(&self, index: usize, len: usize) -> [&[u8]; 3] {
        let [r, g, b] = &self.rows[index];
        [&r[..len], &g[..len], &b[..len]]
    }
}

/// The input rows a strip reads: image row `y`, clamped to the last row (the padding below).
pub struct Rows<'a, T> {
    /// Samples of the whole image.
    pub samples: &'a [T],
    /// Samples from one row's start to the next's.
    pub stride: usize,
    /// Samples a row holds (width × channels).
    pub row_len: usize,
    /// Image rows.
    pub height: usize,
}

impl<'a, T> Rows<'a, T> {
    #[inline]
    fn row(&self, y: usize) -> &'a [T] {
        let y = y.min(self.height - 1);
        &self.samples[y * self.stride..y * self.stride + self.row_len]
    }
}

/// Grey strip: rows `y0..y0 + plane.rows` of an 8-bit image.
pub fn grey8_strip(rows: &Rows<'_, u8>, y0: usize, plane: &mut Plane) {
    for r in 0..plane.rows {
        let src = rows.row(y0 + r);
        let dst = plane.row_mut(r);
        dst[..src.len()].copy_from_slice(src);
        pad(dst, src.len());
    }
}

/// Grey strip of a 16-bit image, each sample shifted right by `shift` and saturated to 255.
pub fn grey16_strip(rows: &Rows<'_, u16>, shift: u32, y0: usize, plane: &mut Plane) {
    for r in 0..plane.rows {
        let src = rows.row(y0 + r);
        let dst = plane.row_mut(r);
        for (d, &s) in dst.iter_mut().zip(src) {
            *d = (s >> shift).min(255) as u8;
        }
        pad(dst, src.len());
    }
}

/// Y, Cb and Cr strips of an RGB image: at full resolution (4:4:4), or Cb and Cr at half
/// resolution both ways (4:2:0), `y_plane.rows` image rows from `y0`.
///
/// Always inlined: [`crate::simd`] compiles it a second time for AVX2, where the
/// deinterleaving of R, G and B becomes byte shuffles.
#[inline(always)]
pub fn rgb_strip(
    rows: &Rows<'_, u8>,
    y0: usize,
    subsampled: bool,
    scratch: &mut RgbRows,
    [y_plane, cb_plane, cr_plane]: [&mut Plane; 3],
) {
    let width = rows.row_len / 3;
    scratch.reshape(width);
    if subsampled {
        let chroma_width = width.div_ceil(2);
        for pair in 0..y_plane.rows / 2 {
            scratch.split(0, rows.row(y0 + 2 * pair), width);
            scratch.split(1, rows.row(y0 + 2 * pair + 1), width);
            for half in 0..2 {
                let y_row = y_plane.row_mut(2 * pair + half);
                luma_row(scratch.channels(half, width), &mut y_row[..width]);
                pad(y_row, width);
            }
            let (cbs, crs) = (cb_plane.row_mut(pair), cr_plane.row_mut(pair));
            chroma_row_420(
                scratch.channels(0, 2 * chroma_width),
                scratch.channels(1, 2 * chroma_width),
                &mut cbs[..chroma_width],
                &mut crs[..chroma_width],
            );
            pad(cbs, chroma_width);
            pad(crs, chroma_width);
        }
    } else {
        for r in 0..y_plane.rows {
            scratch.split(0, rows.row(y0 + r), width);
            let (ys, cbs, crs) = (y_plane.row_mut(r), cb_plane.row_mut(r), cr_plane.row_mut(r));
            luma_row(scratch.channels(0, width), &mut ys[..width]);
            chroma_row(scratch.channels(0, width), &mut cbs[..width], &mut crs[..width]);
            pad(ys, width);
            pad(cbs, width);
            pad(crs, width);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The conversion in floating point, rounded.
    fn exact(r: u8, g: u8, b: u8) -> (f64, f64, f64) {
        let (r, g, b) = (f64::from(r), f64::from(g), f64::from(b));
        (
            Y_R * r + Y_G * g + Y_B * b,
            128.0 - CB_R * r - CB_G * g + HALF * b,
            128.0 + HALF * r - CR_G * g - CR_B * b,
        )
    }

    #[test]
    fn grey_stays_grey_and_every_colour_is_within_one_of_jfif() {
        for v in 0..=255u8 {
            assert_eq!(luma(v, v, v), v);
            assert_eq!(chroma(spread8(v), spread8(v), spread8(v), &WEIGHTS8), (128, 128));
            let four = spread10(4 * u16::from(v));
            assert_eq!(chroma(four, four, four, &WEIGHTS10), (128, 128), "{v}");
        }
        let (mut off_by_one, mut values) = (0, 0);
        for r in (0..=255u8).step_by(3) {
            for g in (0..=255u8).step_by(5) {
                for b in 0..=255u8 {
                    let (y, cb, cr) = exact(r, g, b);
                    let (got_cb, got_cr) = chroma(spread8(r), spread8(g), spread8(b), &WEIGHTS8);
                    for (got, want) in [(luma(r, g, b), y), (got_cb, cb), (got_cr, cr)] {
                        let error = (f64::from(got) - want.min(255.0)).abs();
                        assert!(error < 1.0, "({r}, {g}, {b}): {got} for {want:.3}");
                        off_by_one += usize::from(f64::from(got) != want.round().min(255.0));
                        values += 1;
                    }
                }
            }
        }
        // Off from the nearest integer only within a few 1/256 of .5 (the truncated terms and
        // the chroma's rounding half less one unit): 0.3 % of these values.
        assert!(
            off_by_one * 100 < values,
            "{off_by_one} of {values} values not the nearest"
        );
        // 4:2:0 chroma of four different pixels: the conversion of their mean, within one.
        let pixels = [[200u8, 10, 30], [190, 40, 20], [60, 70, 250], [0, 255, 128]];
        let sum = |c: usize| spread10(pixels.iter().map(|p| u16::from(p[c])).sum());
        let (cb, cr) = chroma(sum(0), sum(1), sum(2), &WEIGHTS10);
        let mean = |c: usize| pixels.iter().map(|p| f64::from(p[c])).sum::<f64>() / 4.0;
        let want_cb = 128.0 - CB_R * mean(0) - CB_G * mean(1) + HALF * mean(2);
        let want_cr = 128.0 + HALF * mean(0) - CR_G * mean(1) - CR_B * mean(2);
        assert!((f64::from(cb) - want_cb).abs() < 1.0, "{cb} vs {want_cb}");
        assert!((f64::from(cr) - want_cr).abs() < 1.0, "{cr} vs {want_cr}");
        // Pure blue and red: 255.5 kept within a byte.
        assert_eq!(chroma(spread8(0), spread8(0), spread8(255), &WEIGHTS8).0, 255);
        assert_eq!(chroma(spread8(255), spread8(0), spread8(0), &WEIGHTS8).1, 255);
    }

    #[test]
    fn odd_sizes_are_padded_by_repeating_the_last_column_and_row() {
        // 3x3 RGB: columns of red, green, blue; the last row differs.
        let mut samples = Vec::new();
        for y in 0..3 {
            for rgb in [[255u8, 0, 0], [0, 255, 0], [0, 0, 255]] {
                samples.extend(rgb.map(|c| if y == 2 { c / 2 } else { c }));
            }
        }
        let rows = Rows {
            samples: &samples,
            stride: 9,
            row_len: 9,
            height: 3,
        };
        let (mut y, mut cb, mut cr) = (Plane::default(), Plane::default(), Plane::default());
        y.reshape(64, 16);
        cb.reshape(64, 8);
        cr.reshape(64, 8);
        rgb_strip(
            &rows,
            0,
            true,
            &mut RgbRows::default(),
            [&mut y, &mut cb, &mut cr],
        );
        // Row 2 (and the padding rows below, copies of it) has halved colours.
        assert_eq!(&y.row(0)[..4], &[76, 150, 29, 29]);
        assert_eq!(
            &y.row(2)[..4],
            &[luma(127, 0, 0), luma(0, 127, 0), luma(0, 0, 127), luma(0, 0, 127)]
        );
        assert_eq!(y.row(15), y.row(2));
        assert!(y.row(0)[3..].iter().all(|&v| v == 29));
        // The second chroma column is the blue column twice; the first red + green.
        let blue = chroma(spread10(0), spread10(0), spread10(4 * 255), &WEIGHTS10).0;
        assert_eq!(cb.row(0)[1], blue);
        let red_green = chroma(spread10(2 * 255), spread10(2 * 255), spread10(0), &WEIGHTS10).0;
        assert_eq!(cb.row(0)[0], red_green);
        assert!(cb.row(0)[2..].iter().all(|&v| v == blue));
    }
}
