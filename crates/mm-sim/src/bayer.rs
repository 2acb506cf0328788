//! The colour camera's Bayer mosaic: each sensor pixel sees one colour through an RGGB filter
//! array, and the camera interpolates the other two (bilinear demosaicing), as the colour
//! cameras on microscopes do. Noise is therefore drawn once per pixel and is correlated between
//! neighbouring output colours, and sharp edges (the needle tip) show faint colour fringes.

/// Channel (0 = R, 1 = G, 2 = B) that the pixel at column `x`, row `y` samples: RGGB.
#[inline(always)]
pub fn channel_at(x: usize, y: usize) -> usize {
    match (y & 1, x & 1) {
        (0, 0) => 0,
        (1, 1) => 2,
        _ => 1,
    }
}

#[inline(always)]
fn avg2(a: u8, b: u8) -> u8 {
    ((a as u16 + b as u16 + 1) >> 1) as u8
}

#[inline(always)]
fn avg4(a: u8, b: u8, c: u8, d: u8) -> u8 {
    ((a as u16 + b as u16 + c as u16 + d as u16 + 2) >> 2) as u8
}

/// Bilinear demosaicing of an RGGB mosaic `raw` (`width × height`, both ≥ 2) into interleaved
/// RGB `out`. Borders mirror (index −1 reads index 1), which keeps the colour pattern intact.
pub fn demosaic_bilinear(raw: &[u8], width: usize, height: usize, out: &mut [u8]) {
    debug_assert!(width >= 2 && height >= 2 && raw.len() == width * height && out.len() == 3 * raw.len());
    let mirror_x = |x: isize| -> usize {
        if x < 0 {
            1
        } else if x as usize >= width {
            width - 2
        } else {
            x as usize
        }
    };
    for y in 0..height {
        let up = if y == 0 { 1 } else { y - 1 };
        let down = if y + 1 == height { height - 2 } else { y + 1 };
        let (r_up, r_mid, r_down) = (
            &raw[up * width..(up + 1) * width],
            &raw[y * width..(y + 1) * width],
            &raw[down * width..(down + 1) * width],
        );
        let row_out = &mut out[y * width * 3..(y + 1) * width * 3];
        let even_row = y & 1 == 0;
        // Interior columns with their neighbours as windows (no mirroring, no bounds checks):
        // the same averages as the border loop below, a third of the time.
        let windows = r_up.windows(3).zip(r_mid.windows(3)).zip(r_down.windows(3));
        for (i, ((u, m), d)) in windows.enumerate() {
            let x = i + 1;
            let here = m[1];
            let rgb = match (even_row, x & 1 == 0) {
                (true, true) => [here, avg4(m[0], m[2], u[1], d[1]), avg4(u[0], u[2], d[0], d[2])],
                (false, false) => [avg4(u[0], u[2], d[0], d[2]), avg4(m[0], m[2], u[1], d[1]), here],
                (true, false) => [avg2(m[0], m[2]), here, avg2(u[1], d[1])],
                (false, true) => [avg2(u[1], d[1]), here, avg2(m[0], m[2])],
            };
            row_out[x * 3..x * 3 + 3].copy_from_slice(&rgb);
        }
        for x in [0, width - 1] {
            let (l, r) = (mirror_x(x as isize - 1), mirror_x(x as isize + 1));
            let here = r_mid[x];
            let ortho = || avg4(r_mid[l], r_mid[r], r_up[x], r_down[x]);
            let diag = || avg4(r_up[l], r_up[r], r_down[l], r_down[r]);
            let horiz = || avg2(r_mid[l], r_mid[r]);
            let vert = || avg2(r_up[x], r_down[x]);
            let rgb = match (even_row, x & 1 == 0) {
                (true, true) => [here, ortho(), diag()],   // red site
                (false, false) => [diag(), ortho(), here], // blue site
                (true, false) => [horiz(), here, vert()],  // green on a red row
                (false, true) => [vert(), here, horiz()],  // green on a blue row
            };
            row_out[x * 3..x * 3 + 3].copy_from_slice(&rgb);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flat_colour_demosaics_to_itself() {
        let (w, h) = (7, 5);
        let colour = [200u8, 120, 40];
        let raw: Vec<u8> = (0..w * h).map(|i| colour[channel_at(i % w, i / w)]).collect();
        let mut out = vec![0u8; w * h * 3];
        demosaic_bilinear(&raw, w, h, &mut out);
        for px in out.chunks_exact(3) {
            assert_eq!(px, colour);
        }
    }

    /// The textbook per-pixel form, mirrored borders everywhere.
    fn reference(raw: &[u8], width: usize, height: usize) -> Vec<u8> {
        let at = |x: isize, y: isize| {
            let m = |v: isize, n: usize| {
                if v < 0 {
                    1
                } else if v as usize >= n {
                    n - 2
                } else {
                    v as usize
                }
            };
            raw[m(y, height) * width + m(x, width)]
        };
        let mut out = vec![0u8; width * height * 3];
        for y in 0..height as isize {
            for x in 0..width as isize {
                let ortho = avg4(at(x - 1, y), at(x + 1, y), at(x, y - 1), at(x, y + 1));
                let diag = avg4(
                    at(x - 1, y - 1),
                    at(x + 1, y - 1),
                    at(x - 1, y + 1),
                    at(x + 1, y + 1),
                );
                let horiz = avg2(at(x - 1, y), at(x + 1, y));
                let vert = avg2(at(x, y - 1), at(x, y + 1));
                let here = at(x, y);
                let rgb = match channel_at(x as usize, y as usize) {
                    0 => [here, ortho, diag],
                    2 => [diag, ortho, here],
                    _ if y % 2 == 0 => [horiz, here, vert],
                    _ => [vert, here, horiz],
                };
                let i = (y as usize * width + x as usize) * 3;
                out[i..i + 3].copy_from_slice(&rgb);
            }
        }
        out
    }

    #[test]
    fn demosaicing_matches_the_per_pixel_form_at_every_size() {
        let mut state = 12345u32;
        for (w, h) in [(2, 2), (3, 2), (2, 5), (7, 5), (16, 9), (33, 17)] {
            let raw: Vec<u8> = (0..w * h)
                .map(|_| {
                    state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (state >> 24) as u8
                })
                .collect();
            let mut out = vec![0u8; w * h * 3];
            demosaic_bilinear(&raw, w, h, &mut out);
            assert_eq!(out, reference(&raw, w, h), "{w}x{h}");
        }
    }

    #[test]
    fn measured_samples_are_kept_and_gradients_interpolated() {
        let (w, h) = (8, 6);
        // A horizontal ramp in every channel.
        let raw: Vec<u8> = (0..w * h).map(|i| (10 * (i % w)) as u8).collect();
        let mut out = vec![0u8; w * h * 3];
        demosaic_bilinear(&raw, w, h, &mut out);
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let c = channel_at(x, y);
                assert_eq!(out[(y * w + x) * 3 + c], raw[y * w + x]);
                for ch in 0..3 {
                    assert!((out[(y * w + x) * 3 + ch] as i32 - (10 * x) as i32).abs() <= 1);
                }
            }
        }
    }
}
