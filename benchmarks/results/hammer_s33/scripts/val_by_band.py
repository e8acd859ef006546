"""Validation SDF L1 (mm) of checkpoints' completion path on one dataset's held-out views, by
occlusion kind and by visible-fraction band, on the same views, SDF samples and start noise.

    PYTHONPATH=. python benchmarks/results/hammer_s33/scripts/val_by_band.py DATA CKPT [CKPT ...]
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from services.complete.data import OCCLUSION_KINDS, load_views, reframe_views
from services.complete.model import load_checkpoint
from services.complete.train import sdf_l1, split_views

BANDS = {"easy (0.7, 1]": (0.7, 1.01), "normal (0.4, 0.7]": (0.4, 0.7), "hard <= 0.4": (0, 0.4)}


def errors(model, a: dict, idx: np.ndarray) -> np.ndarray:
    """Per-view SDF L1 (mm) of the completion's first hypothesis."""
    rng = np.random.default_rng(0)
    out = []
    for i in range(0, len(idx), 16):
        j = idx[i : i + 16]
        part = torch.from_numpy(a["partial_points"][j][:, : model.cfg.cond_points])
        cols = rng.integers(0, a["sdf_points"].shape[1], size=(len(j), 2048))
        q = torch.from_numpy(np.take_along_axis(a["sdf_points"][j], cols[..., None], 1))
        s = torch.from_numpy(np.take_along_axis(a["sdf_values"][j], cols, 1))
        with torch.no_grad():
            p_all, g_all, _ = model.complete(part, 4, generator=torch.Generator().manual_seed(0))
            pred = model.sdf(p_all[:, 0], g_all[:, 0], q)
        for k in range(len(j)):
            out.append(float(sdf_l1(pred[k : k + 1], s[k : k + 1], model.cfg.sdf_clamp)) * 1000)
    return np.asarray(out)


def main(data: str, *ckpts: str) -> None:
    torch.set_num_threads(2)
    views = load_views(data)
    _, val, _ = split_views(views, 0.1)
    idx = np.arange(len(val))
    res = {}
    for ck in ckpts:
        model, _ = load_checkpoint(ck)
        v = val.subset(idx)
        reframe_views(v, model.cfg.canonical_yaw)
        res[ck] = errors(model, v.arrays, idx)
    vf, kind = val.arrays["visible_fraction"], val.arrays["occlusion_kind"]
    groups = {f"kind {n}": kind == k for k, n in enumerate(OCCLUSION_KINDS)}
    groups |= {f"band {n}": (vf > lo) & (vf <= hi) for n, (lo, hi) in BANDS.items()}
    groups["all"] = np.ones(len(idx), bool)
    print(f"{len(idx)} val views of {data}; SDF L1 mm, mean (first hypothesis of 4)")
    print("| group | n | " + " | ".join(ckpts) + " |")
    print("|---|---|" + "---|" * len(ckpts))
    for g, m in groups.items():
        cells = " | ".join(f"{res[ck][m].mean():.3f}" for ck in ckpts)
        print(f"| {g} | {int(m.sum())} | {cells} |")


if __name__ == "__main__":
    main(*sys.argv[1:])
