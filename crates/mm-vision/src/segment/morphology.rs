//! Binary morphology and labelling on row-major `bool` masks, for the segmentation: exact
//! Euclidean distance transform, connected components, hole filling, openings and small-object
//! removal, on the shared `mm_core::raster` transform and `crate::morphology`. Connectivity is 4
//! (edge neighbours) throughout.

use crate::morphology::Morphology;

/// Distance reported where a mask has no background pixel at all.
const FAR: f64 = 1e20;

/// Euclidean distance from every `true` pixel of `mask` to the nearest `false` pixel (0 on
/// `false` pixels), by `mm_core::raster`'s transform. Pixels beyond the image are not
/// background, as in SciPy's `distance_transform_edt`; a mask without any `false` pixel gets
/// large finite distances.
pub(super) fn distance_transform(mask: &[bool], width: usize) -> Vec<f32> {
    let height = mask.len() / width;
    let mut sq: Vec<f64> = mask
        .iter()
        .map(|&m| if m { mm_core::raster::FAR } else { 0.0 })
        .collect();
    mm_core::raster::DistanceTransform::default().squared(&mut sq, width, height, 0..width);
    sq.iter().map(|d| d.min(FAR).sqrt() as f32).collect()
}

fn as_u8(mask: &[bool]) -> Vec<u8> {
    mask.iter().map(|&m| u8::from(m)).collect()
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
    let mut morphology = Morphology::new();
    let count = morphology.label(&as_u8(mask), width);
    (morphology.labels().to_vec(), count)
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
    let mut m = as_u8(mask);
    Morphology::new().fill_holes(&mut m, width);
    for (b, &v) in mask.iter_mut().zip(&m) {
        *b = v != 0;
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
    let mut m = as_u8(mask);
    Morphology::new().open(&mut m, width, radius);
    m.iter().map(|&v| v != 0).collect()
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
