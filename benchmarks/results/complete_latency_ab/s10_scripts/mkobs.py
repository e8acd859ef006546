"""Normal-clutter observations as bench complete builds them (its seeds), one .npz per scene.

python mkobs.py 3     # 3 scenes per category -> /tmp/p10/<category>_<seed>.npz
"""

import sys

import numpy as np

from benchmarks.complete import BASE_SEED, POINTS, observed_points, pool_depth, surface_samples
from scgrasp.errors import ScgraspError
from scgrasp.objects import CATEGORIES
from services.executor.config import ExecutorConfig
from services.executor.core import Executor, ResetSpec

ex = Executor(ExecutorConfig(split="test"))
ex.warm_up()
per = int(sys.argv[1]) if len(sys.argv) > 1 else 3
li = 1  # bench complete's level index of "normal"
for ci, cat in enumerate(CATEGORIES):
    done, k = 0, -1
    while done < per:
        k += 1
        seed = BASE_SEED + 10_000 * li + 1_000 * ci + k
        try:
            ex.reset(ResetSpec(seed, clutter="normal", target_category=cat))
        except ScgraspError:
            continue
        done += 1
        cap = ex.capture()
        gt = ex.ground_truth()
        t = next(o for o in cap.objects if o.is_target)
        K = cap.frame.camera.intrinsics
        np.savez(
            f"/tmp/p10/{cat}_{seed}.npz",
            obs=observed_points(cap, t.segmentation_id),
            cam=cap.frame.camera.camera_to_world,
            depth=pool_depth(cap.frame.depth, 4),
            gt=surface_samples(gt.meshes[t.id], POINTS, seed),
            K=np.array([K.width, K.height, K.fx, K.fy, K.cx, K.cy], float),
        )
        print(cat, seed)
