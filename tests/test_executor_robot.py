"""The simulated Panda: IK, planning, grasp execution and oracle grasps, in a minimal world.

Each test builds its own DIRECT BulletClient with a static table (top at z = 0) and primitive
objects, so it does not depend on ``services/executor/world.py``.
"""

from __future__ import annotations

import time

import numpy as np
import pybullet
import pytest
import trimesh
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from scgrasp.grippers import FRANKA
from services.executor.grasping import GraspParams, Outcome, execute_candidates, execute_grasp
from services.executor.oracle import OracleParams, oracle_grasps
from services.executor.planner import CollisionChecker, PlannerParams, plan, probe
from services.executor.robot import Panda


class MiniWorld:
    """Table + Panda + primitive objects in a private DIRECT client."""

    def __init__(self) -> None:
        self.c = BulletClient(connection_mode=pybullet.DIRECT)
        self.c.setGravity(0.0, 0.0, -9.81)
        self.c.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / 240.0, numSolverIterations=50, deterministicOverlappingPairs=1
        )
        col = self.c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.4, 0.5, 0.05])
        self.table = self.c.createMultiBody(0.0, col, basePosition=[0.6, 0.0, -0.05])
        self.c.changeDynamics(self.table, -1, lateralFriction=0.6)
        self.panda = Panda(self.c)
        self.meshes: dict[int, trimesh.Trimesh] = {}

    def add(self, kind: str, size, xy, yaw: float = 0.0, mass: float = 0.3, mu: float = 0.5):
        """A box (size = full extents), can (diameter, height) or sphere (diameter) resting on
        the table at ``xy``; returns the body id."""
        c = self.c
        if kind == "box":
            mesh = trimesh.creation.box(size)
            col = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[s / 2 for s in size])
            z = size[2] / 2
        elif kind == "can":
            d, h = size
            mesh = trimesh.creation.cylinder(d / 2, h, sections=64)
            col = c.createCollisionShape(pybullet.GEOM_CYLINDER, radius=d / 2, height=h)
            z = h / 2
        else:
            (d,) = size
            mesh = trimesh.creation.icosphere(4, d / 2)
            col = c.createCollisionShape(pybullet.GEOM_SPHERE, radius=d / 2)
            z = d / 2
        q = pybullet.getQuaternionFromEuler([0.0, 0.0, yaw])
        body = c.createMultiBody(
            mass, col, basePosition=[xy[0], xy[1], z + 0.001], baseOrientation=q
        )
        c.changeDynamics(
            body, -1, lateralFriction=mu, spinningFriction=0.001, rollingFriction=0.0001
        )
        self.meshes[body] = mesh
        return body

    def settle(self, steps: int = 240) -> None:
        for _ in range(steps):
            self.c.stepSimulation()

    def world_mesh(self, body: int) -> trimesh.Trimesh:
        pos, quat = self.c.getBasePositionAndOrientation(body)
        t = np.eye(4)
        t[:3, :3] = Rotation.from_quat(quat).as_matrix()
        t[:3, 3] = pos
        m = self.meshes[body].copy()
        m.apply_transform(t)
        return m

    def close(self) -> None:
        self.panda.close()
        self.c.disconnect()


@pytest.fixture
def world():
    w = MiniWorld()
    yield w
    w.close()


def top_down(x: float, y: float, z: float, psi: float) -> np.ndarray:
    """(4, 4) grasp pose pointing straight down, closing axis at yaw ``psi``."""
    g = np.eye(4)
    g[:3, :3] = Rotation.from_euler("xyz", [np.pi, 0.0, psi]).as_matrix()
    g[:3, 3] = [x, y, z]
    return g


def test_ik_reaches_poses_and_respects_limits(world):
    panda, rng = world.panda, np.random.default_rng(0)
    state = panda.save_state()
    for _ in range(12):
        pose = top_down(
            rng.uniform(0.35, 0.7),
            rng.uniform(-0.25, 0.25),
            rng.uniform(0.03, 0.3),
            rng.uniform(-np.pi / 2, np.pi / 2),
        )
        q = panda.ik(pose, rng=rng)
        assert q is not None
        assert panda.within_limits(q)
        reached = panda.fk_grasp(q)
        assert np.linalg.norm(reached[:3, 3] - pose[:3, 3]) < 0.005
        # a parallel jaw is symmetric: X may come out flipped, Z (approach) may not
        assert reached[:3, 2] @ pose[:3, 2] > np.cos(np.radians(3.0))
        assert abs(reached[:3, 0] @ pose[:3, 0]) > np.cos(np.radians(3.0))
    assert panda.ik(top_down(1.5, 0.0, 0.2, 0.0), rng=rng) is None
    assert panda.save_state() == state  # IK ran on the kinematic copy only


def test_planner_free_space_and_goal_inside_table(world):
    panda, rng = world.panda, np.random.default_rng(1)
    box = world.add("box", (0.06, 0.06, 0.25), (0.45, 0.0))  # a post between home and goal
    world.settle()
    goal = panda.ik(top_down(0.55, 0.15, 0.12, 0.3), rng=rng)
    assert goal is not None
    obstacles = [world.table, box]
    res = plan(panda, panda.arm_q(), goal, obstacles, 0.04, rng)
    assert res.path is not None, res.reason
    assert np.allclose(res.path[0], panda.arm_q()) and np.allclose(res.path[-1], goal)
    steps = np.abs(np.diff(np.asarray(res.path), axis=0)).max(axis=1)
    assert steps.max() <= PlannerParams().interp_step + 1e-9
    checker = CollisionChecker(panda, obstacles, 0.04, margin=0.0)
    with probe(panda):
        assert all(checker.is_valid(q) for q in res.path)

    inside = panda.ik(top_down(0.5, -0.1, -0.04, 0.0), rng=rng)
    assert inside is not None
    res = plan(panda, panda.arm_q(), inside, obstacles, 0.04, rng)
    assert res.path is None and res.reason.startswith("goal invalid")


def test_plan_does_not_depend_on_the_machines_speed(world, monkeypatch):
    """The same seed gives the same path and leaves the RNG in the same state when every segment
    check is 20 ms slower (a loaded machine): the shortcutting counts tries, not seconds."""
    import services.executor.planner as planner

    panda = world.panda
    wall = world.add("box", (0.2, 0.04, 0.4), (0.5, 0.0))  # blocks the straight joint path
    world.settle()
    goal = panda.ik(top_down(0.55, 0.2, 0.12, 0.3), rng=np.random.default_rng(1))
    assert goal is not None
    shortcut_inputs = []
    shortcut = planner._shortcut

    def counted_shortcut(checker, path, *args):
        shortcut_inputs.append(len(path))
        return shortcut(checker, path, *args)

    monkeypatch.setattr(planner, "_shortcut", counted_shortcut)

    def run():
        rng = np.random.default_rng(5)
        res = plan(panda, panda.arm_q(), goal, [world.table, wall], 0.04, rng)
        assert res.path is not None, res.reason
        return np.asarray(res.path), rng.integers(0, 2**62)

    path_fast, next_fast = run()
    valid = planner._segment_valid

    def slow_valid(*args):
        time.sleep(0.02)
        return valid(*args)

    monkeypatch.setattr(planner, "_segment_valid", slow_valid)
    path_slow, next_slow = run()
    assert shortcut_inputs and min(shortcut_inputs) > 2  # RRTConnect ran, then the shortcuts
    assert path_fast.shape == path_slow.shape and np.array_equal(path_fast, path_slow)
    assert next_fast == next_slow


def test_rrtconnect_gives_up_after_checks_not_seconds(world):
    """RRTConnect's limit counts validity checks, not seconds: with every check 20 ms slower (a
    loaded machine) the same seed finds the same path with the same checks, and a query that
    runs out of checks gives up after the same number of them, however long they took (with
    session 30's 1.5 s of wall clock it found this path, since OMPL reads its clock only between
    iterations, and it never gave up on the second query)."""
    import services.executor.planner as planner

    panda = world.panda
    wall = world.add("box", (0.2, 0.04, 0.4), (0.5, 0.0))  # blocks the straight joint path
    world.settle()
    goal = panda.ik(top_down(0.55, 0.2, 0.12, 0.3), rng=np.random.default_rng(1))
    assert goal is not None
    start = panda.arm_q()

    def run(delay: float, params: PlannerParams):
        checker = CollisionChecker(panda, [world.table, wall], 0.04)
        if delay:
            fast = checker.is_valid

            def slow(q):
                time.sleep(delay)
                return fast(q)

            checker.is_valid = slow
        t0 = time.perf_counter()
        with probe(panda):
            path = planner._ompl_plan(panda, checker, start, goal, 7, params)
        return path, checker.checks, time.perf_counter() - t0

    default = PlannerParams()
    path_fast, checks_fast, _ = run(0.0, default)
    path_slow, checks_slow, seconds_slow = run(0.02, default)
    assert path_fast is not None and path_slow is not None
    assert checks_slow == checks_fast and seconds_slow > 1.5  # past session 30's 1.5 s
    assert np.array_equal(np.asarray(path_fast), np.asarray(path_slow))

    few = PlannerParams(check_limit=20)  # fewer than this query needs
    none_fast, gave_up_fast, _ = run(0.0, few)
    none_slow, gave_up_slow, _ = run(0.02, few)
    assert none_fast is None and none_slow is None
    assert gave_up_fast == gave_up_slow >= 20


def test_grasp_through_table_is_no_plan_and_moves_nothing(world):
    panda, rng = world.panda, np.random.default_rng(2)
    box = world.add("box", (0.05, 0.05, 0.05), (0.5, 0.0))
    world.settle()
    before = panda.save_state(), world.c.getBasePositionAndOrientation(box)
    r = execute_grasp(world.c, panda, top_down(0.5, 0.0, -0.02, 0.0), 0.05, box, [world.table], rng)
    assert r.outcome is Outcome.NO_PLAN and r.sim_steps == 0
    assert (panda.save_state(), world.c.getBasePositionAndOrientation(box)) == before


def test_unlisted_obstacle_is_hit_and_reported_as_collision(world):
    panda, rng = world.panda, np.random.default_rng(3)
    target = world.add("box", (0.05, 0.05, 0.05), (0.55, 0.0))
    hidden = world.add("box", (0.12, 0.12, 0.02), (0.55, 0.0))  # placeholder, moved below
    world.c.resetBasePositionAndOrientation(hidden, [0.55, 0.0, 0.12], [0, 0, 0, 1])
    world.c.changeDynamics(hidden, -1, mass=0.0)  # a static shelf above the target
    world.settle()
    r = execute_grasp(
        world.c, panda, top_down(0.55, 0.0, 0.035, 0.0), 0.05, target, [world.table], rng
    )
    assert r.outcome is Outcome.COLLISION, r.reason
    assert any(ct.body == hidden for ct in r.contacts)


@pytest.mark.parametrize(
    ("kind", "size"),
    [("box", (0.05, 0.08, 0.1)), ("can", (0.066, 0.12)), ("sphere", (0.07,))],
)
def test_oracle_grasps_succeed_on_isolated_objects(world, kind, size):
    rng = np.random.default_rng(4)
    body = world.add(kind, size, (0.52, -0.08), yaw=0.6)
    world.settle()
    grasps = oracle_grasps(world.world_mesh(body), 0.0, [], FRANKA, rng, max_grasps=8)
    assert grasps
    assert all(w <= FRANKA.max_width - OracleParams().width_margin for _, w, _ in grasps)
    attempts = execute_candidates(world.c, world.panda, grasps, body, [world.table], rng)
    assert attempts[-1].outcome is Outcome.SUCCESS, [a.reason for a in attempts]
    last = attempts[-1]
    assert last.lifted_height > 0.5 * GraspParams().lift_height
    assert 0.0 < last.finger_gap < FRANKA.max_width


def test_widths_never_exceed_the_gripper():
    rng = np.random.default_rng(5)
    too_wide = trimesh.creation.box((0.1, 0.1, 0.1))
    too_wide.apply_translation([0.5, 0.0, 0.05])
    assert oracle_grasps(too_wide, rng=rng) == []
    for mesh in (
        trimesh.creation.box((0.076, 0.03, 0.08)),
        trimesh.creation.cylinder(0.037, 0.1, sections=48),
        trimesh.creation.icosphere(3, 0.0375),
    ):
        mesh.apply_translation([0.5, 0.0, -mesh.bounds[0][2]])
        for _, w, s in oracle_grasps(mesh, rng=rng):
            assert 0.0 < w <= FRANKA.max_width
            assert 0.0 <= s <= 1.0


def _trial(seed: int):
    w = MiniWorld()
    try:
        rng = np.random.default_rng(seed)
        body = w.add("can", (0.06, 0.1), (0.6, 0.1), yaw=0.2)
        w.add("box", (0.05, 0.05, 0.08), (0.48, -0.05), yaw=0.4)
        w.settle()
        others = [b for b in w.meshes if b != body]
        grasps = oracle_grasps(
            w.world_mesh(body), 0.0, [w.world_mesh(b) for b in others], FRANKA, rng, max_grasps=5
        )
        attempts = execute_candidates(w.c, w.panda, grasps, body, [w.table, *others], rng)
        pose = w.c.getBasePositionAndOrientation(body)
        return [g[0].tolist() for g in grasps], [(a.outcome, a.sim_steps) for a in attempts], pose
    finally:
        w.close()


def test_same_seed_same_outcome():
    a, b = _trial(7), _trial(7)
    assert a == b
    assert a[1][-1][0] is Outcome.SUCCESS
