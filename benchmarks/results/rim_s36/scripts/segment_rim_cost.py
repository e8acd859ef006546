"""What the rim costs the segment service: ``Segmenter.segment`` of one object's prompt on
executor captures (normal clutter) with ``rim_fill_px`` 4 (the default) and 0, alternating, best
of 3 each.

    PYTHONPATH=. python benchmarks/results/rim_s36/scripts/segment_rim_cost.py [scenes]
"""

from __future__ import annotations

import sys
import time

import numpy as np

from services.executor.config import ExecutorConfig
from services.executor.core import Executor, ResetSpec
from services.segment.core import Segmenter


def main(n: int = 12) -> None:
    ex = Executor(ExecutorConfig(split="test"))
    ex.warm_up()
    backends = {px: Segmenter(rim_fill_px=px) for px in (0.0, 4.0)}
    best = {px: [] for px in backends}
    rim_pts, cloud_pts = [], []
    for k in range(n):
        try:
            ex.reset(ResetSpec(2_000_000 + k, clutter="normal"))
        except Exception as e:  # an unbuildable scene is skipped
            print(f"scene {k}: {e}")
            continue
        cap = ex.capture()
        frame = cap.frame
        target = next(o for o in cap.objects if o.is_target)
        prompt = f"{target.color_name} {target.label}"
        times = {px: [] for px in backends}
        for _ in range(3):
            for px, b in backends.items():
                t0 = time.perf_counter()
                out = b.segment(frame, [prompt])
                times[px].append(time.perf_counter() - t0)
                if px > 0:
                    last = [i for pr in out.prompts for i in pr.instances]
        for px in backends:
            best[px].append(min(times[px]))
        rim_pts += [len(p.rim) for p in last]
        cloud_pts += [len(p.points) for p in last]
    off, on = np.array(best[0.0]), np.array(best[4.0])
    print(f"{len(off)} frames, {len(rim_pts)} instances")
    print(f"segment without the rim: median {1e3 * np.median(off):.1f} ms")
    print(f"segment with the rim:    median {1e3 * np.median(on):.1f} ms")
    print(f"ratio with / without: median {np.median(on / off):.3f}")
    print(
        f"rim points per instance: median {np.median(rim_pts):.0f} "
        f"({np.median(np.array(rim_pts) / np.array(cloud_pts)):.3f} of its cloud's)"
    )


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:]))
