"""Prototype: mirror symmetrisation of hammer completions about a detected vertical plane."""

import json
import logging
import sys
import time
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from benchmarks.complete import (
    POINTS,
    bench_observation,
    bench_scenes,
    chamfer_fscore,
    observed_points,
    surface_samples,
)
from scgrasp.objects import families as fam
from services.complete.inference import Completer
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry
from services.executor.config import ExecutorConfig
from services.executor.core import Executor

torch.set_num_threads(1)
logging.basicConfig(level=logging.WARNING)


def variant(seed):
    K = fam.VARIANTS["hammer"]
    rng = np.random.default_rng(seed)
    return K[int(rng.choice(len(K), p=np.asarray(fam._WEIGHTS["hammer"])))]


def mirror(x, n, d):
    return x - 2 * ((x @ n) - d)[:, None] * n


def detect(S, coarse=5.0):
    """vertical plane (n, d) minimising mean distance of mirror(S) to S"""
    tree = cKDTree(S)
    sub = S[np.random.default_rng(0).choice(len(S), 1024, replace=False)]
    best = (1e9, None, None)

    def cost(th, d):
        n = np.array([np.cos(th), np.sin(th), 0.0])
        return tree.query(mirror(sub, n, d))[0].mean()

    for th in np.deg2rad(np.arange(0, 180, coarse)):
        n = np.array([np.cos(th), np.sin(th), 0.0])
        m = np.median(sub @ n)
        for d in m + np.arange(-0.04, 0.0401, 0.004):
            c = cost(th, d)
            if c < best[0]:
                best = (c, th, d)
    c, th, d = best
    step_t, step_d = np.deg2rad(coarse) / 2, 0.002
    for _ in range(12):
        improved = False
        for dt, dd in ((step_t, 0), (-step_t, 0), (0, step_d), (0, -step_d)):
            cc = cost(th + dt, d + dd)
            if cc < c:
                c, th, d, improved = cc, th + dt, d + dd, True
        if not improved:
            step_t /= 2
            step_d /= 2
    return np.array([np.cos(th), np.sin(th), 0.0]), d, c


def symmetrise(S, P, n, d):
    tp = cKDTree(P)
    mS = mirror(S, n, d)
    a, b = tp.query(S)[0], tp.query(mS)[0]
    keep = a <= b
    return np.concatenate([S[keep], mS[keep]])


base = ModelRegistry(str(DEFAULT_CHECKPOINTS), max_loaded=1).get("hammer")
comp = Completer(base.model, base.metadata, base.config)
ex = Executor(ExecutorConfig(split="test"))
ex.warm_up()
level = sys.argv[1] if len(sys.argv) > 1 else "normal"
per = int(sys.argv[2]) if len(sys.argv) > 2 else 10
rows = []
for seed in bench_scenes(ex, level, "hammer", per):
    cap = ex.capture()
    target = next(o for o in cap.objects if o.is_target)
    gtm = ex.ground_truth().meshes[target.id]
    gt = surface_samples(gtm, POINTS, seed)
    P = observed_points(cap, target.segmentation_id)
    if len(P) < 32:
        continue
    obs = bench_observation(cap, P, seed, 4)
    r = comp.complete([obs])[0]
    pm = trimesh.Trimesh(r.vertices, r.faces, process=False)
    S = surface_samples(pm, POINTS, seed + 3)
    cd0, f0 = chamfer_fscore(S, gt)
    t = time.perf_counter()
    n, d, c = detect(S)
    Y = symmetrise(S, P, n, d)
    dt = time.perf_counter() - t
    cd1, f1 = chamfer_fscore(Y, gt)
    ng, dg, cg = detect(gt)  # GT's own symmetry residual
    Yg = symmetrise(S, P, ng, dg)
    cd2, f2 = chamfer_fscore(Yg, gt)
    ang = np.rad2deg(np.arccos(min(1, abs(n @ ng))))
    row = dict(
        seed=seed,
        variant=variant(int(target.name.split("-")[1])) if hasattr(target, "name") else None,
        vis=target.visible_fraction,
        cd=cd0,
        f=f0,
        cd_sym=cd1,
        f_sym=f1,
        cd_symgt=cd2,
        f_symgt=f2,
        resid_mm=c * 1e3,
        gt_resid_mm=cg * 1e3,
        plane_err_deg=ang,
        t=dt,
    )
    rows.append(row)
    print(
        json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()}),
        flush=True,
    )
Path(f"/tmp/sym/{level}_{per}.json").write_text(json.dumps(rows))
