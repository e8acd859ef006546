"""Validity checks per second of the planner's ``CollisionChecker`` in the executor's normal
clutter scenes (the table and every object as obstacles, 600 random arm configurations each),
the rate that turns ``PlannerParams.check_limit`` into seconds.

    PYTHONPATH=. python benchmarks/results/planner_s31/scripts/check_rate.py
"""

import time

import numpy as np

from services.executor.config import ExecutorConfig
from services.executor.core import Executor, ResetSpec
from services.executor.planner import CollisionChecker, probe


def main() -> None:
    ex = Executor(ExecutorConfig(split="test"))
    ex.warm_up()
    rng = np.random.default_rng(0)
    for seed in (2_000_001, 2_000_002, 2_000_003):
        ex.reset(ResetSpec(seed, clutter="normal"))
        panda = ex.panda
        obstacles = [ex.world.table_id, *ex.world.object_ids]
        checker = CollisionChecker(panda, obstacles, panda.finger_joint_for_width(0.08))
        qs = panda.lower + (panda.upper - panda.lower) * rng.random((600, 7))
        with probe(panda):
            t0 = time.perf_counter()
            valid = sum(checker.is_valid(q) for q in qs)
            seconds = time.perf_counter() - t0
        print(
            f"scene {seed}: {len(obstacles)} bodies, {len(qs) / seconds:.0f} checks/s, "
            f"{valid} of {len(qs)} valid"
        )


if __name__ == "__main__":
    main()
