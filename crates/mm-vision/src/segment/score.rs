//! Instance-mask scoring: average precision at IoU 0.5 (the 2018 Data Science Bowl and
//! Cellpose definition), precision, recall and mean IoU of a predicted label image against the
//! true one.
//!
//! # Definitions
//! Objects are the non-background labels of each image (a label may cover several disjoint
//! pieces; it is still one object). For a true object `t` and a predicted object `p`,
//! `IoU(t, p) = |t ∩ p| / |t ∪ p|`. A pair *matches* when `IoU ≥ 0.5`, compared exactly in
//! integers (`2·|t ∩ p| ≥ |t ∪ p|`). Above 0.5 a true object overlaps at most one prediction
//! that well and vice versa, so matches are unique; pairs at exactly 0.5 are matched one to one,
//! greedily in (true label, predicted label) order. Then, with TP matches, FP unmatched
//! predictions and FN unmatched true objects:
//!
//! * `ap50 = TP / (TP + FP + FN)` — the 2018 Data Science Bowl metric at threshold 0.5
//!   (Caicedo et al., *Nat. Methods* 16:1247, 2019) and Cellpose's "average precision"
//!   (Stringer et al., *Nat. Methods* 18:100, 2021),
//! * `precision = TP / (TP + FP)`, `recall = TP / (TP + FN)`,
//! * `mean_iou`: the mean over true objects of the IoU with their best-overlapping prediction
//!   (0 for a true object no prediction touches). It measures how well the objects are covered,
//!   whether or not they pass the 0.5 threshold.
//!
//! When both images are empty every score is 1 (nothing to get wrong); otherwise a ratio whose
//! denominator is zero is 0.
//!
//! # Cost
//! One pass over the pixels builds the sparse intersection table (runs of equal label pairs are
//! counted once per run), then the work is per overlapping pair: O(pixels + pairs).

use std::collections::HashMap;

use mm_core::LabelImage;

use super::error::SegmentError;

/// Scores of one predicted label image against the truth (or pooled over several, see
/// [`MaskScore::pooled`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MaskScore {
    /// Average precision at IoU 0.5: `TP / (TP + FP + FN)`.
    pub ap50: f64,
    /// `TP / (TP + FP)`.
    pub precision: f64,
    /// `TP / (TP + FN)`.
    pub recall: f64,
    /// Mean over true objects of the best IoU with any prediction.
    pub mean_iou: f64,
    /// Objects in the truth.
    pub true_count: usize,
    /// Objects in the prediction.
    pub pred_count: usize,
    /// Matched pairs (IoU ≥ 0.5).
    pub true_positives: usize,
    /// Predictions without a match.
    pub false_positives: usize,
    /// True objects without a match.
    pub false_negatives: usize,
}

/// Dense indices for the labels of one image: `index[label]` for small label values, a map
/// otherwise; index 0 is the background.
struct LabelIndex {
    dense: Vec<u32>,
    sparse: HashMap<u32, u32>,
    labels: Vec<u32>,
}

/// Labels up to this value are indexed through a table, larger ones through a hash map.
const DENSE_LABEL_LIMIT: u32 = 1 << 22;

impl LabelIndex {
    fn new(image: &LabelImage) -> Self {
        let max = image.max_label();
        let mut index = Self {
            dense: Vec::new(),
            sparse: HashMap::new(),
            labels: vec![0],
        };
        if max < DENSE_LABEL_LIMIT {
            index.dense = vec![u32::MAX; max as usize + 1];
            index.dense[0] = 0;
            for &l in image.as_slice() {
                if index.dense[l as usize] == u32::MAX {
                    index.dense[l as usize] = index.labels.len() as u32;
                    index.labels.push(l);
                }
            }
        } else {
            index.sparse.insert(0, 0);
            for &l in image.as_slice() {
                let next = index.labels.len() as u32;
                if *index.sparse.entry(l).or_insert(next) == next {
                    index.labels.push(l);
                }
            }
        }
        index
    }

    fn get(&self, label: u32) -> u32 {
        if self.dense.is_empty() {
            self.sparse.get(&label).copied().unwrap_or(0)
        } else {
            self.dense[label as usize]
        }
    }

    /// Objects, background excluded.
    fn object_count(&self) -> usize {
        self.labels.len() - 1
    }
}

fn ratio(numerator: usize, denominator: usize) -> f64 {
    if denominator == 0 {
        0.0
    } else {
        numerator as f64 / denominator as f64
    }
}

impl MaskScore {
    fn from_counts(tp: usize, fp: usize, fn_: usize, iou_sum: f64, true_count: usize) -> Self {
        let pred_count = tp + fp;
        if tp + fp + fn_ == 0 {
            return Self {
                ap50: 1.0,
                precision: 1.0,
                recall: 1.0,
                mean_iou: 1.0,
                true_count,
                pred_count,
                true_positives: 0,
                false_positives: 0,
                false_negatives: 0,
            };
        }
        Self {
            ap50: ratio(tp, tp + fp + fn_),
            precision: ratio(tp, tp + fp),
            recall: ratio(tp, tp + fn_),
            mean_iou: if true_count == 0 {
                0.0
            } else {
                iou_sum / true_count as f64
            },
            true_count,
            pred_count,
            true_positives: tp,
            false_positives: fp,
            false_negatives: fn_,
        }
    }

    /// Scores over several images taken together: counts are summed, so `ap50` is
    /// `ΣTP / (ΣTP + ΣFP + ΣFN)` and `mean_iou` is the mean over all true objects.
    pub fn pooled<'a>(scores: impl IntoIterator<Item = &'a MaskScore>) -> MaskScore {
        let (mut tp, mut fp, mut fn_, mut true_count, mut iou_sum) = (0, 0, 0, 0, 0.0);
        for s in scores {
            tp += s.true_positives;
            fp += s.false_positives;
            fn_ += s.false_negatives;
            true_count += s.true_count;
            iou_sum += s.mean_iou * s.true_count as f64;
        }
        Self::from_counts(tp, fp, fn_, iou_sum, true_count)
    }
}

/// Scores the predicted instance labels `pred` against the true labels `truth` (see the
/// module documentation for the definitions).
///
/// # Errors
/// [`SegmentError::SizeMismatch`] when the images differ in size.
pub fn score_masks(pred: &LabelImage, truth: &LabelImage) -> Result<MaskScore, SegmentError> {
    if (pred.width(), pred.height()) != (truth.width(), truth.height()) {
        return Err(SegmentError::SizeMismatch {
            pred_width: pred.width(),
            pred_height: pred.height(),
            truth_width: truth.width(),
            truth_height: truth.height(),
        });
    }
    let (pred_index, true_index) = (LabelIndex::new(pred), LabelIndex::new(truth));
    let (n_pred, n_true) = (pred_index.labels.len(), true_index.labels.len());
    let mut pred_area = vec![0u64; n_pred];
    let mut true_area = vec![0u64; n_true];
    // Intersections of (true, pred) index pairs, both non-background.
    let mut intersection: HashMap<(u32, u32), u64> = HashMap::new();
    let mut flush = |pair: (u32, u32), run: u64| {
        if pair.0 != 0 && pair.1 != 0 && run > 0 {
            *intersection.entry(pair).or_insert(0) += run;
        }
    };
    let (mut current, mut run) = ((0u32, 0u32), 0u64);
    let (mut last_labels, mut last_pair) = ((0u32, 0u32), (0u32, 0u32));
    for (&t, &p) in truth.as_slice().iter().zip(pred.as_slice()) {
        let pair = if (t, p) == last_labels {
            last_pair
        } else {
            last_labels = (t, p);
            last_pair = (true_index.get(t), pred_index.get(p));
            last_pair
        };
        true_area[pair.0 as usize] += 1;
        pred_area[pair.1 as usize] += 1;
        if pair == current {
            run += 1;
        } else {
            flush(current, run);
            current = pair;
            run = 1;
        }
    }
    flush(current, run);

    // Best IoU per true object, and the candidate matches (IoU ≥ 0.5, exact in integers).
    let mut best_iou = vec![0.0f64; n_true];
    let mut ties: Vec<(u32, u32)> = Vec::new();
    let mut true_matched = vec![false; n_true];
    let mut pred_matched = vec![false; n_pred];
    let mut tp = 0usize;
    for (&(t, p), &inter) in &intersection {
        let union = true_area[t as usize] + pred_area[p as usize] - inter;
        let iou = inter as f64 / union as f64;
        if iou > best_iou[t as usize] {
            best_iou[t as usize] = iou;
        }
        if 2 * inter > union {
            // Unique: both objects cover more than half of their union.
            true_matched[t as usize] = true;
            pred_matched[p as usize] = true;
            tp += 1;
        } else if 2 * inter == union {
            ties.push((t, p));
        }
    }
    // IoU exactly 0.5: one to one, in label order (HashMap order is not deterministic).
    ties.sort_unstable_by_key(|&(t, p)| (true_index.labels[t as usize], pred_index.labels[p as usize]));
    for (t, p) in ties {
        if !true_matched[t as usize] && !pred_matched[p as usize] {
            true_matched[t as usize] = true;
            pred_matched[p as usize] = true;
            tp += 1;
        }
    }
    let (true_count, pred_count) = (true_index.object_count(), pred_index.object_count());
    let iou_sum: f64 = best_iou[1..].iter().sum();
    Ok(MaskScore::from_counts(
        tp,
        pred_count - tp,
        true_count - tp,
        iou_sum,
        true_count,
    ))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use proptest::prelude::*;

    use super::*;

    fn image(width: u32, rows: &[&[u32]]) -> LabelImage {
        let v: Vec<u32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
        LabelImage::from_vec(width, rows.len() as u32, v).unwrap()
    }

    #[test]
    fn perfect_prediction_scores_one() {
        let t = image(4, &[&[1, 1, 0, 2], &[1, 1, 0, 2], &[0, 0, 0, 2]]);
        let s = score_masks(&t, &t).unwrap();
        assert_eq!((s.ap50, s.precision, s.recall, s.mean_iou), (1.0, 1.0, 1.0, 1.0));
        assert_eq!((s.true_count, s.pred_count, s.true_positives), (2, 2, 2));
    }

    #[test]
    fn hand_built_case_with_a_miss_a_false_positive_and_a_poor_overlap() {
        // Truth: A (4 px, label 1), B (3 px, label 2), C (2 px, label 3).
        let truth = image(
            6,
            &[&[1, 1, 0, 2, 2, 2], &[1, 1, 0, 0, 0, 0], &[0, 0, 0, 0, 3, 3]],
        );
        // Prediction: A exactly (id 7), B only one pixel (id 8: IoU 1/3), a spurious object (id 9),
        // nothing on C.
        let pred = image(
            6,
            &[&[7, 7, 0, 8, 0, 0], &[7, 7, 9, 0, 0, 0], &[0, 0, 0, 0, 0, 0]],
        );
        let s = score_masks(&pred, &truth).unwrap();
        assert_eq!(
            (s.true_positives, s.false_positives, s.false_negatives),
            (1, 2, 2)
        );
        assert!((s.ap50 - 1.0 / 5.0).abs() < 1e-12);
        assert!((s.precision - 1.0 / 3.0).abs() < 1e-12);
        assert!((s.recall - 1.0 / 3.0).abs() < 1e-12);
        // Best IoUs: A 1, B 1/3, C 0.
        assert!((s.mean_iou - (1.0 + 1.0 / 3.0) / 3.0).abs() < 1e-12);
    }

    #[test]
    fn iou_of_exactly_one_half_matches_once() {
        // Truth: one object of 2 px; prediction: two 1-px objects, each at IoU exactly 1/2.
        let truth = image(2, &[&[5, 5]]);
        let pred = image(2, &[&[1, 2]]);
        let s = score_masks(&pred, &truth).unwrap();
        assert_eq!(
            (s.true_positives, s.false_positives, s.false_negatives),
            (1, 1, 0)
        );
        assert!((s.mean_iou - 0.5).abs() < 1e-12);
        // Just below one half (2 of 5 px in the union... here 1 of 3) does not match.
        let truth = image(3, &[&[5, 5, 0]]);
        let pred = image(3, &[&[0, 1, 1]]);
        let s = score_masks(&pred, &truth).unwrap();
        assert_eq!(
            (s.true_positives, s.false_positives, s.false_negatives),
            (0, 1, 1)
        );
    }

    #[test]
    fn merged_prediction_matches_at_most_one_object() {
        // Two true objects of 3 and 1 px, one prediction covering both: IoU 3/4 and 1/4.
        let truth = image(4, &[&[1, 1, 1, 2]]);
        let pred = image(4, &[&[4, 4, 4, 4]]);
        let s = score_masks(&pred, &truth).unwrap();
        assert_eq!(
            (s.true_positives, s.false_positives, s.false_negatives),
            (1, 0, 1)
        );
        assert!((s.ap50 - 0.5).abs() < 1e-12);
    }

    #[test]
    fn empty_images_and_large_labels() {
        let empty = LabelImage::zeros(3, 2).unwrap();
        let s = score_masks(&empty, &empty).unwrap();
        assert_eq!((s.ap50, s.precision, s.recall, s.mean_iou), (1.0, 1.0, 1.0, 1.0));
        let one = image(3, &[&[0, 4_000_000_000, 0], &[0, 0, 0]]);
        let s = score_masks(&empty, &one).unwrap();
        assert_eq!((s.ap50, s.precision, s.recall, s.mean_iou), (0.0, 0.0, 0.0, 0.0));
        let s = score_masks(&one, &empty).unwrap();
        assert_eq!((s.ap50, s.false_positives, s.true_count), (0.0, 1, 0));
        assert_eq!(score_masks(&one, &one).unwrap().ap50, 1.0);
    }

    #[test]
    fn size_mismatch_is_an_error_naming_both_sizes() {
        let a = LabelImage::zeros(3, 2).unwrap();
        let b = LabelImage::zeros(2, 3).unwrap();
        let e = score_masks(&a, &b).unwrap_err();
        assert_eq!(
            e,
            SegmentError::SizeMismatch {
                pred_width: 3,
                pred_height: 2,
                truth_width: 2,
                truth_height: 3
            }
        );
        assert!(e.to_string().contains("3x2") && e.to_string().contains("2x3"));
    }

    #[test]
    fn pooled_sums_the_counts() {
        let truth = image(4, &[&[1, 1, 1, 2]]);
        let merged = score_masks(&image(4, &[&[4, 4, 4, 4]]), &truth).unwrap();
        let perfect = score_masks(&truth, &truth).unwrap();
        let p = MaskScore::pooled([&merged, &perfect]);
        assert_eq!(
            (p.true_positives, p.false_positives, p.false_negatives),
            (3, 0, 1)
        );
        assert!((p.ap50 - 0.75).abs() < 1e-12);
        assert!((p.mean_iou - (0.75 + 0.25 + 2.0) / 4.0).abs() < 1e-12);
    }

    /// A random small label image (ids 0..6, blocky so objects have several pixels).
    fn labels_strategy() -> impl Strategy<Value = LabelImage> {
        (2u32..20, 2u32..20).prop_flat_map(|(w, h)| {
            let cells = (w.div_ceil(2) * h.div_ceil(2)) as usize;
            proptest::collection::vec(0u32..6, cells).prop_map(move |blocks| {
                let bw = w.div_ceil(2);
                let v = (0..w * h)
                    .map(|i| blocks[((i / w) / 2 * bw + (i % w) / 2) as usize])
                    .collect();
                LabelImage::from_vec(w, h, v).unwrap()
            })
        })
    }

    proptest! {
        #[test]
        fn a_labelling_against_itself_is_perfect(l in labels_strategy()) {
            let s = score_masks(&l, &l).unwrap();
            prop_assert_eq!(s.ap50, 1.0);
            prop_assert_eq!(s.mean_iou, 1.0);
            prop_assert_eq!(s.false_positives + s.false_negatives, 0);
        }

        #[test]
        fn permuting_ids_changes_no_score(
            pred in labels_strategy(),
            shift in 0u32..3,
            perm in Just([0u32, 900, 17, 4_000_000_001, 3, 256]).prop_shuffle(),
        ) {
            // The truth: the prediction with its blocks shifted, so the scores are not trivial.
            let (w, h) = (pred.width(), pred.height());
            let truth: Vec<u32> = (0..w * h)
                .map(|i| pred.get((i % w + shift) % w, i / w).unwrap())
                .collect();
            let truth = LabelImage::from_vec(w, h, truth).unwrap();
            // Background stays 0; the other ids 1..6 go to distinct non-zero ids.
            let nonzero: Vec<u32> = perm.iter().copied().filter(|&x| x != 0).collect();
            let relabel = |l: &LabelImage| {
                let v = l.as_slice().iter().map(|&x| if x == 0 { 0 } else { nonzero[x as usize - 1] }).collect();
                LabelImage::from_vec(l.width(), l.height(), v).unwrap()
            };
            let a = score_masks(&pred, &truth).unwrap();
            prop_assert_eq!(a, score_masks(&relabel(&pred), &truth).unwrap());
            prop_assert_eq!(a, score_masks(&pred, &relabel(&truth)).unwrap());
            prop_assert_eq!(score_masks(&truth, &pred).unwrap().ap50, a.ap50);
        }
    }
}
