"""How much the hypothesis ranking loses: every hypothesis of each bench scene completed as if
it had been chosen, against the one the ranking chose.

    python tools/hypothesis_oracle.py --category hammer --levels normal --per-category 10 \
        [--hypotheses 8] [--checkpoints DIR] --out benchmarks/results/X/oracle.json

The scenes are ``benchmarks.complete``'s (the same seeds, observed points and scene depth).
Each hypothesis k goes through the service's whole pipeline (refinement, grid, mesh, ICP) with
the ranking's choice overridden to k; its Chamfer and F@5 are ``benchmarks.complete``'s. The
output lists per scene the ranking's scores and each hypothesis' Chamfer, and per level the mean
Chamfer of the chosen, the best (the oracle) and the median hypothesis.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np

from benchmarks.complete import (
    bench_observation,
    bench_scenes,
    bench_target,
    chamfer_fscore,
    completion_points,
    valid_mesh,
)
from services.complete.inference import Completer
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry
from services.executor.config import ExecutorConfig
from services.executor.core import Executor

log = logging.getLogger("oracle")


class ForcedChoice(Completer):
    """A Completer whose ranking still runs (scores, seen-empty grids) but whose choice is
    ``force`` (when not None)."""

    force: int | None = None

    def _score(self, items, planes, g):
        out = super()._score(items, planes, g)
        if self.force is not None:
            for sc in out:
                for h in sc:
                    h.chosen = False
                sc[self.force].chosen = True
        return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--category", required=True)
    ap.add_argument("--levels", default="normal")
    ap.add_argument("--per-category", type=int, default=10)
    ap.add_argument("--hypotheses", type=int, default=4)
    ap.add_argument("--checkpoints", default=str(DEFAULT_CHECKPOINTS))
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    import torch

    torch.set_num_threads(1)
    base = ModelRegistry(a.checkpoints, max_loaded=1).get(a.category)
    comp = ForcedChoice(base.model, base.metadata, base.config)
    ex = Executor(ExecutorConfig(split="test"))
    ex.warm_up()
    scenes = []
    for level in a.levels.split(","):
        for seed in bench_scenes(ex, level, a.category, a.per_category):
            cap, target, gt_pts, obs_pts = bench_target(ex, seed)
            if len(obs_pts) < 32:
                continue
            obs = bench_observation(cap, obs_pts, seed, a.hypotheses)
            row = {"level": level, "seed": seed, "visible_fraction": target.visible_fraction}
            t0 = time.perf_counter()
            comp.force = None
            res = comp.complete([obs])[0]
            row["chosen"] = next(i for i, h in enumerate(res.hypotheses) if h.chosen)
            row["scores"] = [h.score for h in res.hypotheses]
            row["surface_error_mm"] = [1e3 * h.surface_error_m for h in res.hypotheses]
            row["free_violation"] = [h.free_space_violation for h in res.hypotheses]
            row["seen_empty"] = [h.seen_empty_fraction for h in res.hypotheses]
            cds, fs = [], []
            for h in range(a.hypotheses):
                comp.force = h
                r = comp.complete([obs])[0]
                if not valid_mesh(r.vertices, r.faces):
                    cds.append(None)
                    fs.append(None)
                    continue
                cd, f = chamfer_fscore(completion_points(r.vertices, r.faces, seed), gt_pts)
                cds.append(cd)
                fs.append(f)
            row["chamfer_mm"], row["fscore_5mm"] = cds, fs
            log.info(
                "%s %d: chosen %d cd %s (%.1fs)",
                level,
                seed,
                row["chosen"],
                [round(c, 2) if c is not None else None for c in cds],
                time.perf_counter() - t0,
            )
            scenes.append(row)
    summary = {}
    for level in a.levels.split(","):
        rows = [r for r in scenes if r["level"] == level]
        ok = [r for r in rows if None not in r["chamfer_mm"]]
        summary[level] = {
            "scenes": len(rows),
            "chosen_mm": float(np.mean([r["chamfer_mm"][r["chosen"]] for r in ok])),
            "oracle_mm": float(np.mean([min(r["chamfer_mm"]) for r in ok])),
            "median_hypothesis_mm": float(np.mean([np.median(r["chamfer_mm"]) for r in ok])),
            "chosen_f": float(np.mean([r["fscore_5mm"][r["chosen"]] for r in ok])),
            "oracle_f": float(np.mean([max(r["fscore_5mm"]) for r in ok])),
        }
    out = {
        "category": a.category,
        "checkpoints": a.checkpoints,
        "hypotheses": a.hypotheses,
        "summary": summary,
        "scenes": scenes,
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
