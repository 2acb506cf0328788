#!/usr/bin/env python3
"""OpenCV reference fixtures for mm-vision's template matching (fixed seeds, deterministic).

Usage:  python scripts/make_vision_fixtures.py [OUT_DIR]
        (default OUT_DIR: crates/mm-vision/tests/data, relative to the repository root)

Needs numpy and opencv-python-headless (e.g. in a throw-away venv:
`python3 -m venv /tmp/fixvenv && /tmp/fixvenv/bin/pip install numpy opencv-python-headless`);
neither is a dependency of the Rust code, which only reads the files written here.

Writes into OUT_DIR:
  frame_<name>.pgm        160x120 8-bit grey frames (binary PGM, "P5"):
                            tissue   - band-limited texture, cells with dark membranes, a needle
                            flat     - smooth gradients with a constant patch and a black patch
                            noise    - uniform white noise
  tpl_<name>_<WxH>.pgm    templates, 15x13 and 32x32 per frame (cut from the frame, some with
                          added noise so no placement is a perfect copy)
  <frame>_<tpl>_<method>.f32
                          cv2.matchTemplate result, (W-w+1) x (H-h+1) little-endian float32,
                          row-major, for method ccoeff_normed (TM_CCOEFF_NORMED) and
                          sqdiff_normed (TM_SQDIFF_NORMED); see "Which OpenCV path" below
  manifest.csv            one line per map: frame,template,method,map_width,map_height,map
  README.md               licence (CC0) and how to regenerate

Pixel convention: pixel (row i, col j) has its centre at x=j, y=i. Sizes are WIDTHxHEIGHT.

Which OpenCV path: for 8-bit inputs OpenCV correlates in float32 (IPP or its own DFT) and then
subtracts the window-mean term, which cancels most of the value; in low-texture windows the
float32 rounding left over reaches several 1e-4 in TM_CCOEFF_NORMED (measured below and written
to README.md). The reference maps are therefore computed from the same integer samples passed as
float32 images with IPP off, the path where OpenCV's crossCorr works in float64; the scoring
(common_matchTemplate: normalisation, flat-window and clamping rules) is the same code for both.
"""
import csv
import os
import sys

import cv2
import numpy as np

W, H = 160, 120
SEED = 8101
METHODS = {"ccoeff_normed": cv2.TM_CCOEFF_NORMED, "sqdiff_normed": cv2.TM_SQDIFF_NORMED}
HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_OUT = os.path.join(HERE, "..", "crates", "mm-vision", "tests", "data")


def blur(img, sigma):
    return cv2.GaussianBlur(img, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)


def band_noise(rng, sigma):
    n = blur(rng.standard_normal((H, W)).astype(np.float32), sigma)
    return n / max(float(n.std()), 1e-6)


def to_u8(img):
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def frame_tissue(rng):
    """Bright-field tissue with cells and a dark needle whose tip is at (70.3, 64.6)."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    img = 165.0 - 20.0 * (((xx - 80) / 128) ** 2 + ((yy - 60) / 96) ** 2)
    img += 4.0 * band_noise(rng, 1.2) + 6.0 * band_noise(rng, 3.5) + 6.0 * band_noise(rng, 10.0)
    for _ in range(9):
        cx, cy = rng.uniform(0, W), rng.uniform(0, H)
        a = rng.uniform(8, 16)
        b = a * rng.uniform(0.6, 1.0)
        th = rng.uniform(0, np.pi)
        u = np.cos(th) * (xx - cx) + np.sin(th) * (yy - cy)
        v = -np.sin(th) * (xx - cx) + np.cos(th) * (yy - cy)
        d = (np.sqrt((u / a) ** 2 + (v / b) ** 2) - 1.0) * b
        img += 6.0 / (1.0 + np.exp(np.clip(d, -50, 50)))
        img -= rng.uniform(16, 28) * np.exp(-0.5 * (d / 1.1) ** 2)
        img -= 12.0 * np.exp(-0.5 * (u ** 2 + v ** 2) / (0.35 * b) ** 2)
    tip = (70.3, 64.6)
    ang = np.radians(155.0)
    dx, dy = np.cos(ang), np.sin(ang)
    rx, ry = xx - tip[0], yy - tip[1]
    s = -(rx * dx + ry * dy)
    t = np.abs(rx * dy - ry * dx)
    half = np.minimum(1.8 + np.maximum(s, 0) * np.tan(np.radians(6.0)), 20.0)
    sd = np.where(s >= 0, t - half, np.sqrt(rx * rx + ry * ry) - 1.8)
    alpha = np.clip(0.5 - sd / 1.6, 0.0, 1.0)
    img = img * (1 - alpha) + 40.0 * alpha + 14.0 * np.exp(-0.5 * ((sd - 1.6) / 1.0) ** 2) * (sd > 0)
    img = blur(img.astype(np.float32), 0.6) + rng.standard_normal((H, W)).astype(np.float32) * 1.5
    return to_u8(img)


def frame_flat(rng):
    """Smooth gradients; a constant patch (x 96..150, y 8..52) and a black patch (x 8..52,
    y 76..112), both larger than the 32x32 template, so some windows are exactly flat."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    img = 60.0 + 0.8 * xx + 0.5 * yy + 25.0 * np.sin(xx / 17.0) * np.cos(yy / 23.0)
    img += 3.0 * band_noise(rng, 6.0)
    img = to_u8(img)
    img[8:52, 96:150] = 140
    img[76:112, 8:52] = 0
    return img


def frame_noise(rng):
    return rng.integers(0, 256, (H, W), dtype=np.uint8)


def noisy_copy(rng, patch, sigma):
    return to_u8(patch.astype(np.float32) + rng.standard_normal(patch.shape).astype(np.float32) * sigma)


def write_pgm(path, img):
    h, w = img.shape
    with open(path, "wb") as f:
        f.write(f"P5\n{w} {h}\n255\n".encode("ascii"))
        f.write(np.ascontiguousarray(img, dtype=np.uint8).tobytes())


README = """# OpenCV reference fixtures for mm-vision template matching

Generated by `scripts/make_vision_fixtures.py` (fixed seed {seed}) with OpenCV {cv} and numpy {np}.
Licence: CC0 1.0 (public domain dedication); the images are synthetic, made by the script.

- `frame_*.pgm`: {w}x{h} 8-bit grey frames (binary PGM): `tissue` (texture, cells, a needle),
  `flat` (smooth gradients with a constant patch and a black patch, so some windows are exactly
  flat), `noise` (uniform white noise).
- `tpl_*.pgm`: 15x13 and 32x32 templates cut from the frames (some with added noise).
- `*.f32`: `cv2.matchTemplate` results, little-endian float32, row-major,
  `(W - w + 1) x (H - h + 1)`, for `TM_CCOEFF_NORMED` and `TM_SQDIFF_NORMED`, computed with
  `cv2.ipp.setUseIPP(False)` from float32 copies of the 8-bit images (same integer values): on that
  path OpenCV's correlation runs in float64, while for 8-bit input it runs in float32 and its
  `TM_CCOEFF_NORMED` loses precision in low-texture windows. Measured here, largest difference of
  OpenCV's default 8-bit path (IPP {ipp_default}) from the reference maps:

{deviations}
- `manifest.csv`: frame, template, method, map size and file of each result.

`crates/mm-vision/tests/opencv_compat.rs` compares mm-vision's score maps with these.

Regenerate (from the repository root):

```
python3 -m venv /tmp/fixvenv
/tmp/fixvenv/bin/pip install numpy opencv-python-headless
/tmp/fixvenv/bin/python scripts/make_vision_fixtures.py
```
"""


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else DEFAULT_OUT
    os.makedirs(out, exist_ok=True)
    cv2.setNumThreads(1)
    rng = np.random.default_rng(SEED)
    frames = {"tissue": frame_tissue(rng), "flat": frame_flat(rng), "noise": frame_noise(rng)}
    # (frame, size, top-left (x, y), noise sigma): where each template is cut.
    cuts = {
        "tissue": [((15, 13), (40, 30), 2.0), ((32, 32), (54, 49), 0.0)],
        "flat": [((15, 13), (88, 44), 0.0), ((32, 32), (20, 20), 2.5)],
        "noise": [((15, 13), (100, 70), 20.0), ((32, 32), (30, 40), 0.0)],
    }
    ipp_default = cv2.ipp.useIPP()
    rows = []
    deviations = []
    for name, img in frames.items():
        write_pgm(os.path.join(out, f"frame_{name}.pgm"), img)
        for (tw, th), (x, y), sigma in cuts[name]:
            tpl = img[y:y + th, x:x + tw]
            if sigma > 0:
                tpl = noisy_copy(rng, tpl, sigma)
            tpl_name = f"tpl_{name}_{tw}x{th}"
            write_pgm(os.path.join(out, tpl_name + ".pgm"), tpl)
            for mname, m in METHODS.items():
                cv2.ipp.setUseIPP(False)
                res = cv2.matchTemplate(img.astype(np.float32), tpl.astype(np.float32), m).astype("<f4")
                cv2.ipp.setUseIPP(ipp_default)
                default_path = cv2.matchTemplate(img, tpl, m)
                diff = np.abs(default_path - res)
                deviations.append(f"  - {name} {tw}x{th} {mname}: max {diff.max():.1e}, "
                                  f"{100.0 * (diff > 1e-4).mean():.1f}% of entries over 1e-4")
                fn = f"{name}_{tw}x{th}_{mname}.f32"
                with open(os.path.join(out, fn), "wb") as f:
                    f.write(res.tobytes())
                rows.append((f"frame_{name}.pgm", tpl_name + ".pgm", mname, res.shape[1], res.shape[0], fn))
    with open(os.path.join(out, "manifest.csv"), "w", newline="") as f:
        wr = csv.writer(f, lineterminator="\n")
        wr.writerow(["frame", "template", "method", "map_width", "map_height", "map"])
        wr.writerows(rows)
    with open(os.path.join(out, "README.md"), "w") as f:
        f.write(README.format(seed=SEED, cv=cv2.__version__, np=np.__version__, w=W, h=H,
                              ipp_default="on" if ipp_default else "off", deviations="\n".join(deviations)))
    total = sum(os.path.getsize(os.path.join(out, n)) for n in os.listdir(out))
    print(f"{len(rows)} maps written to {out} ({total / 1024:.0f} KiB)", file=sys.stderr)


if __name__ == "__main__":
    main()
