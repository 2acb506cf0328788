#!/usr/bin/env python3
"""scikit-image reference for mm-deform's scikit-image-compatible Snake.

Runs the benchmark's snake (shared/bench/baseline_cv.py `run_embryo_ops`) on the benchmark's
400x400 embryo frame and writes the fixture crates/mm-deform/tests/data/snake_skimage.json,
plus a copy of the frame (embryo_400x400.png), so the Rust test needs neither Python nor the
benchmark inputs.

Usage:  /tmp/basevenv/bin/python scripts/snake_reference.py [INPUT_DIR]

INPUT_DIR defaults to /tmp/bench-inputs (made by `bash shared/bench/run_all.sh --only snake`;
the frame is deterministic, fixed seed in make_inputs.py). Besides the converged snake, the
fixture holds a 100-iteration run (no convergence test) and the intermediate fields at a few
pixels and points (gaussian, sobel, spline derivatives) so a mismatch can be located.
"""
import json
import os
import shutil
import sys

import numpy as np
import skimage
from scipy.interpolate import RectBivariateSpline
from skimage.filters import gaussian, sobel
from skimage.io import imread
from skimage.segmentation import active_contour

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "crates", "mm-deform", "tests", "data")
SRC = sys.argv[1] if len(sys.argv) > 1 else "/tmp/bench-inputs"
PARAMS = dict(alpha=0.01, beta=0.1, gamma=0.01, w_line=0.0, w_edge=1.0, max_px_move=1.0)
N_POINTS = 100
INIT_MARGIN_PX = 20.0
FIXED_ITERS = 100


def main():
    man = json.load(open(os.path.join(SRC, "manifest.json")))["embryo"]
    frame = os.path.join(SRC, man["file"])
    img = imread(frame)
    assert img.dtype == np.uint8 and img.ndim == 2, (img.dtype, img.shape)
    cx, cy, r = man["center"][0], man["center"][1], man["radius"]
    smooth = gaussian(img, sigma=2, preserve_range=False)
    s = np.linspace(0, 2 * np.pi, N_POINTS, endpoint=False)
    init = np.stack([cy + (r + INIT_MARGIN_PX) * np.sin(s), cx + (r + INIT_MARGIN_PX) * np.cos(s)], axis=1)

    converged = active_contour(smooth, init, max_num_iter=2500, convergence=0.1, **PARAMS)
    fixed = active_contour(smooth, init, max_num_iter=FIXED_ITERS, convergence=0.0, **PARAMS)
    iterations = None
    for k in range(11, 2501, 11):  # the convergence test fires at i = 10, 21, 32, ...
        if np.array_equal(active_contour(smooth, init, max_num_iter=k, convergence=0.0, **PARAMS), converged):
            iterations = k
            break

    edge = sobel(smooth)
    intp = RectBivariateSpline(np.arange(img.shape[1]), np.arange(img.shape[0]), edge.T, kx=2, ky=2, s=0)
    probe_px = [(0, 0), (5, 17), (199, 63), (399, 399), (250, 320)]  # (x, y)
    probe_pts = [(0.0, 0.0), (61.25, 198.6), (180.3, 57.9), (338.5, 201.2), (398.7, 2.4)]  # (x, y)

    fixture = dict(
        source="shared/bench/make_inputs.py make_embryo (fixed seed), via scripts/snake_reference.py",
        skimage=skimage.__version__,
        frame="embryo_400x400.png",
        width=int(img.shape[1]),
        height=int(img.shape[0]),
        sigma=2.0,
        params=PARAMS,
        init_rc=init.tolist(),
        converged_rc=converged.tolist(),
        converged_iterations=iterations,
        fixed_iterations=FIXED_ITERS,
        fixed_rc=fixed.tolist(),
        probes_px=[dict(x=x, y=y, gaussian=float(smooth[y, x]), sobel=float(edge[y, x])) for x, y in probe_px],
        probes_spline=[dict(x=x, y=y, fx=float(intp(x, y, dx=1, grid=False)), fy=float(intp(x, y, dy=1, grid=False)))
                       for x, y in probe_pts],
    )
    os.makedirs(OUT, exist_ok=True)
    with open(os.path.join(OUT, "snake_skimage.json"), "w") as f:
        json.dump(fixture, f, indent=1)
    shutil.copyfile(frame, os.path.join(OUT, "embryo_400x400.png"))
    print(f"wrote {OUT}/snake_skimage.json: {iterations} iterations to convergence")


if __name__ == "__main__":
    main()
