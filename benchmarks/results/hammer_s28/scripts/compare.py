"""Paired comparison of two bench-complete runs (same scenes), by hammer head variant.

python benchmarks/results/hammer_s28/scripts/compare.py A/complete.json B/complete.json
"""

import json
import sys
from pathlib import Path

import numpy as np

from scgrasp.objects.families import drawn_variant

a, b = (json.loads(Path(p).read_text()) for p in sys.argv[1:3])
ra = {(r["level"], r["seed"]): r for r in a["rows"]}
rb = {(r["level"], r["seed"]): r for r in b["rows"]}
keys = sorted(set(ra) & set(rb))
by: dict = {}
for k in keys:
    v = (
        drawn_variant("hammer", int(ra[k]["object"].split("-")[1]))
        if ra[k]["category"] == "hammer"
        else ra[k]["category"]
    )
    by.setdefault(v, []).append(k)
    by.setdefault("all", []).append(k)
print(f"{'group':10s} {'n':>3s} {'A mm':>7s} {'B mm':>7s} {'A F':>6s} {'B F':>6s} better/worse")
for g, ks in sorted(by.items()):
    ca = np.array([ra[k]["chamfer_mm"] for k in ks])
    cb = np.array([rb[k]["chamfer_mm"] for k in ks])
    fa = np.mean([ra[k]["fscore_5mm"] for k in ks])
    fb = np.mean([rb[k]["fscore_5mm"] for k in ks])
    print(
        f"{g:10s} {len(ks):3d} {ca.mean():7.3f} {cb.mean():7.3f} {fa:6.3f} {fb:6.3f}"
        f" {int((cb < ca - 1e-6).sum())}/{int((cb > ca + 1e-6).sum())}"
    )
