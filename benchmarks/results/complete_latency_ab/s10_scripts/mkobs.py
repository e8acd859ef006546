"""Build normal-clutter observations as bench complete does; save to npz per scene."""
import sys, numpy as np
sys.path.insert(0, "/work/main")
from benchmarks.complete import observed_points, BASE_SEED, pool_depth, surface_samples, POINTS
from scgrasp.objects import CATEGORIES
from scgrasp.errors import ScgraspError
from services.executor.config import ExecutorConfig
from services.executor.core import Executor, ResetSpec
ex = Executor(ExecutorConfig(split="test")); ex.warm_up()
per = int(sys.argv[1]) if len(sys.argv) > 1 else 3
li = 1  # normal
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
        cap = ex.capture(); gt = ex.ground_truth()
        t = next(o for o in cap.objects if o.is_target)
        gt_pts = surface_samples(gt.meshes[t.id], POINTS, seed)
        obs = observed_points(cap, t.segmentation_id)
        K = cap.frame.camera.intrinsics
        np.savez(f"/tmp/p10/{cat}_{seed}.npz", obs=obs, cam=cap.frame.camera.camera_to_world,
                 depth=pool_depth(cap.frame.depth, 4), gt=gt_pts,
                 K=np.array([K.width, K.height, K.fx, K.fy, K.cx, K.cy], float))
        print(cat, seed, len(obs))
