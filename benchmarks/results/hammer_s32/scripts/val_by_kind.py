"""Validation SDF L1 (mm) of a shadow checkpoint's completion path per occlusion kind, with the
stored shadow points and with the "no shadow" token, on the same views and start noise.

    PYTHONPATH=. python benchmarks/results/hammer_s32/scripts/val_by_kind.py DATA CKPT [VIEWS]
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from services.complete.data import OCCLUSION_KINDS, load_views, reframe_views
from services.complete.model import load_checkpoint
from services.complete.train import sdf_l1, split_views


def main(data: str, ckpt: str, per_kind: int = 48) -> None:
    torch.set_num_threads(2)
    model, _ = load_checkpoint(ckpt)
    views = load_views(data)
    _, val, _ = split_views(views, 0.1)
    reframe_views(val, model.cfg.canonical_yaw)
    a = val.arrays
    rng = np.random.default_rng(0)
    for kind, name in enumerate(OCCLUSION_KINDS):
        idx = np.flatnonzero(a["occlusion_kind"] == kind)[:per_kind]
        out = {}
        for label in ("shadow", "no shadow"):
            errs = []
            for i in range(0, len(idx), 16):
                j = idx[i : i + 16]
                part = torch.from_numpy(a["partial_points"][j][:, : model.cfg.cond_points])
                sh = torch.from_numpy(a["shadow_points"][j])
                if label == "no shadow":
                    sh = torch.full_like(sh, float("nan"))
                cols = rng.integers(0, a["sdf_points"].shape[1], size=(len(j), 2048))
                q = torch.from_numpy(np.take_along_axis(a["sdf_points"][j], cols[..., None], 1))
                s = torch.from_numpy(np.take_along_axis(a["sdf_values"][j], cols, 1))
                with torch.no_grad():
                    p_all, g_all, _ = model.complete(
                        part, 4, generator=torch.Generator().manual_seed(0), shadow=sh
                    )
                    pred = model.sdf(p_all[:, 0], g_all[:, 0], q)
                errs.append(float(sdf_l1(pred, s, model.cfg.sdf_clamp)) * 1000 * len(j))
            out[label] = sum(errs) / max(len(idx), 1)
        print(f"{name:9s} n={len(idx):3d}  " + "  ".join(f"{k} {v:.3f} mm" for k, v in out.items()))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *(int(x) for x in sys.argv[3:]))
