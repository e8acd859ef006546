"""Time ``Completer.complete`` (4 hypotheses, 1 thread, one warm-up call first) of the code in
the current directory on the scenes of mkobs.py: one line per scene (ms, Chamfer mm).

    cd <source tree> && python prof_cwd.py apple,bottle,bowl,box,can,hammer
"""

import glob
import os
import sys
import time

import numpy as np
import torch
import trimesh

sys.path.insert(0, os.getcwd())  # the tree under test, not the installed one
from benchmarks.complete import POINTS, chamfer_fscore, surface_samples
from scgrasp.types import CameraIntrinsics
from services.complete.inference import Observation
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry

torch.set_num_threads(1)
reg = ModelRegistry(DEFAULT_CHECKPOINTS, max_loaded=6)
for cat in sys.argv[1].split(","):
    comp = reg.get(cat)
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
        comp.complete([o])
        t0 = time.perf_counter()
        r = comp.complete([o])[0]
        dt = time.perf_counter() - t0
        pm = trimesh.Trimesh(r.vertices, r.faces, process=False)
        cd, _ = chamfer_fscore(surface_samples(pm, POINTS, 3), d["gt"])
        print(f"{cat} {f[-11:-4]} {dt * 1e3:.0f}ms cd {cd:.2f}")
