"""The bench's normal-clutter scenes of a category completed from the observed points as the bench
took them before session 35 (the true mask's pixels with a depth) and with the mask's pixels
without one filled from the nearest mask pixel with one, within R px: by the nearest pixel's depth
(``scgrasp.geometry.fill_mask_depth``, which the segment service and the bench now use), by the
farthest depth in a (2R + 1)^2 window, and by the nearest with the filled depth also sent as the
scene depth (free space).

    PYTHONPATH=. python benchmarks/results/hammer_s35/scripts/fill_ab.py hammer 10 4
"""

import sys

import numpy as np
import torch
from scipy import ndimage

from benchmarks.complete import (
    POINTS,
    bench_observation,
    bench_scenes,
    completion_points,
    observed_points,
    surface_samples,
)
from scgrasp.geometry import fill_mask_depth
from services.complete.inference import InferenceConfig
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry
from services.executor.config import ExecutorConfig
from services.executor.core import Executor

sys.path.insert(0, "benchmarks/results/hammer_s31/scripts")
from oracle import metrics


def farthest_fill(depth: np.ndarray, mask: np.ndarray, r: float) -> np.ndarray:
    valid = mask & np.isfinite(depth)
    dist = ndimage.distance_transform_edt(~valid)
    top = ndimage.maximum_filter(np.where(valid, depth, -np.inf), size=int(2 * r + 1))
    out = depth.copy()
    hole = mask & ~np.isfinite(depth) & (dist <= r)
    out[hole] = top[hole]
    return out


def compare(cat: str, n: int, fills: dict, depth_too: tuple = ()) -> None:
    """Complete the bench's first ``n`` normal scenes of ``cat`` from each fill's observed points
    (``fills``: name -> fn(depth, mask) -> depth, or None for the depth as captured) and print
    each scene's and the mean Chamfer (mm), F@5 and point count; the fills named in
    ``depth_too`` also send the filled depth as the scene depth (free space)."""
    torch.set_num_threads(1)
    registry = ModelRegistry(str(DEFAULT_CHECKPOINTS), max_loaded=1, config=InferenceConfig())
    completer = registry.get(cat)
    ex = Executor(ExecutorConfig(split="test"))
    ex.warm_up()
    acc = {}
    for seed in bench_scenes(ex, "normal", cat, n):
        ex._state.captures = 0  # the bench's capture
        cap = ex.capture()
        target = next(o for o in cap.objects if o.is_target)
        gt = surface_samples(ex.ground_truth().meshes[target.id], POINTS, seed)
        mask = cap.instance_mask == target.segmentation_id
        raw = cap.frame.depth.copy()
        line = [str(seed)]
        for name, fill in fills.items():
            cap.frame.depth[...] = raw if fill is None else fill(raw, mask)
            obs = observed_points(cap, target.segmentation_id)
            if name not in depth_too:
                cap.frame.depth[...] = raw  # free space from the depth as captured
            res = completer.complete([bench_observation(cap, obs, seed, 4, 4)])[0]
            cap.frame.depth[...] = raw
            m = metrics(completion_points(res.vertices, res.faces, seed), gt)
            acc.setdefault(name, []).append((m["ch"], m["f"], len(obs)))
            line.append(f"{name} {len(obs)} {m['ch']:.2f}/{m['f']:.3f}")
        print(" | ".join(line), flush=True)
    print(f"{cat}, {n} normal scenes: mean Chamfer mm, F@5, points")
    for name, v in acc.items():
        ch, f, k = np.mean(v, axis=0)
        print(f"  {name:18s} {ch:.3f}  {f:.4f}  {k:.0f}")


def main() -> None:
    cat, n, r = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    fills = {
        "as_taken": None,
        "nearest": lambda d, m: fill_mask_depth(d, m, r),
        "farthest": lambda d, m: farthest_fill(d, m, r),
        "nearest_depth_too": lambda d, m: fill_mask_depth(d, m, r),
    }
    compare(cat, n, fills, depth_too=("nearest_depth_too",))


if __name__ == "__main__":
    main()
