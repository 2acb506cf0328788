//! Flooding: marker selection by basin depth and area, marker-controlled watershed (priority
//! flood), greedy merging of regions across weak boundaries, and the thresholds the pipelines
//! share (Otsu, percentiles).

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

use super::morphology::neighbours4;

/// Otsu's threshold of `values`: the level maximising the between-class variance of a
/// 256-bin histogram over their range (Otsu, *IEEE Trans. SMC* 9:62, 1979), returned as a bin
/// centre as scikit-image's `threshold_otsu` does. `None` for no values; the value itself when
/// all are equal.
pub(super) fn otsu(values: impl Iterator<Item = f32> + Clone) -> Option<f32> {
    const BINS: usize = 256;
    let (mut lo, mut hi, mut n) = (f32::INFINITY, f32::NEG_INFINITY, 0usize);
    for v in values.clone() {
        lo = lo.min(v);
        hi = hi.max(v);
        n += 1;
    }
    if n == 0 {
        return None;
    }
    if hi <= lo {
        return Some(lo);
    }
    let width = (hi - lo) / BINS as f32;
    let mut hist = [0u64; BINS];
    for v in values {
        hist[(((v - lo) / width) as usize).min(BINS - 1)] += 1;
    }
    let centre = |b: usize| lo + (b as f32 + 0.5) * width;
    let total_sum: f64 = hist
        .iter()
        .enumerate()
        .map(|(b, &c)| c as f64 * centre(b) as f64)
        .sum();
    let (mut w0, mut sum0) = (0.0f64, 0.0f64);
    let (mut best, mut best_bin) = (f64::NEG_INFINITY, 0usize);
    for (b, &c) in hist.iter().enumerate().take(BINS - 1) {
        w0 += c as f64;
        sum0 += c as f64 * centre(b) as f64;
        let w1 = n as f64 - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (sum0 / w0, (total_sum - sum0) / w1);
        let between = w0 * w1 * (m0 - m1) * (m0 - m1);
        if between > best {
            best = between;
            best_bin = b;
        }
    }
    Some(centre(best_bin))
}

/// The `q`-th percentile (0–100) of `values` with linear interpolation between order statistics
/// (NumPy's default); `None` when empty.
pub(super) fn percentile(mut values: Vec<f32>, q: f64) -> Option<f32> {
    if values.is_empty() {
        return None;
    }
    let rank = q.clamp(0.0, 100.0) / 100.0 * (values.len() - 1) as f64;
    let lo = rank.floor() as usize;
    let (_, &mut a, rest) = values.select_nth_unstable_by(lo, f32::total_cmp);
    let frac = (rank - lo as f64) as f32;
    if frac == 0.0 || rest.is_empty() {
        return Some(a);
    }
    let b = rest.iter().copied().fold(f32::INFINITY, f32::min);
    Some(a + frac * (b - a))
}

/// A totally ordered `f32` key for heaps (NaN sorts above everything, never produced here).
#[derive(Clone, Copy)]
struct Key(f32);
impl PartialEq for Key {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other).is_eq()
    }
}
impl Eq for Key {}
impl PartialOrd for Key {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Key {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let grand = parent[parent[i as usize] as usize];
        parent[i as usize] = grand;
        i = grand;
    }
    i
}

/// Per-basin state while flooding.
#[derive(Clone, Copy)]
struct Basin {
    lowest: f32,
    seed: u32,
    area: usize,
    /// Level at which the basin first held `min_area` pixels (∞ before).
    area_level: f32,
}

/// Seeds for a watershed: the lowest pixel of every basin of `values` (on `mask`) that is both
/// large and deep. Flooding by increasing level with union–find, when two basins meet at level
/// `v` the younger (higher minimum) one ends; it yields a seed when it then holds at least
/// `min_area` pixels and `v − v_A ≥ min_depth`, where `v_A` is the level at which it reached
/// `min_area` pixels. With `min_area ≤ 1` this keeps the minima of dynamics ≥ `min_depth`
/// (Grimaud, "A new measure of contrast: the dynamics", *Proc. SPIE* 1769, 1992), i.e.
/// scikit-image's `h_minima`; a larger `min_area` first fills the small basins, as an area
/// closing (Vincent, "Grayscale area openings and closings", *EURASIP Workshop on Mathematical
/// Morphology*, 1993) before `h_minima` would. The deepest basin of every connected part of the mask yields a seed when it holds at
/// least `min_area` pixels. Returns pixel indices in increasing order.
pub(super) fn basin_seeds(
    values: &[f32],
    mask: &[bool],
    width: usize,
    min_area: usize,
    min_depth: f32,
) -> Vec<usize> {
    let height = values.len() / width;
    let mut order: Vec<u32> = (0..values.len() as u32).filter(|&i| mask[i as usize]).collect();
    order.sort_by(|&a, &b| values[a as usize].total_cmp(&values[b as usize]).then(a.cmp(&b)));
    const UNSEEN: u32 = u32::MAX;
    let mut parent = vec![UNSEEN; values.len()];
    // Indexed by root pixel; only roots' entries are current.
    let mut basins = vec![
        Basin {
            lowest: 0.0,
            seed: 0,
            area: 0,
            area_level: f32::INFINITY
        };
        values.len()
    ];
    let mut seeds = Vec::new();
    let min_area = min_area.max(1);
    for &p in &order {
        let v = values[p as usize];
        parent[p as usize] = p;
        basins[p as usize] = Basin {
            lowest: v,
            seed: p,
            area: 1,
            area_level: if min_area <= 1 { v } else { f32::INFINITY },
        };
        for q in neighbours4(p as usize, width, height) {
            if parent[q] == UNSEEN {
                continue;
            }
            let (rp, rq) = (find(&mut parent, p), find(&mut parent, q as u32));
            if rp == rq {
                continue;
            }
            let (a, b) = (basins[rp as usize], basins[rq as usize]);
            // The elder basin has the lower minimum (ties: the earlier seed).
            let ((elder_root, elder), (young_root, young)) = if (a.lowest, a.seed) < (b.lowest, b.seed) {
                ((rp, a), (rq, b))
            } else {
                ((rq, b), (rp, a))
            };
            if young.area >= min_area && v - young.area_level >= min_depth {
                seeds.push(young.seed as usize);
            }
            parent[young_root as usize] = elder_root;
            let area = elder.area + young.area;
            let area_level = if elder.area_level.is_infinite() && area >= min_area {
                v
            } else {
                elder.area_level
            };
            basins[elder_root as usize] = Basin {
                area,
                area_level,
                ..elder
            };
        }
    }
    seeds.extend(
        order
            .iter()
            .filter(|&&p| parent[p as usize] == p && basins[p as usize].area >= min_area)
            .map(|&p| basins[p as usize].seed as usize),
    );
    seeds.sort_unstable();
    seeds
}

/// Marker-controlled watershed by priority flood (Meyer, *Signal Process.* 38:113, 1994):
/// `labels` holds the markers (non-zero) on entry and every pixel of `mask` reachable from a
/// marker labelled on return; pixels are taken in increasing `values`, ties first come first
/// served, each labelled like the neighbour it was reached from. Unreached pixels keep 0.
pub(super) fn watershed(values: &[f32], labels: &mut [u32], mask: &[bool], width: usize) {
    let height = values.len() / width;
    let mut heap: BinaryHeap<Reverse<(Key, u64, u32)>> = BinaryHeap::new();
    let mut age = 0u64;
    for (i, &l) in labels.iter().enumerate() {
        if l != 0 {
            heap.push(Reverse((Key(values[i]), age, i as u32)));
            age += 1;
        }
    }
    while let Some(Reverse((_, _, p))) = heap.pop() {
        let label = labels[p as usize];
        for q in neighbours4(p as usize, width, height) {
            if labels[q] == 0 && mask[q] {
                labels[q] = label;
                heap.push(Reverse((Key(values[q]), age, q as u32)));
                age += 1;
            }
        }
    }
}

/// Mean of `strength` along each boundary between two labelled regions: over every pair of
/// 4-neighbours with different non-zero labels `a < b`, the larger of their two strengths.
/// Returns `(a, b, mean, pixel pairs)` per touching pair of labels.
pub(super) fn boundary_means(labels: &[u32], strength: &[f32], width: usize) -> Vec<(u32, u32, f32, usize)> {
    let mut sums: HashMap<(u32, u32), (f64, usize)> = HashMap::new();
    let height = labels.len() / width;
    for i in 0..labels.len() {
        let a = labels[i];
        if a == 0 {
            continue;
        }
        let (x, y) = (i % width, i / width);
        for (ok, j) in [(x + 1 < width, i + 1), (y + 1 < height, i + width)] {
            if !ok {
                continue;
            }
            let b = labels[j];
            if b != 0 && b != a {
                let e = sums.entry((a.min(b), a.max(b))).or_insert((0.0, 0));
                e.0 += f64::from(strength[i].max(strength[j]));
                e.1 += 1;
            }
        }
    }
    let mut out: Vec<(u32, u32, f32, usize)> = sums
        .into_iter()
        .map(|((a, b), (s, n))| (a, b, (s / n as f64) as f32, n))
        .collect();
    out.sort_unstable_by_key(|&(a, b, _, _)| (a, b));
    out
}

/// Limits on merging regions across their boundary (see [`merge_weak_boundaries`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct MergeRule {
    /// Boundaries with a mean strength at or above this never merge.
    pub max_strength: f32,
    /// The same for a region without a nucleus that touches the image border (a cell whose
    /// nucleus is outside the view, not a piece of a cell).
    pub max_strength_at_border: f32,
    /// Two regions both larger than this never merge.
    pub max_area: usize,
}

/// Merges regions of `labels` (ids `1..=count`) across weak boundaries, weakest first (by mean
/// `strength`, fixed before merging): never two regions that both hold a nucleus
/// (`has_nucleus[id]`; a cell has one), nor two that are both large. A region without a
/// nucleus touching the image border merges only below the stricter `max_strength_at_border`:
/// it is more likely a cell whose nucleus lies outside the view than a piece of a cell. A region-adjacency-graph merge in the spirit of Beucher's waterfall
/// (*Proc. ISMM*, 1994). Relabels in place.
pub(super) fn merge_weak_boundaries(
    labels: &mut [u32],
    count: u32,
    strength: &[f32],
    width: usize,
    has_nucleus: &[bool],
    rule: MergeRule,
) {
    let mut boundaries = boundary_means(labels, strength, width);
    boundaries.sort_by(|a, b| a.2.total_cmp(&b.2).then((a.0, a.1).cmp(&(b.0, b.1))));
    let n = count as usize + 1;
    let mut parent: Vec<u32> = (0..n as u32).collect();
    let mut nucleus = has_nucleus.to_vec();
    nucleus.resize(n, false);
    let mut area = vec![0usize; n];
    for &l in labels.iter() {
        area[l as usize] += 1;
    }
    let height = labels.len() / width;
    let mut at_border = vec![false; n];
    for (i, &l) in labels.iter().enumerate() {
        let (x, y) = (i % width, i / width);
        if x == 0 || y == 0 || x + 1 == width || y + 1 == height {
            at_border[l as usize] = true;
        }
    }
    for (a, b, mean, _) in boundaries {
        if mean >= rule.max_strength.max(rule.max_strength_at_border) {
            break;
        }
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        let (ia, ib) = (ra as usize, rb as usize);
        if ra == rb || (nucleus[ia] && nucleus[ib]) || area[ia].min(area[ib]) > rule.max_area {
            continue;
        }
        let cut_cell = (!nucleus[ia] && at_border[ia]) || (!nucleus[ib] && at_border[ib]);
        if mean
            >= if cut_cell {
                rule.max_strength_at_border
            } else {
                rule.max_strength
            }
        {
            continue;
        }
        let (keep, gone) = (ia.min(ib), ia.max(ib));
        parent[gone] = keep as u32;
        nucleus[keep] |= nucleus[gone];
        at_border[keep] |= at_border[gone];
        area[keep] += area[gone];
    }
    for l in labels.iter_mut() {
        if *l != 0 {
            *l = find(&mut parent, *l);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn otsu_splits_two_clusters_and_percentile_interpolates() {
        let v: Vec<f32> = (0..100)
            .map(|i| if i < 60 { 1.0 + (i % 5) as f32 * 0.1 } else { 5.0 })
            .collect();
        let t = otsu(v.iter().copied()).unwrap();
        assert!(t > 1.3 && t < 5.0, "{t}");
        assert_eq!(otsu([2.0f32; 3].into_iter()), Some(2.0));
        assert_eq!(otsu(std::iter::empty()), None);
        assert_eq!(percentile(vec![4.0, 1.0, 3.0, 2.0], 50.0), Some(2.5));
        assert_eq!(percentile(vec![4.0, 1.0, 3.0, 2.0], 100.0), Some(4.0));
        assert_eq!(percentile(vec![], 50.0), None);
    }

    /// Two basins (minima 0 and 1) separated by a wall of height 5, with a shallow dimple (depth
    /// 0.5) in the first.
    fn profile() -> Vec<f32> {
        vec![2.0, 0.0, 0.5, 0.2, 1.0, 5.0, 3.0, 1.0, 3.0]
    }

    #[test]
    fn seeds_keep_deep_basins_and_drop_shallow_or_small_ones() {
        let v = profile();
        let mask = vec![true; v.len()];
        assert_eq!(basin_seeds(&v, &mask, v.len(), 1, 1.0), vec![1, 7]);
        // Depth 0.3 keeps the dimple (minimum 0.2, spill at 0.5).
        assert_eq!(basin_seeds(&v, &mask, v.len(), 1, 0.25), vec![1, 3, 7]);
        // Very deep: only the deepest basin of the connected mask.
        assert_eq!(basin_seeds(&v, &mask, v.len(), 1, 10.0), vec![1]);
        // The right basin holds 3 px below its wall: an area of 4 drops it.
        assert_eq!(basin_seeds(&v, &mask, v.len(), 4, 1.0), vec![1]);
        // Two masked parts get one seed each even when shallow.
        let mut split = mask.clone();
        split[5] = false;
        assert_eq!(basin_seeds(&v, &split, v.len(), 1, 10.0), vec![1, 7]);
    }

    #[test]
    fn watershed_splits_at_the_wall_and_respects_the_mask() {
        let v = profile();
        let mut labels = vec![0u32; v.len()];
        labels[1] = 1;
        labels[7] = 2;
        let mut mask = vec![true; v.len()];
        mask[8] = false;
        watershed(&v, &mut labels, &mask, v.len());
        assert_eq!(labels, vec![1, 1, 1, 1, 1, 1, 2, 2, 0]);
    }

    #[test]
    fn weak_boundaries_merge_unless_both_sides_hold_a_nucleus() {
        // Three regions in a row; boundary 1|2 weak, 2|3 strong.
        let labels0 = vec![1, 1, 2, 2, 3, 3];
        let strength = vec![0.0, 0.1, 0.1, 0.0, 0.9, 0.0];
        let rule = MergeRule {
            max_strength: 0.5,
            max_strength_at_border: 0.5,
            max_area: 100,
        };
        let mut labels = labels0.clone();
        merge_weak_boundaries(&mut labels, 3, &strength, 6, &[false, true, false, true], rule);
        assert_eq!(labels, vec![1, 1, 1, 1, 3, 3]);
        let mut labels = labels0.clone();
        merge_weak_boundaries(&mut labels, 3, &strength, 6, &[false, true, true, false], rule);
        assert_eq!(labels, labels0);
        let mut labels = labels0.clone();
        let small = MergeRule { max_area: 1, ..rule };
        merge_weak_boundaries(&mut labels, 3, &strength, 6, &[false; 4], small);
        assert_eq!(labels, labels0);
    }
}
