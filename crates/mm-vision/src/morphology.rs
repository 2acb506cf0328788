//! Binary morphology on row-major `u8` masks (0 background, 1 foreground) with reusable
//! buffers: erosion, dilation, opening and closing by a Euclidean disk, hole filling and
//! 4-connected components. The segmentation (`segment`) and the embryo tracker (`mm-deform`)
//! both use it; the distance transform is `mm_core::raster`'s.
//!
//! A disk of
//! radius `r` (`dx² + dy² ≤ r²`, as scikit-image's `disk(r)`) is decomposed into the chords of
//! its rows: a pixel survives erosion when, in each row `y + dy`, its horizontal distance to
//! the nearest background pixel exceeds the chord half-length `⌊√(r² − dy²)⌋`. One pass per row
//! gives those distances, so an operation costs `O((2r + 1)·N)` compares on `u16` rows, which
//! vectorise. Outside the mask counts as neither foreground nor background: objects cut by
//! the region of interest are not eroded from its edge.

/// Distance standing for "no such pixel on this row".
const FAR: u16 = u16::MAX;

/// Reusable buffers of the morphology operations.
#[derive(Clone, Debug, Default)]
pub struct Morphology {
    /// Per pixel, the horizontal distance to the nearest pixel of the other kind.
    distance: Vec<u16>,
    row_ok: Vec<u8>,
    temp: Vec<u8>,
    chords: Vec<u16>,
    stack: Vec<u32>,
    /// Component labels of the last [`Morphology::label`] (0 = background).
    labels: Vec<u32>,
    /// Pixel count per label (index 0 unused).
    areas: Vec<usize>,
    /// Whether each label touches the mask's border.
    touches_border: Vec<bool>,
}

impl Morphology {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    fn prepare_chords(&mut self, radius: u32) {
        let r = i64::from(radius);
        self.chords.clear();
        self.chords
            .extend((-r..=r).map(|dy| ((r * r - dy * dy) as f64).sqrt().floor() as u16));
    }

    /// Per row, the horizontal distance from each pixel to the nearest pixel whose value is
    /// `target` (1 when adjacent; 0 on such a pixel; [`FAR`] when the row has none).
    fn row_distances(&mut self, mask: &[u8], width: usize, target: u8) {
        self.distance.resize(mask.len(), 0);
        for (row, dist) in mask
            .chunks_exact(width)
            .zip(self.distance.chunks_exact_mut(width))
        {
            let mut run = FAR;
            for (d, &m) in dist.iter_mut().zip(row) {
                run = if m == target { 0 } else { run.saturating_add(1) };
                *d = run;
            }
            run = FAR;
            for (d, &m) in dist.iter_mut().zip(row).rev() {
                run = if m == target { 0 } else { run.saturating_add(1) };
                *d = (*d).min(run);
            }
        }
    }

    /// Erosion (`grow = false`) or dilation (`grow = true`) of `mask` by the disk of
    /// `radius`, into `out`.
    fn disk_step(&mut self, mask: &[u8], width: usize, radius: u32, grow: bool, out: &mut Vec<u8>) {
        out.clear();
        out.resize(mask.len(), 0);
        if width == 0 || mask.is_empty() {
            return;
        }
        let height = mask.len() / width;
        self.prepare_chords(radius);
        // Erosion asks "no background within the chord", dilation "foreground within it".
        self.row_distances(mask, width, u8::from(grow));
        let r = radius as isize;
        self.row_ok.resize(width, 0);
        for y in 0..height {
            self.row_ok.fill(1);
            let mut any = false;
            for dy in -r..=r {
                let yy = y as isize + dy;
                if yy < 0 || yy >= height as isize {
                    continue;
                }
                let chord = self.chords[(dy + r) as usize];
                let dist = &self.distance[yy as usize * width..(yy as usize + 1) * width];
                // Erosion: no background within any chord. Dilation: row_ok is "no
                // foreground within any chord", inverted below.
                for (ok, &d) in self.row_ok.iter_mut().zip(dist) {
                    *ok &= u8::from(d > chord);
                }
                any = true;
            }
            let row = &mut out[y * width..(y + 1) * width];
            for (o, &ok) in row.iter_mut().zip(&self.row_ok) {
                *o = if grow { u8::from(any && ok == 0) } else { ok };
            }
        }
    }

    /// Erosion by the disk of `radius`.
    pub fn erode(&mut self, mask: &[u8], width: usize, radius: u32, out: &mut Vec<u8>) {
        self.disk_step(mask, width, radius, false, out);
    }

    /// Dilation by the disk of `radius`.
    pub fn dilate(&mut self, mask: &[u8], width: usize, radius: u32, out: &mut Vec<u8>) {
        self.disk_step(mask, width, radius, true, out);
    }

    /// Opening (erosion then dilation) of `mask` in place: removes parts narrower than the
    /// disk of `radius`, such as a pipette of smaller outer radius joined to the embryo.
    pub fn open(&mut self, mask: &mut Vec<u8>, width: usize, radius: u32) {
        if radius == 0 {
            return;
        }
        let mut temp = std::mem::take(&mut self.temp);
        self.disk_step(mask, width, radius, false, &mut temp);
        self.disk_step(&temp, width, radius, true, mask);
        self.temp = temp;
    }

    /// Closing (dilation then erosion) in place: bridges gaps narrower than the disk.
    pub fn close(&mut self, mask: &mut Vec<u8>, width: usize, radius: u32) {
        if radius == 0 {
            return;
        }
        let mut temp = std::mem::take(&mut self.temp);
        self.disk_step(mask, width, radius, true, &mut temp);
        self.disk_step(&temp, width, radius, false, mask);
        self.temp = temp;
    }

    /// Sets to 1 every background region (4-connected) that does not reach the border.
    pub fn fill_holes(&mut self, mask: &mut [u8], width: usize) {
        const OUTSIDE: u8 = 2;
        if width == 0 || mask.is_empty() {
            return;
        }
        let height = mask.len() / width;
        self.stack.clear();
        for (i, m) in mask.iter_mut().enumerate() {
            let (x, y) = (i % width, i / width);
            if (x == 0 || y == 0 || x + 1 == width || y + 1 == height) && *m == 0 {
                *m = OUTSIDE;
                self.stack.push(i as u32);
            }
        }
        while let Some(i) = self.stack.pop() {
            let i = i as usize;
            let (x, y) = (i % width, i / width);
            let neighbours = [
                (x > 0).then(|| i - 1),
                (x + 1 < width).then(|| i + 1),
                (y > 0).then(|| i - width),
                (y + 1 < height).then(|| i + width),
            ];
            for j in neighbours.into_iter().flatten() {
                if mask[j] == 0 {
                    mask[j] = OUTSIDE;
                    self.stack.push(j as u32);
                }
            }
        }
        for m in mask.iter_mut() {
            *m = u8::from(*m != OUTSIDE);
        }
    }

    /// Labels the 4-connected components of `mask`: labels `1..=count` in raster order, with
    /// their areas and whether they touch the border. Returns `count`.
    pub fn label(&mut self, mask: &[u8], width: usize) -> u32 {
        self.labels.clear();
        self.labels.resize(mask.len(), 0);
        self.areas.clear();
        self.areas.push(0);
        self.touches_border.clear();
        self.touches_border.push(false);
        if width == 0 || mask.is_empty() {
            return 0;
        }
        let height = mask.len() / width;
        let mut count = 0u32;
        for start in 0..mask.len() {
            if mask[start] == 0 || self.labels[start] != 0 {
                continue;
            }
            count += 1;
            let (mut area, mut border) = (0usize, false);
            self.labels[start] = count;
            self.stack.clear();
            self.stack.push(start as u32);
            while let Some(i) = self.stack.pop() {
                let i = i as usize;
                let (x, y) = (i % width, i / width);
                area += 1;
                border |= x == 0 || y == 0 || x + 1 == width || y + 1 == height;
                let neighbours = [
                    (x > 0).then(|| i - 1),
                    (x + 1 < width).then(|| i + 1),
                    (y > 0).then(|| i - width),
                    (y + 1 < height).then(|| i + width),
                ];
                for j in neighbours.into_iter().flatten() {
                    if mask[j] != 0 && self.labels[j] == 0 {
                        self.labels[j] = count;
                        self.stack.push(j as u32);
                    }
                }
            }
            self.areas.push(area);
            self.touches_border.push(border);
        }
        count
    }

    /// Labels of the last [`Morphology::label`].
    pub fn labels(&self) -> &[u32] {
        &self.labels
    }

    /// Area of `label` in the last [`Morphology::label`] (0 for an unknown label).
    pub fn area(&self, label: u32) -> usize {
        self.areas.get(label as usize).copied().unwrap_or(0)
    }

    /// Whether `label` touches the mask's border.
    pub fn touches_border(&self, label: u32) -> bool {
        self.touches_border.get(label as usize).copied().unwrap_or(false)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn brute(mask: &[u8], width: usize, radius: i64, grow: bool) -> Vec<u8> {
        let height = mask.len() / width;
        (0..mask.len())
            .map(|i| {
                let (x, y) = ((i % width) as i64, (i / width) as i64);
                let mut hits = (-radius..=radius).flat_map(|dy| (-radius..=radius).map(move |dx| (dx, dy)));
                let inside = |dx: i64, dy: i64| {
                    let (xx, yy) = (x + dx, y + dy);
                    (dx * dx + dy * dy <= radius * radius)
                        .then(|| {
                            (xx >= 0 && yy >= 0 && xx < width as i64 && yy < height as i64)
                                .then(|| mask[(yy * width as i64 + xx) as usize])
                        })
                        .flatten()
                };
                if grow {
                    u8::from(hits.any(|(dx, dy)| inside(dx, dy) == Some(1)))
                } else {
                    u8::from(hits.all(|(dx, dy)| inside(dx, dy) != Some(0)))
                }
            })
            .collect()
    }

    fn pattern(width: usize, height: usize, seed: u64) -> Vec<u8> {
        (0..width * height)
            .map(|i| {
                let (x, y) = ((i % width) as f64, (i / width) as f64);
                let z = ((i as u64 + seed).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 60) as f64;
                u8::from((x * 0.3).sin() + (y * 0.23).cos() + 0.1 * z > 0.6)
            })
            .collect()
    }

    #[test]
    fn disk_operations_equal_the_brute_force_definition() {
        let mut morph = Morphology::new();
        let mut out = Vec::new();
        for (w, h, r, seed) in [(23, 17, 1, 1), (40, 31, 3, 2), (37, 29, 6, 3), (12, 9, 0, 4)] {
            let mask = pattern(w, h, seed);
            morph.erode(&mask, w, r, &mut out);
            assert_eq!(out, brute(&mask, w, i64::from(r), false), "erode {w}x{h} r={r}");
            morph.dilate(&mask, w, r, &mut out);
            assert_eq!(out, brute(&mask, w, i64::from(r), true), "dilate {w}x{h} r={r}");
        }
    }

    #[test]
    fn opening_cuts_a_thin_arm_and_holes_fill() {
        // A 15x15 square with a 3-px arm to the right; a hole in the square.
        let (w, h) = (40, 20);
        let mut mask = vec![0u8; w * h];
        for y in 2..17 {
            for x in 2..17 {
                mask[y * w + x] = 1;
            }
        }
        for y in 8..11 {
            for x in 17..38 {
                mask[y * w + x] = 1;
            }
        }
        mask[9 * w + 9] = 0;
        let mut morph = Morphology::new();
        morph.fill_holes(&mut mask, w);
        assert_eq!(mask[9 * w + 9], 1);
        morph.open(&mut mask, w, 3);
        assert_eq!(mask[9 * w + 30], 0, "arm removed");
        assert_eq!(mask[9 * w + 9], 1, "square kept");
        assert_eq!(morph.label(&mask, w), 1);
        assert!(morph.area(1) > 150 && !morph.touches_border(1));
        assert_eq!(morph.area(7), 0);
        let mut gap = vec![1u8, 1, 1, 0, 0, 1, 1, 1];
        morph.close(&mut gap, 8, 1);
        assert_eq!(gap, vec![1; 8]);
    }
}
