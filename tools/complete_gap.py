"""Generalisation of completion checkpoints: each stage's SDF L1 on a dataset's train and val
shapes (the trainer's split: the last ``val_fraction`` of the shapes are val).

    python tools/complete_gap.py --data data/complete/hammer CKPT [CKPT ...] [--views 96]

Per checkpoint and split, the validation metric of ``train.Stage.evaluate`` (mm, lower is better)
for the VAE path (complete cloud -> encoder -> VAE -> decoder) and the diffusion path (partial
cloud -> 4 hypotheses -> the first decoded), on the same ``--views`` views of each split. A
diffusion stage whose train number is far below its val number has memorised its training
shapes (benchmarks/results/data_scale/README.md). Prints one JSON line per checkpoint.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from services.complete.data import load_views, reframe_views
from services.complete.model import load_checkpoint
from services.complete.train import Batcher, Stage, TrainConfig, split_views


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--views", type=int, default=96)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("checkpoints", nargs="+")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    views = load_views(a.data)
    cfg = TrainConfig(category=views.manifest["category"], data=a.data, out="unused.pt")
    splits = split_views(views, cfg.val_fraction)[:2]
    cache: dict[str, dict] = {}

    def batches_in(yaw: str) -> dict:
        """The same batches (views, query points, input draws) for every checkpoint and stage,
        in the checkpoint's canonical frame (``ModelConfig.canonical_yaw``)."""
        if yaw not in cache:
            cache[yaw] = {}
            for split, vs in zip(("train", "val"), splits, strict=True):
                vs = vs.subset(np.arange(len(vs)))  # a copy to turn
                reframe_views(vs, yaw)
                idx = np.random.default_rng(0).choice(len(vs), min(a.views, len(vs)), replace=False)
                cache[yaw][split] = [
                    Batcher(vs, cfg, 12345).batch(idx[i : i + 32]) for i in range(0, len(idx), 32)
                ]
        return cache[yaw]

    for path in a.checkpoints:
        model, _ = load_checkpoint(path)
        model.eval()
        batches = batches_in(model.cfg.canonical_yaw)
        out: dict = {"checkpoint": path, "data": a.data, "shapes": len(views.manifest["shapes"])}
        for split, bs in batches.items():
            for name in ("vae", "diffusion"):
                stage = Stage(name, model, cfg)
                vals = [stage.evaluate(b)["sdf_l1_mm"] for b in bs]
                out[f"{split}_{name}_sdf_l1_mm"] = round(float(np.mean(vals)), 3)
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
