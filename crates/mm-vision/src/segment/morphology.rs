//! Binary morphology and labelling on row-major `bool` masks: exact Euclidean distance
//! transform, connected components, hole filling, openings and small-object removal.
//! Connectivity is 4 (edge neighbours) throughout.

/// Squared distance standing in for "no background pixel on this line".
const FAR: f64 = 1e20;

/// 1-D squared Euclidean distance transform of `f` (0 on background, [`FAR`] elsewhere) by the
/// lower envelope of parabolas (Felzenszwalb & Huttenlocher, "Distance transforms of sampled
/// functions", *Theory Comput.* 8:415, 2012). `v`, `z` are scratch buffers of at least `f.len()` and `f.len() + 1`.
fn edt_1d(f: &[f64], out: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    let intersection = |q: usize, p: usize| {
        ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64))
    };
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        let mut s = intersection(q, v[k]);
        // z[0] = −∞, so the loop stops at k = 0 at the latest.
        while s <= z[k] {
            k -= 1;
            s = intersection(q, v[k]);
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    k = 0;
    for (q, o) in out.iter_mut().enumerate().take(n) {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let d = q as f64 - v[k] as f64;
        *o = d * d + f[v[k]];
    }
}

/// Euclidean distance from every `true` pixel of `mask` to the nearest `false` pixel (0 on
/// `false` pixels). Pixels beyond the image are not background, as in SciPy's
/// `distance_transform_edt`; a mask without any `false` pixel gets large finite distances.
pub(super) fn distance_transform(mask: &[bool], width: usize) -> Vec<f32> {
    let height = mask.len() / width;
    let mut sq: Vec<f64> = mask.iter().map(|&m| if m { FAR } else { 0.0 }).collect();
    let longest = width.max(height);
    let (mut f, mut out) = (vec![0.0f64; longest], vec![0.0f64; longest]);
    let (mut v, mut z) = (vec![0usize; longest], vec![0.0f64; longest + 1]);
    for x in 0..width {
        for y in 0..height {
            f[y] = sq[y * width + x];
        }
        edt_1d(&f[..height], &mut out[..height], &mut v, &mut z);
        for y in 0..height {
            sq[y * width + x] = out[y];
        }
    }
    for row in sq.chunks_exact_mut(width) {
        f[..width].copy_from_slice(row);
        edt_1d(&f[..width], &mut out[..width], &mut v, &mut z);
        row.copy_from_slice(&out[..width]);
    }
    sq.iter().map(|d| d.min(FAR).sqrt() as f32).collect()
}

/// The 4 neighbours of pixel `i` that lie inside a `width × height` image.
#[inline]
pub(super) fn neighbours4(i: usize, width: usize, height: usize) -> impl Iterator<Item = usize> {
    let (x, y) = (i % width, i / width);
    [
        (x > 0).then(|| i - 1),
        (x + 1 < width).then(|| i + 1),
        (y > 0).then(|| i - width),
        (y + 1 < height).then(|| i + width),
    ]
    .into_iter()
    .flatten()
}

/// Connected components of `mask`: labels `1..=count` in raster order of first pixel, 0 off the
/// mask. Returns the labels and `count`.
pub(super) fn label_components(mask: &[bool], width: usize) -> (Vec<u32>, u32) {
    let height = mask.len() / width;
    let mut labels = vec![0u32; mask.len()];
    let mut count = 0u32;
    let mut stack = Vec::new();
    for start in 0..mask.len() {
        if !mask[start] || labels[start] != 0 {
            continue;
        }
        count += 1;
        labels[start] = count;
        stack.push(start);
        while let Some(i) = stack.pop() {
            for j in neighbours4(i, width, height) {
                if mask[j] && labels[j] == 0 {
                    labels[j] = count;
                    stack.push(j);
                }
            }
        }
    }
    (labels, count)
}

/// Pixel count of every label `0..=max` (index = label).
pub(super) fn label_areas(labels: &[u32], max: u32) -> Vec<usize> {
    let mut areas = vec![0usize; max as usize + 1];
    for &l in labels {
        areas[l as usize] += 1;
    }
    areas
}

/// Sets to `true` every `false` region that does not reach the image border.
pub(super) fn fill_holes(mask: &mut [bool], width: usize) {
    let height = mask.len() / width;
    let mut outside = vec![false; mask.len()];
    let mut stack: Vec<usize> = (0..mask.len())
        .filter(|&i| {
            let (x, y) = (i % width, i / width);
            (x == 0 || y == 0 || x + 1 == width || y + 1 == height) && !mask[i]
        })
        .collect();
    for &i in &stack {
        outside[i] = true;
    }
    while let Some(i) = stack.pop() {
        for j in neighbours4(i, width, height) {
            if !mask[j] && !outside[j] {
                outside[j] = true;
                stack.push(j);
            }
        }
    }
    for (m, &o) in mask.iter_mut().zip(&outside) {
        *m = !o;
    }
}

/// Erosion (`grow = false`) or dilation (`grow = true`) by the 3×3 cross, once. Beyond the image
/// counts as neither, so the border neither erodes nor grows objects.
pub(super) fn cross_step(mask: &[bool], width: usize, grow: bool) -> Vec<bool> {
    let height = mask.len() / width;
    (0..mask.len())
        .map(|i| {
            if grow {
                mask[i] || neighbours4(i, width, height).any(|j| mask[j])
            } else {
                mask[i] && neighbours4(i, width, height).all(|j| mask[j])
            }
        })
        .collect()
}

/// Morphological opening by the disk of `radius` px (pixels within Euclidean distance
/// `radius`; radius 1 is the 3×3 cross, as scikit-image's `disk(1)`): erosion then dilation.
/// Radius 0 leaves the mask as it is.
pub(super) fn open_disk(mask: &[bool], width: usize, radius: u32) -> Vec<bool> {
    if radius == 0 {
        return mask.to_vec();
    }
    let r = radius as i64;
    let offsets: Vec<(i64, i64)> = (-r..=r)
        .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
        .filter(|&(dx, dy)| dx * dx + dy * dy <= r * r)
        .collect();
    let height = mask.len() / width;
    let (w, h) = (width as i64, height as i64);
    let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h;
    let eroded: Vec<bool> = (0..mask.len())
        .map(|i| {
            let (x, y) = ((i % width) as i64, (i / width) as i64);
            offsets
                .iter()
                .all(|&(dx, dy)| !inside(x + dx, y + dy) || mask[((y + dy) * w + x + dx) as usize])
        })
        .collect();
    (0..mask.len())
        .map(|i| {
            let (x, y) = ((i % width) as i64, (i / width) as i64);
            offsets
                .iter()
                .any(|&(dx, dy)| inside(x + dx, y + dy) && eroded[((y + dy) * w + x + dx) as usize])
        })
        .collect()
}

/// Removes (sets `false`) the connected components of `mask` with fewer than `min_area` pixels.
pub(super) fn remove_small_components(mask: &mut [bool], width: usize, min_area: usize) {
    let (labels, count) = label_components(mask, width);
    let areas = label_areas(&labels, count);
    for (m, &l) in mask.iter_mut().zip(&labels) {
        if l != 0 && areas[l as usize] < min_area {
            *m = false;
        }
    }
}

/// Renumbers the labels of `labels` to `1..=count` in raster order of first appearance, first
/// dropping (to 0) every label with fewer than `min_area` pixels. Returns `count`.
pub(super) fn compact_labels(labels: &mut [u32], min_area: usize) -> u32 {
    let max = labels.iter().copied().max().unwrap_or(0);
    let areas = label_areas(labels, max);
    let mut new_id = vec![0u32; max as usize + 1];
    let mut count = 0u32;
    for l in labels.iter_mut() {
        if *l == 0 {
            continue;
        }
        if areas[*l as usize] < min_area {
            *l = 0;
            continue;
        }
        if new_id[*l as usize] == 0 {
            count += 1;
            new_id[*l as usize] = count;
        }
        *l = new_id[*l as usize];
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(rows: &[&str]) -> (Vec<bool>, usize) {
        (
            rows.iter().flat_map(|r| r.chars().map(|c| c == '#')).collect(),
            rows[0].len(),
        )
    }

    #[test]
    fn distance_transform_is_exact_euclidean() {
        let (m, w) = mask(&["#######", "#######", "###.###", "#######", "#######"]);
        let d = distance_transform(&m, w);
        assert_eq!(d[2 * w + 3], 0.0);
        assert_eq!(d[2 * w + 4], 1.0);
        assert!((d[0] - (9.0f32 + 4.0).sqrt()).abs() < 1e-5);
        assert!((d[4 * w + 6] - (9.0f32 + 4.0).sqrt()).abs() < 1e-5);
        // Brute force on a random-ish mask.
        let (m, w) = mask(&["##.####.#", "#########", "###.#####", "########.", "#.#######"]);
        let d = distance_transform(&m, w);
        for (i, &di) in d.iter().enumerate() {
            let best = m
                .iter()
                .enumerate()
                .filter(|(_, &b)| !b)
                .map(|(j, _)| {
                    let (dx, dy) = ((i % w) as f32 - (j % w) as f32, (i / w) as f32 - (j / w) as f32);
                    dx.hypot(dy)
                })
                .fold(f32::INFINITY, f32::min);
            assert!((di - best).abs() < 1e-5, "pixel {i}: {di} vs {best}");
        }
        assert!(distance_transform(&[true; 6], 3).iter().all(|&v| v > 1e9));
    }

    #[test]
    fn components_holes_and_openings() {
        let (m, w) = mask(&["##..#", "##..#", ".....", "#.###", "..#.#", "..###"]);
        let (labels, count) = label_components(&m, w);
        assert_eq!(count, 4);
        assert_eq!((labels[0], labels[4], labels[15], labels[17]), (1, 2, 3, 4));
        let mut filled = m.clone();
        fill_holes(&mut filled, w);
        assert!(filled[4 * w + 3] && !filled[2 * w + 2]);
        let mut small = m.clone();
        remove_small_components(&mut small, w, 3);
        assert!(!small[15] && small[0] && !small[4]);
        // Opening by the cross keeps a 3x3 block and drops a 1-px line.
        let (m, w) = mask(&["......", ".###..", ".####.", ".###..", "......"]);
        let o = open_disk(&m, w, 1);
        assert!(o[2 * w + 2] && o[w + 2] && o[2 * w + 4] && !o[w + 1] && !o[3 * w + 1]);
    }

    #[test]
    fn compacting_drops_small_labels_and_renumbers() {
        let mut l = vec![9, 9, 0, 4, 7, 7, 7, 0];
        assert_eq!(compact_labels(&mut l, 2), 2);
        assert_eq!(l, vec![1, 1, 0, 0, 2, 2, 2, 0]);
    }
}
