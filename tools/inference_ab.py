"""Inference settings A/B: the same bench scenes completed under several ``InferenceConfig``
variants, scene by scene.

    python tools/inference_ab.py --category hammer --level normal --per-category 30 \
        --variants '{"base": {}, "refine5": {"refine_steps": 5}}' \
        [--checkpoints DIR] --out benchmarks/results/X/ab_hammer.json

The scenes, observed points, scene depth and metrics are ``benchmarks.complete``'s (the same
seeds: a variant's row equals the bench's row under that setting). Each variant is a dict of
``InferenceConfig`` fields; the key ``hypotheses`` sets the request's hypothesis count instead.
Every variant completes the same capture, so the comparison is paired: the output has each
scene's Chamfer and F@5 per variant and, per variant, the mean, the median, and in how many
scenes it beats or loses to the first variant (by more than 0.001 mm).
"""

from __future__ import annotations

import argparse
import dataclasses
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

log = logging.getLogger("inference_ab")


def summarise(rows: list[dict], names: list[str]) -> dict:
    """Per variant: mean and median Chamfer and F@5 over the scenes every variant meshed, and the
    scenes where it beats / loses to the first variant."""
    ok = [r for r in rows if all(r[k] is not None for k in names)]
    first = np.array([r[names[0]][0] for r in ok])
    out = {"scenes": len(rows), "scenes_all_meshed": len(ok)}
    for k in names:
        cd = np.array([r[k][0] for r in ok])
        out[k] = {
            "chamfer_mm": float(cd.mean()),
            "chamfer_median_mm": float(np.median(cd)),
            "fscore_5mm": float(np.mean([r[k][1] for r in ok])),
            "better": int((cd < first - 1e-3).sum()),
            "worse": int((cd > first + 1e-3).sum()),
            "failed": sum(r[k] is None for r in rows),
        }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--category", required=True)
    ap.add_argument("--level", default="normal")
    ap.add_argument("--per-category", type=int, default=30)
    ap.add_argument("--variants", required=True, help="JSON {name: {InferenceConfig field: v}}")
    ap.add_argument("--checkpoints", default=str(DEFAULT_CHECKPOINTS))
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    import torch

    torch.set_num_threads(1)
    variants = json.loads(a.variants)
    names = list(variants)
    base = ModelRegistry(a.checkpoints, max_loaded=1).get(a.category)
    comps = {}
    for k, v in variants.items():
        fields = {f: x for f, x in v.items() if f != "hypotheses"}
        comps[k] = Completer(base.model, base.metadata, dataclasses.replace(base.config, **fields))
    ex = Executor(ExecutorConfig(split="test"))
    ex.warm_up()
    rows = []
    for seed in bench_scenes(ex, a.level, a.category, a.per_category):
        cap, target, gt_pts, obs_pts = bench_target(ex, seed)
        if len(obs_pts) < 32:
            continue
        row = {"seed": seed, "object": target.name, "visible_fraction": target.visible_fraction}
        t0 = time.perf_counter()
        for k, comp in comps.items():
            obs = bench_observation(cap, obs_pts, seed, variants[k].get("hypotheses", 4))
            r = comp.complete([obs])[0]
            if not valid_mesh(r.vertices, r.faces):
                row[k] = None
                continue
            cd, f = chamfer_fscore(completion_points(r.vertices, r.faces, seed), gt_pts)
            row[k] = [cd, f]
        log.info(
            "%s %d: %s (%.1fs)",
            a.level,
            seed,
            {k: None if row[k] is None else round(row[k][0], 2) for k in names},
            time.perf_counter() - t0,
        )
        rows.append(row)
    summary = summarise(rows, names)
    out = {
        "category": a.category,
        "level": a.level,
        "checkpoints": a.checkpoints,
        "variants": variants,
        "summary": summary,
        "rows": rows,
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
