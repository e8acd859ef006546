"""Paired in-process A/B of ``rank_prune`` (on, off) on the scenes of ../s10_scripts/mkobs.py
(/tmp/p10/<category>_<seed>.npz): each scene completed twice per side, alternating which runs
first; prints the chosen hypothesis, whether the meshes are identical, and the timings.

    python ab_prune.py apple,bottle,bowl,box,can,hammer
"""

import dataclasses
import glob
import sys
import time

import numpy as np
import torch

from scgrasp.types import CameraIntrinsics
from services.complete.inference import Completer, Observation
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry

torch.set_num_threads(1)
reg = ModelRegistry(DEFAULT_CHECKPOINTS, max_loaded=6)
tt = {True: [], False: []}
tr = {True: [], False: []}
same = 0
n = 0
for cat in sys.argv[1].split(","):
    on = reg.get(cat)
    off = Completer(on.model, on.metadata, dataclasses.replace(on.config, rank_prune=False))
    for f in sorted(glob.glob(f"/tmp/p10/{cat}_*.npz")):
        d = np.load(f)
        k = d["K"]
        o = Observation(
            d["obs"],
            d["cam"],
            num_hypotheses=4,
            seed=int(f.split("_")[1][:-4]),
            depth=d["depth"],
            intrinsics=CameraIntrinsics(int(k[0]), int(k[1]), *k[2:]),
        )
        res = {}
        for rep in range(2):
            for flag in (True, False) if (n + rep) % 2 == 0 else (False, True):
                c = on if flag else off
                t = time.perf_counter()
                r = c.complete([o])[0]
                dt = time.perf_counter() - t
                if rep == 1:
                    tt[flag].append(dt)
                    tr[flag].append(r.timings["rank"])
                res[flag] = r
        a, b = res[True], res[False]
        eq = a.vertices.shape == b.vertices.shape and np.allclose(a.vertices, b.vertices, atol=1e-6)
        ca = [h.chosen for h in a.hypotheses].index(True)
        cb = [h.chosen for h in b.hypotheses].index(True)
        same += eq
        n += 1
        print(
            cat,
            f[-11:-4],
            "chosen",
            ca,
            cb,
            "same mesh",
            eq,
            "bound",
            [h.score_is_bound for h in a.hypotheses].count(True),
            "rank ms {:.0f} vs {:.0f}".format(a.timings["rank"] * 1e3, b.timings["rank"] * 1e3),
            flush=True,
        )
print("same", same, "of", n)
for f in (True, False):
    print(
        "prune",
        f,
        f"total p50 {np.median(tt[f]) * 1e3:.0f} ms mean {np.mean(tt[f]) * 1e3:.0f}, "
        f"rank mean {np.mean(tr[f]) * 1e3:.0f}",
    )
print("paired total ratio (median of ratios)", np.median(np.array(tt[True]) / np.array(tt[False])))
