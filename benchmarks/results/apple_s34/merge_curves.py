"""The taken checkpoint's curve and summary: the committed SDF and VAE rows, this run's diffusion
rows (the replaced diffusion stage's rows are dropped, as in session 33).

    PYTHONPATH=. python benchmarks/results/apple_s34/merge_curves.py COMMITTED_DIR RUN_DIR OUT_DIR
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from services.complete.train import plot_curves


def main(committed: str, run: str, out: str, category: str = "apple") -> None:
    c, r, o = Path(committed), Path(run), Path(out)
    with (c / f"{category}.loss.csv").open() as f:
        old = [x for x in csv.DictReader(f) if x["stage"] in ("sdf", "vae")]
    with (r / f"{category}.loss.csv").open() as f:
        reader = csv.DictReader(f)
        fields, new = reader.fieldnames, [x for x in reader if x["stage"] == "diffusion"]
    with (o / f"{category}.loss.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(old + new)
    summary = json.loads((c / f"{category}.summary.json").read_text())
    summary.update(json.loads((r / f"{category}.summary.json").read_text()))
    (o / f"{category}.summary.json").write_text(json.dumps(summary, indent=1))
    plot_curves(o / f"{category}.loss.csv", o / f"{category}.loss.png", category)


if __name__ == "__main__":
    main(*sys.argv[1:])
