#!/usr/bin/env python3
"""Reference values for mm-deform's stats.rs (regularised incomplete beta, Student t), from SciPy.

Usage: /tmp/basevenv/bin/python crates/mm-deform/tests/data/scipy_stats_reference.py
Writes scipy_stats.json beside this file; tests/stats_matches_scipy.rs reads it.
"""
import json
import os

import scipy
from scipy import special, stats

BETA = [(0.5, 0.5, 0.3), (2.0, 3.0, 0.4), (38.5, 0.5, 0.97), (0.1, 10.0, 0.01), (150.0, 0.5, 0.999),
        (5.0, 5.0, 0.5), (1.0, 1.0, 0.25), (40.0, 60.0, 0.45), (0.5, 38.5, 0.2), (1e-3, 2.0, 0.5)]
T = [(0.0, 3.0), (1.0, 1.0), (-2.5, 5.0), (24.009, 78.0), (1.7655, 77.0), (8.147, 78.0), (-0.3, 1000.0),
     (4.24, 9.0), (0.1, 0.5)]
Q = [(0.975, 78.0), (0.975, 9.0), (0.025, 3.0), (0.995, 1.0), (0.6, 200.0)]

out = dict(
    scipy=scipy.__version__,
    betainc=[dict(a=a, b=b, x=x, value=float(special.betainc(a, b, x))) for a, b, x in BETA],
    t_cdf=[dict(t=t, dof=v, value=float(stats.t.cdf(t, v)), two_sided=float(2 * stats.t.sf(abs(t), v)))
           for t, v in T],
    t_ppf=[dict(p=p, dof=v, value=float(stats.t.ppf(p, v))) for p, v in Q],
)
with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "scipy_stats.json"), "w") as f:
    json.dump(out, f, indent=1)
