#!/usr/bin/env python3
"""Baseline for mm-vision's nucleus segmenter: plain scikit-image Otsu + distance-transform
watershed on the eight DSB 2018 H&E tiles of crates/mm-vision/tests/data/dsb2018_he.

Usage:  python scripts/dsb2018_baseline.py [DATA_DIR]

Needs numpy, scipy and scikit-image (e.g. in a throw-away venv:
`python3 -m venv /tmp/segvenv && /tmp/segvenv/bin/pip install scikit-image`); none of them is a
dependency of the Rust code.

The baseline: grey = rgb2gray; nuclei = grey < threshold_otsu(grey); markers = peak_local_max of
the Euclidean distance transform (min_distance=5, one set per connected component); watershed of
the negated distance inside the mask. No parameter was tuned.

Scores use the definitions of mm_vision::segment::score (and the DSB 2018 / Cellpose average
precision): a true and a predicted object match when IoU >= 0.5 (exactly: 2*|t & p| >= |t | p|),
one to one; AP@0.5 = TP / (TP + FP + FN); pooled sums the counts over the tiles; mean IoU is the
mean over true objects of the best IoU with any prediction.

Measured (2026-12-14, scikit-image 0.26.0, scipy 1.17.1): pooled AP@0.5 0.293, precision 0.361,
recall 0.610, mean IoU 0.559; per tile 0.321 0.391 0.433 0.068 0.209 0.076 0.460 0.400.
"""

import pathlib
import sys

import numpy as np
from scipy import ndimage as ndi
from skimage import color, feature, filters, io, measure, segmentation

TILES = ["15039b3a", "2dd3356f", "3b070948", "4193474b", "6d327ab4", "87ea7289", "c0f17283", "f7e5dcfc"]


def baseline(rgb):
    grey = color.rgb2gray(rgb)
    mask = grey < filters.threshold_otsu(grey)
    distance = ndi.distance_transform_edt(mask)
    peaks = feature.peak_local_max(distance, min_distance=5, labels=measure.label(mask))
    markers = np.zeros(distance.shape, dtype=np.int64)
    markers[tuple(peaks.T)] = np.arange(1, len(peaks) + 1)
    return segmentation.watershed(-distance, markers, mask=mask)


def score(pred, truth):
    """(tp, fp, fn, sum of best IoU over true objects, true objects)."""
    _, pred = np.unique(pred, return_inverse=True)
    _, truth = np.unique(truth, return_inverse=True)
    pred, truth = pred.reshape(-1), truth.reshape(-1)
    n_pred, n_true = pred.max() + 1, truth.max() + 1
    inter = np.bincount(truth * n_pred + pred, minlength=n_true * n_pred).reshape(n_true, n_pred)
    area_true, area_pred = inter.sum(1), inter.sum(0)
    inter = inter[1:, 1:]  # background is label 0 in both (np.unique sorts it first)
    union = area_true[1:, None] + area_pred[None, 1:] - inter
    iou = np.where(union > 0, inter / np.maximum(union, 1), 0.0)
    t_matched = np.zeros(n_true - 1, bool)
    p_matched = np.zeros(n_pred - 1, bool)
    above = 2 * inter > union  # unique matches
    t_matched |= above.any(1)
    p_matched |= above.any(0)
    tp = int(above.sum())
    for t, p in zip(*np.nonzero((2 * inter == union) & (inter > 0))):  # IoU exactly 0.5
        if not t_matched[t] and not p_matched[p]:
            t_matched[t] = p_matched[p] = True
            tp += 1
    best = iou.max(1) if iou.shape[1] else np.zeros(n_true - 1)
    return tp, (n_pred - 1) - tp, (n_true - 1) - tp, float(best.sum()), n_true - 1


def main():
    root = pathlib.Path(__file__).resolve().parent.parent
    data = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else root / "crates/mm-vision/tests/data/dsb2018_he"
    totals = np.zeros(5)
    for tile in TILES:
        rgb = io.imread(data / f"{tile}.png")[..., :3]
        truth = io.imread(data / f"{tile}_labels.png").astype(np.int64)
        tp, fp, fn, iou_sum, n_true = score(baseline(rgb), truth)
        totals += (tp, fp, fn, iou_sum, n_true)
        print(f"{tile}: ap50 {tp / max(tp + fp + fn, 1):.3f} precision {tp / max(tp + fp, 1):.3f} "
              f"recall {tp / max(tp + fn, 1):.3f} mean_iou {iou_sum / max(n_true, 1):.3f} "
              f"(tp {tp} fp {fp} fn {fn})")
    tp, fp, fn, iou_sum, n_true = totals
    print(f"pooled: ap50 {tp / (tp + fp + fn):.3f} precision {tp / (tp + fp):.3f} "
          f"recall {tp / (tp + fn):.3f} mean_iou {iou_sum / n_true:.3f}")


if __name__ == "__main__":
    main()
