"""Paired Chamfer gain of run B over run A on their common scenes, with a bootstrap interval.

python benchmarks/results/hammer_s30/scripts/paired.py A/complete.json B/complete.json
"""

import json
import sys
from pathlib import Path

import numpy as np

a, b = (json.loads(Path(p).read_text()) for p in sys.argv[1:3])
ra = {(r["level"], r["seed"]): r for r in a["rows"]}
rb = {(r["level"], r["seed"]): r for r in b["rows"]}
keys = sorted(set(ra) & set(rb))
gain = np.array([ra[k]["chamfer_mm"] - rb[k]["chamfer_mm"] for k in keys])
rng = np.random.default_rng(0)
boot = gain[rng.integers(0, len(gain), (10000, len(gain)))].mean(1)
lo, hi = np.percentile(boot, [5, 95])
print(
    f"{len(keys)} scenes: gain {gain.mean():.3f} mm (A - B), bootstrap 90% [{lo:.3f}, {hi:.3f}];"
    f" B better in {int((gain > 1e-6).sum())}, worse in {int((gain < -1e-6).sum())}"
)
