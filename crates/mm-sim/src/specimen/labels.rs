//! Instance label masks: cleanup after rendering and the ground truth computed from them.

use super::CellTruth;

/// Keeps, for every label, only its largest 4-connected component; other fragments become 0.
///
/// Two-pass connected components with union–find over the left and upper neighbours.
pub(super) fn keep_largest_components(labels: &mut [u32], width: usize, label_count: usize) {
    fn find(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let grand = parent[parent[i as usize] as usize];
            parent[i as usize] = grand;
            i = grand;
        }
        i
    }
    let mut component = vec![u32::MAX; labels.len()];
    let mut parent: Vec<u32> = Vec::new();
    for idx in 0..labels.len() {
        let label = labels[idx];
        if label == 0 {
            continue;
        }
        let left = (idx % width > 0 && labels[idx - 1] == label).then(|| component[idx - 1]);
        let up = (idx >= width && labels[idx - width] == label).then(|| component[idx - width]);
        component[idx] = match (left, up) {
            (Some(l), Some(u)) => {
                let (rl, ru) = (find(&mut parent, l), find(&mut parent, u));
                parent[rl.max(ru) as usize] = rl.min(ru);
                rl.min(ru)
            }
            (Some(c), None) | (None, Some(c)) => c,
            (None, None) => {
                parent.push(parent.len() as u32);
                parent.len() as u32 - 1
            }
        };
    }
    let mut size = vec![0usize; parent.len()];
    for c in component.iter_mut().filter(|c| **c != u32::MAX) {
        *c = find(&mut parent, *c);
        size[*c as usize] += 1;
    }
    let mut largest = vec![(u32::MAX, 0usize); label_count + 1];
    for (label, &c) in labels.iter().zip(&component) {
        if *label != 0 && size[c as usize] > largest[*label as usize].1 {
            largest[*label as usize] = (c, size[c as usize]);
        }
    }
    for (label, c) in labels.iter_mut().zip(&component) {
        if *label != 0 && *c != largest[*label as usize].0 {
            *label = 0;
        }
    }
}

/// Renumbers labels `1..=count` in order of first appearance (raster order); returns `count`.
pub(super) fn compact_labels(labels: &mut [u32], label_count: usize) -> usize {
    let mut new_id = vec![0u32; label_count + 1];
    let mut count = 0u32;
    for label in labels.iter_mut().filter(|l| **l != 0) {
        if new_id[*label as usize] == 0 {
            count += 1;
            new_id[*label as usize] = count;
        }
        *label = new_id[*label as usize];
    }
    count as usize
}

/// Centroid, area, equivalent diameter and border contact of labels `1..=count`.
pub(super) fn cell_truths(
    labels: &[u32],
    width: usize,
    height: usize,
    count: usize,
    um_per_px: f64,
) -> Vec<CellTruth> {
    let mut sums = vec![(0.0f64, 0.0f64, 0usize, false); count + 1];
    for (idx, &label) in labels.iter().enumerate() {
        if label == 0 {
            continue;
        }
        let (x, y) = (idx % width, idx / width);
        let s = &mut sums[label as usize];
        s.0 += x as f64;
        s.1 += y as f64;
        s.2 += 1;
        s.3 |= x == 0 || y == 0 || x + 1 == width || y + 1 == height;
    }
    sums.iter()
        .enumerate()
        .skip(1)
        .map(|(id, &(sx, sy, area_px, touches_border))| {
            let area = area_px.max(1) as f64;
            CellTruth {
                id: id as u32,
                centroid_px: (sx / area, sy / area),
                area_px,
                diameter_um: 2.0 * (area_px as f64 / std::f64::consts::PI).sqrt() * um_per_px,
                touches_border,
            }
        })
        .collect()
}
