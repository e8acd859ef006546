"""Calibration of the cuboid prior's acceptance thresholds on *train-split* executor scenes.

    python tools/cuboid_calibration.py [--per-level 25] > cuboid_calibration.jsonl

For each box scene (easy, normal, hard; seeds 5,000,000 + 1,000 level + k, train-split objects,
so never the bench's test-split scenes), it prints one JSON line with the object's label (wooden
block, cereal box, box, juice carton), its visible fraction, the fit's statistics
(``metadata["cuboid"]``: median and 90th-percentile distance, aligned fraction, seen faces),
and the Chamfer / F@5 of the model alone and of the fitted box, whether accepted or not.
Session 22's run (25 per level, 61 scenes built) is summarised in
``benchmarks/results/box_s22/README.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging

import numpy as np
import torch
import trimesh

from benchmarks.complete import chamfer_fscore, observed_points, surface_samples
from scgrasp.errors import ScgraspError
from scgrasp.geometry import pool_depth
from services.complete.cuboid import Cuboid, upright_axes
from services.complete.inference import Completer, Observation
from services.complete.registry import ModelRegistry
from services.executor.core import Executor, ExecutorConfig, ResetSpec

LEVELS = ("easy", "normal", "hard")


def _cuboid_of(summary: dict) -> Cuboid:
    """The box a ``CuboidFit.summary()`` describes (level table: world = table frame)."""
    axes = upright_axes(np.radians(summary["yaw_deg"]))
    return Cuboid(np.array(summary["center"]), axes, np.array(summary["extents_mm"]) / 2e3)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-level", type=int, default=25)
    ap.add_argument(
        "--cuboid", default="{}", help="CuboidConfig overrides, e.g. '{\"max_p90_m\": 0.004}'"
    )
    a = ap.parse_args(argv)
    logging.disable(logging.INFO)
    torch.set_num_threads(1)
    comp = ModelRegistry().get("box")
    cuboid = dataclasses.replace(comp.config.cuboid, **json.loads(a.cuboid))
    comp = Completer(comp.model, comp.metadata, dataclasses.replace(comp.config, cuboid=cuboid))
    plain = Completer(
        comp.model, comp.metadata, dataclasses.replace(comp.config, cuboid_categories=())
    )
    ex = Executor(ExecutorConfig(split="train"))
    ex.warm_up()
    for li, level in enumerate(LEVELS):
        for k in range(a.per_level):
            seed = 5_000_000 + 1_000 * li + k
            try:
                ex.reset(ResetSpec(seed, clutter=level, target_category="box"))
            except ScgraspError:
                continue
            cap, gt = ex.capture(), ex.ground_truth()
            target = next(o for o in cap.objects if o.is_target)
            obs = observed_points(cap, target.segmentation_id)
            if len(obs) < 32:
                continue
            truth = surface_samples(gt.meshes[target.id], 16384, seed)
            o = Observation(
                obs,
                cap.frame.camera.camera_to_world,
                seed=seed,
                depth=pool_depth(cap.frame.depth, 4),
                intrinsics=cap.frame.camera.intrinsics,
            )
            fit = comp.complete([o])[0].metadata["cuboid"]
            alone = plain.complete([o])[0]
            mesh = trimesh.Trimesh(alone.vertices, alone.faces, process=False)
            cd_model, f_model = chamfer_fscore(surface_samples(mesh, 16384, seed + 3), truth)
            row = {"level": level, "seed": seed, "label": target.label}
            row["visible_fraction"] = round(float(target.visible_fraction), 3)
            row.update(chamfer_model_mm=round(cd_model, 2), fscore_model=round(f_model, 3))
            if "center" in fit:
                box = surface_samples(_cuboid_of(fit).mesh(), 16384, seed + 3)
                cd_box, f_box = chamfer_fscore(box, truth)
                row.update(chamfer_box_mm=round(cd_box, 2), fscore_box=round(f_box, 3))
            row.update(fit)
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
