"""What the executor camera's depth noise costs the completion: the bench's normal-clutter
scenes of a category (the bench's scenes, observations and metrics), each captured again under
variants of the executor's noise model (``scgrasp.sensor.DepthNoise``) with the same noise draws:

- ``bench``: the executor's model, as the bench captures (its rows equal the bench's);
- ``clean``: no noise at all;
- ``axial_only``: the axial noise, no dropouts;
- ``dropout_only``: the edge and random dropouts, no axial noise;
- ``simple_like``: the axial noise with the data pipeline's "simple" dropouts instead (half of
  a 1-px rim at depth edges, 1% random).

    PYTHONPATH=. python benchmarks/results/hammer_s35/scripts/sensor_parts.py hammer 10 \
        [--checkpoints DIR] [--variants bench,simple_like]
"""

import argparse
import dataclasses
import sys

import numpy as np
import torch

from benchmarks.complete import (
    POINTS,
    bench_observation,
    bench_scenes,
    completion_points,
    observed_points,
    surface_samples,
)
from services.complete.inference import InferenceConfig
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry
from services.executor.config import ExecutorConfig
from services.executor.core import Executor

sys.path.insert(0, "benchmarks/results/hammer_s31/scripts")
from oracle import metrics


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("category")
    ap.add_argument("scenes", type=int)
    ap.add_argument("--checkpoints", default=str(DEFAULT_CHECKPOINTS))
    ap.add_argument("--variants", default="bench,clean,axial_only,dropout_only,simple_like")
    a = ap.parse_args()
    torch.set_num_threads(1)
    completer = ModelRegistry(a.checkpoints, max_loaded=1, config=InferenceConfig()).get(a.category)
    ex = Executor(ExecutorConfig(split="test"))
    ex.warm_up()
    base = ex.camera.noise_model
    every = {
        "bench": base,
        "clean": None,
        "axial_only": dataclasses.replace(base, edge_drop_prob=0.0, random_drop=0.0),
        "dropout_only": dataclasses.replace(base, axial_coeff=0.0, axial_min=0.0),
        "simple_like": dataclasses.replace(
            base, edge_max_width=1.0, edge_drop_prob=0.5, random_drop=0.01
        ),
    }
    variants = {k: every[k] for k in a.variants.split(",")}
    acc = {k: [] for k in variants}
    for seed in bench_scenes(ex, "normal", a.category, a.scenes):
        gt, line = None, [str(seed)]
        for name, model in variants.items():
            ex._state.captures = 0  # every variant draws the bench capture's noise
            if model is not None:
                ex.camera.noise_model = model
            cap = ex.capture(depth_noise=model is not None)
            ex.camera.noise_model = base
            target = next(o for o in cap.objects if o.is_target)
            if gt is None:
                gt = surface_samples(ex.ground_truth().meshes[target.id], POINTS, seed)
            obs = observed_points(cap, target.segmentation_id)
            res = completer.complete([bench_observation(cap, obs, seed, 4, 4)])[0]
            m = metrics(completion_points(res.vertices, res.faces, seed), gt)
            acc[name].append((m["ch"], m["f"], len(obs)))
            line.append(f"{name} {len(obs)} pts {m['ch']:.2f} mm F {m['f']:.3f}")
        print(" | ".join(line), flush=True)
    print(f"{a.category}, {a.scenes} normal scenes, {a.checkpoints}: mean Chamfer mm, F@5, points")
    for name in variants:
        ch, f, n = np.mean(acc[name], axis=0)
        print(f"  {name:13s} {ch:.3f}  {f:.4f}  {n:.0f}")


if __name__ == "__main__":
    main()
