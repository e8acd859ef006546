"""Visible fraction per occluder kind of datasets' views (the README's table).

python benchmarks/results/hammer_s33/scripts/visible_by_kind.py DATA [DATA ...]
"""

from __future__ import annotations

import glob
import sys

import numpy as np

KINDS = ("none", "box", "cylinder", "cut")


def main(folders: list[str]) -> None:
    for d in folders:
        vf, kind = [], []
        for f in sorted(glob.glob(f"{d}/*.npz")):
            z = np.load(f)
            vf += list(z["visible_fraction"])
            kind += list(z["occlusion_kind"])
        vf, kind = np.asarray(vf), np.asarray(kind)
        normal = np.mean((vf > 0.4) & (vf <= 0.7))
        print(
            f"{d}: {len(vf)} views, mean {vf.mean():.3f}, in (0.4, 0.7] {normal:.2f}, "
            f"<= 0.4 {np.mean(vf <= 0.4):.2f}"
        )
        for k, name in enumerate(KINDS):
            s = vf[kind == k]
            if len(s):
                q = " / ".join(f"{x:.2f}" for x in np.percentile(s, [10, 25, 50, 75, 90]))
                print(f"  {name:9s} {len(s):5d} views  p10/p25/p50/p75/p90 {q}")


if __name__ == "__main__":
    main(sys.argv[1:])
