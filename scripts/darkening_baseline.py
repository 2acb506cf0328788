# Usage: /tmp/basevenv/bin/python scripts/darkening_baseline.py (the bench venv of ../shared/bench).
# OpenCV/numpy counterpart of mm_vision::background::Darkening::push (5x5 Gaussian, leaky max,
# 255*(1 - G/B)), single thread, on a 1280x1024 and a 640x512 grey frame; prints medians.
import time, sys, numpy as np, cv2
cv2.setNumThreads(1)
rng = np.random.default_rng(7)
for (w, h) in [(1280, 1024), (640, 512)]:
    frames = [rng.integers(60, 220, (h, w), dtype=np.uint8) for _ in range(2)]
    b = cv2.GaussianBlur(frames[0], (5, 5), 0).astype(np.float32)
    keep = np.float32(1 - 1 / 1024)
    out = np.empty((h, w), np.uint8)
    times = []
    for k in range(400):
        t = time.perf_counter()
        g = cv2.GaussianBlur(frames[k & 1], (5, 5), 0).astype(np.float32)
        np.maximum(g, b * keep, out=b)
        d = 255.0 * (b - g) / np.maximum(b, 1e-6)
        np.clip(d + 0.5, 0, 255, out=d)
        out[:] = d
        times.append(time.perf_counter() - t)
    times.sort()
    print(f'{{"op": "darkening/blur5x5+leaky_max+ratio", "size": "{w}x{h}", "median_us": {1e6 * times[len(times) // 2]:.0f}}}')
