"""Offline rankings over ``oracle.py``'s single-hypothesis completions: for each scene, choose
among its first n singles by a key and report the mean Chamfer (mm) and F@5 of the choices.

    python benchmarks/results/hammer_s31/scripts/rank.py oracle_a.json [oracle_b.json ...]
"""

import json
import math
import sys
from pathlib import Path

import numpy as np


def main() -> None:
    rows = [r for p in sys.argv[1:] for r in json.loads(Path(p).read_text())]
    ch = np.mean([r["chosen"]["ch"] for r in rows])
    f = np.mean([r["chosen"]["f"] for r in rows])
    print(f"{len(rows)} scenes; the service's choice of 4: {ch:.3f} mm, F@5 {f:.3f}")
    keys = {
        "oracle (least Chamfer)": lambda x: x["ch"],
        "oracle (best F@5)": lambda x: -x["f"],
        "service score": lambda x: -x["score"],
        "surface error alone": lambda x: x["se"],
        "free-space violation alone": lambda x: x["fv"],
        "seen-empty fraction alone": lambda x: x["sef"],
        "observed points to the final mesh": lambda x: x["obsfit"],
    }
    for ss, fs, es in [(0.002, 0.1, 0.1), (0.005, 0.1, 0.1), (0.003, 0.05, 0.1), (0.003, 0.2, 0.1)]:
        keys[f"se/{ss} + fv/{fs} + sef/{es}"] = lambda x, ss=ss, fs=fs, es=es: (
            x["se"] / ss + x["fv"] / fs + x["sef"] / es
        )
    for w in (1.0, 2.0):
        keys[f"obsfit (mm) - {w} log score"] = lambda x, w=w: x["obsfit"] - w * math.log(x["score"])
    print("| choice | of 4: Chamfer mm | F@5 | of 8: Chamfer mm | F@5 |")
    print("|---|---|---|---|---|")
    for name, key in keys.items():
        cells = []
        for n in (4, 8):
            picks = [min(r["singles"][:n], key=key) for r in rows]
            cells += [
                f"{np.mean([p['ch'] for p in picks]):.3f}",
                f"{np.mean([p['f'] for p in picks]):.3f}",
            ]
        print(f"| {name} | " + " | ".join(cells) + " |")
    single = [r["singles"][0] for r in rows]
    print(
        f"one hypothesis: {np.mean([s['ch'] for s in single]):.3f} mm, F@5 "
        f"{np.mean([s['f'] for s in single]):.3f}"
    )


if __name__ == "__main__":
    main()
