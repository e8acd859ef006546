"""Session 31's oracle: how good could the choice among hypotheses be?

For each of the bench's normal-clutter scenes of a category (the bench's scenes and
observations, ``benchmarks.complete``), complete once as the bench does (4 hypotheses, the
ranking's choice), then ``singles`` more times with one hypothesis each (seeds seed * 100 + j):
each single is what the pipeline returns if that hypothesis is chosen (refined, carved, aligned).
Every single keeps its ranking terms (surface error, free-space violation, seen-empty fraction,
score) and its Chamfer / precision / recall / F@5 against the ground truth, so that other
rankings can be tried offline (``rank.py``).

    PYTHONPATH=. python benchmarks/results/hammer_s31/scripts/oracle.py hammer 30 OUT.json \
        [--singles 8] [--first 0] [--checkpoints DIR]
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from benchmarks.complete import (
    bench_observation,
    bench_scenes,
    bench_target,
    completion_points,
)
from services.complete.inference import InferenceConfig
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry
from services.executor.config import ExecutorConfig
from services.executor.core import Executor

TAU = 0.005


def metrics(pred: np.ndarray, gt: np.ndarray) -> dict:
    """The bench's Chamfer (mm) and F@5 with its precision and recall."""
    d_pg = cKDTree(gt).query(pred)[0]
    d_gp = cKDTree(pred).query(gt)[0]
    p, r = float((d_pg < TAU).mean()), float((d_gp < TAU).mean())
    return {
        "ch": float(500 * (d_pg.mean() + d_gp.mean())),
        "p": p,
        "r": r,
        "f": 2 * p * r / (p + r) if p + r else 0.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("category")
    ap.add_argument("scenes", type=int)
    ap.add_argument("out")
    ap.add_argument("--singles", type=int, default=8)
    ap.add_argument("--first", type=int, default=0, help="skip the bench's first N scenes")
    ap.add_argument("--checkpoints", default=str(DEFAULT_CHECKPOINTS))
    a = ap.parse_args()
    torch.set_num_threads(1)
    # every hypothesis' seen-empty term evaluated (the same choice as with pruning)
    registry = ModelRegistry(a.checkpoints, max_loaded=1, config=InferenceConfig(rank_prune=False))
    completer = registry.get(a.category)
    ex = Executor(ExecutorConfig(split="test"))
    ex.warm_up()
    rows = []
    for i, seed in enumerate(bench_scenes(ex, "normal", a.category, a.first + a.scenes)):
        if i < a.first:
            continue
        cap, target, gt, obs = bench_target(ex, seed)
        if len(obs) < 32:
            continue
        res = completer.complete([bench_observation(cap, obs, seed, 4, 4)])[0]
        row = {
            "seed": seed,
            "object": target.name,
            "chosen": metrics(completion_points(res.vertices, res.faces, seed), gt),
            "singles": [],
        }
        for j in range(a.singles):
            one = completer.complete([bench_observation(cap, obs, seed * 100 + j, 1, 4)])[0]
            pred = completion_points(one.vertices, one.faces, seed)
            h = one.hypotheses[0]
            m = metrics(pred, gt)
            m.update(
                score=h.score,
                se=h.surface_error_m,
                fv=h.free_space_violation,
                sef=h.seen_empty_fraction,
                # after refinement and alignment: mean distance of the observed points to it, mm
                obsfit=1e3 * float(cKDTree(pred).query(obs)[0].mean()),
            )
            row["singles"].append(m)
        rows.append(row)
        best = min(s["ch"] for s in row["singles"])
        print(f"{seed} {target.name} chosen {row['chosen']['ch']:.2f} best single {best:.2f}")
        Path(a.out).write_text(json.dumps(rows))


if __name__ == "__main__":
    main()
