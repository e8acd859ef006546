"""Pictures of the bench's hammer completions in given normal-clutter scenes: per scene the top
view and two side views (world frame) of the ground truth (grey; orange where no completed
point lies within 5 mm), the completion (blue; purple where it is over 5 mm from the ground
truth) and the observed points (red). The F-score at 5 mm counts exactly the orange and purple
points.

    PYTHONPATH=. python benchmarks/results/hammer_s31/scripts/scenes.py 1015003,1015016 OUT.png
"""

import sys

import matplotlib
import torch
from scipy.spatial import cKDTree

from benchmarks.complete import bench_observation, bench_target, completion_points
from services.complete.inference import InferenceConfig
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry
from services.executor.config import ExecutorConfig
from services.executor.core import Executor, ResetSpec

matplotlib.use("Agg")
import matplotlib.pyplot as plt

TAU = 0.005


def main() -> None:
    seeds = [int(s) for s in sys.argv[1].split(",")]
    torch.set_num_threads(1)
    registry = ModelRegistry(str(DEFAULT_CHECKPOINTS), max_loaded=1, config=InferenceConfig())
    completer = registry.get("hammer")
    ex = Executor(ExecutorConfig(split="test"))
    ex.warm_up()
    _, axs = plt.subplots(len(seeds), 3, figsize=(15, 5 * len(seeds)), squeeze=False)
    for i, seed in enumerate(seeds):
        ex.reset(ResetSpec(seed, clutter="normal", target_category="hammer"))
        cap, target, gt, obs = bench_target(ex, seed)
        res = completer.complete([bench_observation(cap, obs, seed, 4, 4)])[0]
        pred = completion_points(res.vertices, res.faces, seed)
        missed = cKDTree(pred).query(gt)[0] > TAU
        extra = cKDTree(gt).query(pred)[0] > TAU
        for j, (a, b, name) in enumerate(
            [(0, 1, "top, xy"), (0, 2, "side, xz"), (1, 2, "side, yz")]
        ):
            ax = axs[i, j]
            ax.scatter(gt[::8, a], gt[::8, b], s=1, c="lightgrey")
            ax.scatter(
                gt[missed][::4, a], gt[missed][::4, b], s=1, c="orange", label="truth missed"
            )
            ax.scatter(pred[~extra][::8, a], pred[~extra][::8, b], s=1, c="tab:blue", alpha=0.3)
            ax.scatter(pred[extra][::4, a], pred[extra][::4, b], s=1, c="purple", label="extra")
            ax.scatter(obs[::4, a], obs[::4, b], s=1, c="red", alpha=0.3, label="observed")
            ax.set_aspect("equal")
            ax.set_title(f"{seed} {target.name} {name}")
        axs[i, 0].legend(markerscale=8)
    plt.tight_layout()
    plt.savefig(sys.argv[2], dpi=60)


if __name__ == "__main__":
    main()
