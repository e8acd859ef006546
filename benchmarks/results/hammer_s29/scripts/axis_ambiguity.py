"""How well defined the principal axis of each bench scene's observed hammer points is, against
how the principal-frame checkpoint did there (session 29).

python benchmarks/results/hammer_s29/scripts/axis_ambiguity.py > axis_ambiguity.txt

Per normal scene: the ratio of the two eigenvalues of the observed points' horizontal covariance
(1 = no preferred axis) and the Chamfer of the committed-before and the new checkpoint
(``committed60/`` and ``s29b60/``).
"""

import json
from pathlib import Path

import numpy as np

from benchmarks.complete import bench_scenes, bench_target
from services.executor.config import ExecutorConfig
from services.executor.core import Executor

HERE = Path(__file__).resolve().parent.parent


def rows(name: str) -> dict:
    return {r["seed"]: r for r in json.loads((HERE / name / "complete.json").read_text())["rows"]}


old, new = rows("committed60"), rows("s29b60")
ex = Executor(ExecutorConfig(split="test"))
ex.warm_up()
out = []
for seed in bench_scenes(ex, "normal", "hammer", 60):
    _, _, _, obs = bench_target(ex, seed)
    xy = obs[:, :2] - obs[:, :2].mean(0)
    w = np.linalg.eigvalsh(xy.T @ xy)
    out.append((seed, float(w[0] / w[1]), old[seed]["chamfer_mm"], new[seed]["chamfer_mm"]))
print("seed     eig ratio  before mm  after mm")
for s, r, a, b in out:
    print(f"{s}  {r:9.3f}  {a:9.2f}  {b:8.2f}")
r = np.array([o[1] for o in out])
d = np.array([o[3] - o[2] for o in out])
for lo, hi in ((0, 0.1), (0.1, 0.3), (0.3, 1.01)):
    m = (r >= lo) & (r < hi)
    if m.any():
        print(f"ratio [{lo}, {hi}): {m.sum()} scenes, mean change {d[m].mean():+.2f} mm")
print(f"correlation of ratio and change: {np.corrcoef(r, d)[0, 1]:+.2f}")
