import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import torch
import trimesh

from benchmarks.complete import (
    POINTS,
    bench_observation,
    bench_scenes,
    chamfer_fscore,
    observed_points,
    surface_samples,
)
from services.complete.inference import Completer
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry
from services.executor.config import ExecutorConfig
from services.executor.core import Executor

torch.set_num_threads(1)
cat, level, per = sys.argv[1], sys.argv[2], int(sys.argv[3])
variants = json.loads(sys.argv[4])
outp = sys.argv[5]
base = ModelRegistry(str(DEFAULT_CHECKPOINTS), max_loaded=1).get(cat)
comps = {
    k: Completer(
        base.model,
        base.metadata,
        dataclasses.replace(base.config, **{a: b for a, b in v.items() if a != "hyp"}),
    )
    for k, v in variants.items()
}
ex = Executor(ExecutorConfig(split="test"))
ex.warm_up()
rows = []
for seed in bench_scenes(ex, level, cat, per):
    cap = ex.capture()
    t = next(o for o in cap.objects if o.is_target)
    gt = surface_samples(ex.ground_truth().meshes[t.id], POINTS, seed)
    P = observed_points(cap, t.segmentation_id)
    if len(P) < 32:
        continue
    row = {"seed": seed, "object": t.name}
    for k, c in comps.items():
        r = c.complete([bench_observation(cap, P, seed, variants[k].get("hyp", 4))])[0]
        if len(r.faces) == 0:
            row[k] = [None, None]
            continue
        S = surface_samples(trimesh.Trimesh(r.vertices, r.faces, process=False), POINTS, seed + 3)
        row[k] = [round(x, 4) for x in chamfer_fscore(S, gt)]
    rows.append(row)
    print(json.dumps(row), flush=True)
summ = {
    k: [float(np.mean([r[k][0] for r in rows])), float(np.mean([r[k][1] for r in rows]))]
    for k in variants
}
print(json.dumps(summ))
out = {"category": cat, "level": level, "variants": variants, "summary": summ, "rows": rows}
Path(outp).write_text(json.dumps(out, indent=1))
