"""Validity checks and seconds of RRTConnect queries in the tests' walled scene (the wall of
``tests/test_executor_robot.py`` across the straight joint path), 12 seeds.

    PYTHONPATH=.:tests python benchmarks/results/planner_s31/scripts/rrt_checks.py
"""

import time

import numpy as np
from test_executor_robot import MiniWorld, top_down

import services.executor.planner as planner


def main() -> None:
    world = MiniWorld()
    panda = world.panda
    wall = world.add("box", (0.2, 0.04, 0.4), (0.5, 0.0))
    world.settle()
    goal = panda.ik(top_down(0.55, 0.2, 0.12, 0.3), rng=np.random.default_rng(1))
    calls = []
    ompl_plan = planner._ompl_plan

    def counted(p, checker, *args):
        c0, t0 = checker.checks, time.perf_counter()
        path = ompl_plan(p, checker, *args)
        calls.append((checker.checks - c0, time.perf_counter() - t0, path is not None))
        return path

    planner._ompl_plan = counted
    for seed in range(12):
        planner.plan(
            panda, panda.arm_q(), goal, [world.table, wall], 0.04, np.random.default_rng(seed)
        )
    for checks, seconds, solved in calls:
        print(f"{checks} checks, {1e3 * seconds:.0f} ms, solved {solved}")
    total = sum(c[0] for c in calls) / sum(c[1] for c in calls)
    print(f"most checks {max(c[0] for c in calls)}; {total:.0f} checks/s over all queries")


if __name__ == "__main__":
    main()
