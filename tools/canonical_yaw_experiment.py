"""Experiment (session 22): a completion dataset copied with every view's canonical frame turned
about z so that the observed footprint's principal axis lies along x.

    python tools/canonical_yaw_experiment.py SRC_DATASET DST_DATASET

The turn is the smaller one (at most 90 degrees) that keeps the camera on the canonical -x side,
where the data pipeline puts it. ``partial_points``, ``sdf_points``, ``surface_points``,
``surface_normals`` and ``world_from_canonical`` are turned; the cube stays. It prints the
fraction of views with more than 1% of their surface outside the cube afterwards. Used to ask
whether a handle-aligned frame lowers the hammer SDF stage's floor
(``benchmarks/results/hammer_s22/README.md``). Kept as the record of that run. Since session 29
the service has such a frame, built on the fly (``data.principal_yaw``;
``ModelConfig.canonical_yaw`` "principal"). Its sign keeps the camera on the -y side instead,
and the trainer turns the views it loads, so no turned copy of a dataset is needed.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

TURNED = ("partial_points", "sdf_points", "surface_points", "surface_normals")


def principal_turn(partial: np.ndarray) -> np.ndarray:
    """(3, 3) rotation about z taking the footprint's principal axis to +-x, camera kept on -x."""
    xy = partial[:, :2] - partial[:, :2].mean(0)
    axis = np.linalg.eigh(xy.T @ xy)[1][:, -1]
    t = float(np.arctan2(axis[1], axis[0]))
    if np.cos(t) < 0:  # the camera (canonical -x) would turn to +x: the other way round
        t += np.pi
    c, s = np.cos(-t), np.sin(-t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def main(argv: list[str]) -> int:
    src, dst = Path(argv[0]), Path(argv[1])
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copy(src / "manifest.json", dst / "manifest.json")
    cube = json.loads((src / "manifest.json").read_text())["cube"]
    half, centre = cube["half"], np.array(cube["center"])
    outside = []
    for f in sorted(src.glob("*.npz")):
        d = dict(np.load(f))
        for v in range(d["partial_points"].shape[0]):
            n = max(int(d["partial_count"][v]), 3)
            r = principal_turn(d["partial_points"][v, :n].astype(float))
            for k in TURNED:
                d[k][v] = (d[k][v].astype(float) @ r.T).astype(d[k].dtype)
            m = np.eye(4)
            m[:3, :3] = r
            d["world_from_canonical"][v] = d["world_from_canonical"][v] @ np.linalg.inv(m)
            s = d["surface_points"][v]
            outside.append(float((np.abs((s - centre) / half) > 1).any(1).mean()))
        np.savez_compressed(dst / f.name, **d)
    cut = float(np.mean(np.array(outside) > 0.01))
    print(f"views {len(outside)}, cut by the cube {cut:.4f}, largest outside {max(outside):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
