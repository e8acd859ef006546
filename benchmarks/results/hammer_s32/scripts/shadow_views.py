"""Shadow points as training sees them (a dataset's views) and as inference computes them (the
bench's normal hammer scenes): grey the true surface, blue the observed points, orange the
shadow points; top view (x, y) and side view (x, z) of each, canonical frame, metres.

    PYTHONPATH=. python benchmarks/results/hammer_s32/scripts/shadow_views.py DATA CKPT OUT.png
"""

from __future__ import annotations

import sys

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from benchmarks.complete import bench_observation, bench_scenes, bench_target
from scgrasp.geometry import transform_points
from scgrasp.objects import CATEGORIES
from services.complete.data import load_views, reframe_views
from services.complete.inference import Completer
from services.complete.model import load_checkpoint
from services.executor.core import Executor, ExecutorConfig


def draw(axs, truth, observed, shadow, title):
    for a, (i, j) in zip(axs, [(0, 1), (0, 2)], strict=True):
        a.scatter(truth[:, i], truth[:, j], s=1, c="0.7")
        a.scatter(shadow[:, i], shadow[:, j], s=2, c="orange")
        a.scatter(observed[:, i], observed[:, j], s=1, c="b")
        a.set_aspect("equal")
        a.set_title(title, fontsize=9)


def main(data: str, ckpt: str, out: str, n: int = 6) -> None:
    model, meta = load_checkpoint(ckpt)
    views = load_views(data)
    reframe_views(views, model.cfg.canonical_yaw)
    fig, axs = plt.subplots(4, n, figsize=(3.3 * n, 12))
    a = views.arrays
    for k, v in enumerate(np.linspace(0, len(views) - 1, n // 2).astype(int)):
        draw(
            [axs[0, 2 * k], axs[0, 2 * k + 1]],
            a["surface_points"][v],
            a["partial_points"][v],
            a["shadow_points"][v],
            f"training view {v} (occluder {int(a['occlusion_kind'][v])})",
        )
    completer = Completer(model, meta)
    ex = Executor(ExecutorConfig(split="test"))
    ex.warm_up()
    scenes = bench_scenes(ex, "normal", "hammer", n + n // 2, list(CATEGORIES))
    for k, seed in enumerate(scenes):
        cap, _, gt, obs_pts = bench_target(ex, seed)
        item = completer._prepare(bench_observation(cap, obs_pts, seed))
        can_w = np.linalg.inv(item.world_from_canonical)
        row, col = 1 + k // (n // 2), 2 * (k % (n // 2))
        draw(
            [axs[row, col], axs[row, col + 1]],
            transform_points(can_w, gt),
            item.partial,
            item.shadow,
            f"bench scene {seed}",
        )
    fig.tight_layout()
    fig.savefig(out, dpi=60)


if __name__ == "__main__":
    main(*sys.argv[1:4])
