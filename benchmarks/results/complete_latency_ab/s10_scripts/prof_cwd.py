import sys, glob, time, json, numpy as np, torch
import os; sys.path.insert(0, os.getcwd())
import os; torch.set_num_threads(int(os.environ.get("TH", "1")))
from benchmarks.complete import chamfer_fscore, surface_samples, POINTS
from services.complete.inference import InferenceConfig, Observation
from services.complete.registry import ModelRegistry, DEFAULT_CHECKPOINTS
from scgrasp.types import CameraIntrinsics
import trimesh, dataclasses
cats = sys.argv[1].split(",")
over = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
reg = ModelRegistry(DEFAULT_CHECKPOINTS, max_loaded=6, config=InferenceConfig(**over))
for cat in cats:
    comp = reg.get(cat)
    for f in sorted(glob.glob(f"/tmp/p10/{cat}_*.npz")):
        d = np.load(f); K = d["K"]
        o = Observation(d["obs"], d["cam"], num_hypotheses=4, seed=int(f.split("_")[1][:-4]),
                        depth=d["depth"], intrinsics=CameraIntrinsics(int(K[0]), int(K[1]), *K[2:]))
        comp.complete([o])  # warm
        t0 = time.perf_counter(); r = comp.complete([o])[0]; dt = time.perf_counter() - t0
        pm = trimesh.Trimesh(r.vertices, r.faces, process=False)
        cd, fs = chamfer_fscore(surface_samples(pm, POINTS, 3), d["gt"])
        print(f"{cat} {f[-11:-4]} {dt*1e3:.0f}ms cd {cd:.2f} f {fs:.2f} lv {r.metadata['grid_levels']} q {r.metadata['grid_queries']} thin {r.metadata['thin_level_queries']}",
              {k: round(v * 1e3) for k, v in r.timings.items()})
