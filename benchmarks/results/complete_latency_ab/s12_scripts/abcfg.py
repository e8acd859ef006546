"""Paired in-process A/B of two InferenceConfig overrides on /tmp/p10 scenes.
python abcfg.py cats '{"ddim_steps": 8}' '{"ddim_steps": 6}'"""

import dataclasses
import glob
import json
import sys
import time

import numpy as np
import torch
import trimesh

from benchmarks.complete import POINTS, chamfer_fscore, surface_samples
from scgrasp.types import CameraIntrinsics
from services.complete.inference import Completer, Observation
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry

torch.set_num_threads(1)
reg = ModelRegistry(DEFAULT_CHECKPOINTS, max_loaded=6)
cfgs = [json.loads(a) for a in sys.argv[2:4]]
T = [[], []]
C = [[], []]
Fs = [[], []]
n = 0
for cat in sys.argv[1].split(","):
    base = reg.get(cat)
    comps = [
        Completer(base.model, base.metadata, dataclasses.replace(base.config, **c)) for c in cfgs
    ]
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
        line = f"{cat} {f[-11:-4]}"
        res = [None, None]
        dts = [[], []]
        for rep in range(2):
            for j in (0, 1) if (n + rep) % 2 == 0 else (1, 0):
                t = time.perf_counter()
                r = comps[j].complete([o])[0]
                dts[j].append(time.perf_counter() - t)
                res[j] = r
        n += 1
        for j in (0, 1):
            r = res[j]
            cd, fs = chamfer_fscore(
                surface_samples(trimesh.Trimesh(r.vertices, r.faces, process=False), POINTS, 3),
                d["gt"],
            )
            T[j].append(min(dts[j]))
            C[j].append(cd)
            Fs[j].append(fs)
            line += f" | {min(dts[j]) * 1e3:.0f} ms cd {cd:.2f}"
        print(line, flush=True)
T, C, Fs = np.array(T), np.array(C), np.array(Fs)
for j in (0, 1):
    print(
        cfgs[j],
        f"p50 {np.median(T[j]) * 1e3:.0f} ms, mean cd {C[j].mean():.3f}, mean F {Fs[j].mean():.3f}",
    )
print("paired time ratio median", np.median(T[1] / T[0]))
