"""Session 26's measurement of the finer grid levels' padding (run from the repository root).

    python benchmarks/results/complete_latency_ab/s26_scripts/batch_padding.py [--time]

Builds 16 apple bench scenes (the first 6 easy, 6 normal and 4 hard ones), completes them in one
batch of 16 and counts the decoder queries per grid level: those evaluated, and what padding
every shape to the batch's widest band would have evaluated. ``--time``: also the wall seconds
per object at batch 1 / 4 / 16, best of 3 interleaved rounds, with the per-stage timings (run it
once with each version of ``services/complete/inference.py`` for an A/B).
"""

from __future__ import annotations

import argparse
import time

import torch

import services.complete.inference as inf
from benchmarks.complete import BASE_SEED, LEVELS, bench_observation, observed_points
from scgrasp.errors import ScgraspError
from scgrasp.objects import CATEGORIES
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry
from services.executor.config import ExecutorConfig
from services.executor.core import Executor, ResetSpec


def observations(category: str, per_level: int = 6) -> list[inf.Observation]:
    ex = Executor(ExecutorConfig(split="test"))
    ex.warm_up()
    out = []
    for li, level in enumerate(LEVELS):
        for k in range(per_level):
            seed = BASE_SEED + 10_000 * li + 1_000 * CATEGORIES.index(category) + k
            try:
                ex.reset(ResetSpec(seed, clutter=level, target_category=category))
            except ScgraspError:
                continue
            cap = ex.capture()
            target = next(o for o in cap.objects if o.is_target)
            pts = observed_points(cap, target.segmentation_id)
            if len(pts) >= 32:
                out.append(bench_observation(cap, pts, seed))
    return out[:16]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--time", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(1)
    comp = ModelRegistry(DEFAULT_CHECKPOINTS, max_loaded=1).get("apple")
    obs = observations("apple")
    calls = []
    real = inf.batched_grid_sdf

    def counting(model, planes, g, n, idx, *args, **kw):
        calls.append((n, idx.shape[0], idx.shape[1]))
        return real(model, planes, g, n, idx, *args, **kw)

    inf.batched_grid_sdf = counting
    comp.complete(obs)
    inf.batched_grid_sdf = real
    for n in sorted({c[0] for c in calls}):
        v = [(k, m) for nn, k, m in calls if nn == n]
        used = sum(k * m for k, m in v)
        line = f"{n}^3: {len(v)} calls, {used} queries"
        if n > 17 and len(v) == len(obs):  # one call per shape: the padded count for comparison
            padded = len(v) * max(m for _, m in v)
            line += f"; padded to the widest band: {padded} ({padded / used:.2f}x)"
        print(line)
    if not a.time:
        return
    best: dict[int, tuple[float, dict]] = {}
    for r in range(3):
        for b in (1, 4, 16) if r % 2 == 0 else (16, 4, 1):
            t0, stages = time.perf_counter(), {}
            for i in range(0, 16, b):
                for res in comp.complete(obs[i : i + b]):
                    for k, s in res.timings.items():
                        stages[k] = stages.get(k, 0.0) + s
            per = (time.perf_counter() - t0) / 16
            if b not in best or per < best[b][0]:
                best[b] = (per, {k: round(s / 16 * 1e3, 1) for k, s in stages.items()})
    for b, (per, stages) in sorted(best.items()):
        print(f"batch {b}: {per * 1e3:.1f} ms per object; stages (ms) {stages}")


if __name__ == "__main__":
    main()
