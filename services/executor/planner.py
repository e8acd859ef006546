"""Collision checking and motion planning for the simulated Panda.

Joint space: (7,) radians. Collision queries use ``getClosestPoints`` in the world client with the
robot posed at the probed configuration; the robot's true joint state is saved before and
restored bit-exactly after every query batch, and no simulation step happens in between, so
planning never disturbs the world.

Planning: OMPL RRTConnect (ompl 2.0.1, nanobind bindings) in the 7-D joint box, a plain Python
validity checker, a limit on validity checks (with a wall-clock backstop), a fixed number of
random shortcut tries, then linear interpolation to a maximum joint step. OMPL's global seed is
re-drawn from the injected numpy RNG before each query, which makes plans reproducible for a seed
(OMPL logs an error about re-seeding, silenced here; the sequence is still deterministic,
measured). RRTConnect stops at its first solution, so its limit only decides when to give up.
Both the give-up and the shortcutting are bounded by counts, not a clock, so a loaded machine
plans the same paths, gives up on the same queries and leaves the RNG in the same state as an
idle one.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .robot import BASE_LINK, FINGER_LINKS, SELF_COLLISION_PAIRS, Panda

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlannerParams:
    """Motion-planning settings (SI units).

    Attributes:
        check_limit: RRTConnect gives up after this many validity checks in one query. A count:
            the AMD host of session 31 ran 3,500-3,700 checks/s in normal clutter when idle
            and 300/s beside a 2-thread training run, so session 30's 1.5 s of wall clock gave
            up after ~5,400 checks on the one and ~450 on the other. 5,000 is ~1.4 s idle; a
            solved query in the tests' walled scene takes 75-190.
        time_limit: wall-clock backstop per RRTConnect query, s (only a hang should reach it).
        shortcut_tries: random shortcut attempts after RRTConnect (0 skips them). A count, not a
            time budget: until session 28 it was 0.1 s of wall clock, so the path, and every draw
            from the RNG after it, depended on the machine's load.
        margin: clearance demanded between robot links and obstacles / table, m.
        self_margin: clearance demanded between non-adjacent robot links, m.
        resolution: OMPL longest valid segment as a fraction of the joint box diagonal.
        interp_step: max joint change between consecutive waypoints of the returned path, rad.
        approach_step: Cartesian spacing of waypoints on straight-line moves, m.
        approach_max_joint_jump: max joint change between consecutive straight-line waypoints,
            rad (larger means IK jumped branches).
        approach_margin: clearance for straight-line moves against non-target bodies, m.
        joint_margin: configurations closer than this to a joint limit are invalid, rad.
    """

    check_limit: int = 5000
    time_limit: float = 20.0
    shortcut_tries: int = 50
    margin: float = 0.005
    self_margin: float = 0.002
    resolution: float = 0.005
    interp_step: float = 0.02
    approach_step: float = 0.005
    approach_max_joint_jump: float = 0.15
    approach_margin: float = 0.002
    joint_margin: float = 0.005

    def as_dict(self) -> dict:
        """All parameters as plain Python values."""
        return asdict(self)


@dataclass
class PlanResult:
    """Outcome of one query.

    Attributes:
        path: list of (7,) joint configurations, rad, start to goal; None on failure.
        reason: "ok" or why it failed.
        plan_time_s: wall time of the whole query, s.
        checks: validity checks run.
    """

    path: list[np.ndarray] | None
    reason: str
    plan_time_s: float
    checks: int = 0


@dataclass
class CollisionChecker:
    """Validity of arm configurations in the world client.

    Attributes:
        panda: the robot (its world client is used for the queries).
        obstacles: body ids that no robot link may approach (table included by the caller).
        finger_joint: finger joint position used while probing, m (the commanded opening).
        margin: clearance against ``obstacles``, m.
        self_margin: clearance between non-adjacent links, m.
        allowed_finger_bodies: bodies that the finger links (only) may touch.
        joint_margin: distance kept from the joint limits, rad.
    """

    panda: Panda
    obstacles: list[int]
    finger_joint: float
    margin: float = 0.005
    self_margin: float = 0.002
    allowed_finger_bodies: list[int] = field(default_factory=list)
    joint_margin: float = 0.005
    checks: int = 0

    def collisions(self, q: np.ndarray) -> list[tuple[int, int, int]]:
        """(robot link, other body, other link) triples closer than the margins at (7,) ``q``.

        The caller must save/restore the robot state around a batch of calls (``probe``).
        """
        c, robot = self.panda.client, self.panda.body
        self.panda.set_probe(q, self.finger_joint)
        hits = []
        for a, b in SELF_COLLISION_PAIRS:
            if c.getClosestPoints(robot, robot, self.self_margin, linkIndexA=a, linkIndexB=b):
                hits.append((a, robot, b))
                return hits
        for body in self.obstacles:
            for pt in c.getClosestPoints(robot, body, self.margin):
                link = pt[3]
                if link == BASE_LINK:
                    continue
                if body in self.allowed_finger_bodies and link in FINGER_LINKS:
                    continue
                hits.append((link, body, pt[4]))
                return hits
        return hits

    def is_valid(self, q: np.ndarray) -> bool:
        """True if (7,) ``q`` is inside the limits and collision-free (no state restore)."""
        self.checks += 1
        if not self.panda.within_limits(q, self.joint_margin):
            return False
        return not self.collisions(q)


class _Probe:
    """Context manager: save the robot's joint state, restore it on exit."""

    def __init__(self, panda: Panda) -> None:
        self.panda = panda

    def __enter__(self) -> _Probe:
        self.state = self.panda.save_state()
        return self

    def __exit__(self, *exc) -> None:
        self.panda.restore_state(self.state)


def probe(panda: Panda) -> _Probe:
    """``with probe(panda): ...`` runs collision queries and leaves the robot exactly as it was."""
    return _Probe(panda)


def interpolate(path: list[np.ndarray], max_step: float) -> list[np.ndarray]:
    """Linear interpolation of a joint path so no joint moves more than ``max_step`` rad between
    consecutive waypoints. Returns a list of (7,) arrays including both ends."""
    out = [np.asarray(path[0], dtype=float)]
    for a, b in itertools.pairwise(path):
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / max_step)))
        for k in range(1, n + 1):
            out.append(a + (b - a) * (k / n))
    return out


def _segment_valid(checker: CollisionChecker, a: np.ndarray, b: np.ndarray, step: float) -> bool:
    n = max(1, int(np.ceil(np.max(np.abs(b - a)) / step)))
    return all(checker.is_valid(a + (b - a) * (k / n)) for k in range(n + 1))


def _shortcut(
    checker: CollisionChecker,
    path: list[np.ndarray],
    rng: np.random.Generator,
    tries_max: int,
    step: float,
) -> list[np.ndarray]:
    """Random shortcutting, ``tries_max`` tries (waypoint i to j replaced by a valid segment).

    A pair found invalid is not checked again until the path changes, and the loop ends once
    every pair two or more waypoints apart is known invalid (a 3-waypoint path: after one check).
    """
    path = [np.asarray(q, dtype=float) for q in path]
    invalid: set[tuple[int, int]] = set()
    tries = 0
    while len(path) > 2 and tries < tries_max:
        if len(invalid) == (len(path) - 1) * (len(path) - 2) // 2:
            break
        tries += 1
        i, j = (int(k) for k in sorted(rng.choice(len(path), size=2, replace=False)))
        if j - i < 2 or (i, j) in invalid:
            continue
        if _segment_valid(checker, path[i], path[j], step):
            path = path[: i + 1] + path[j:]
            invalid.clear()
        else:
            invalid.add((i, j))
    return path


def plan(
    panda: Panda,
    start_q: np.ndarray,
    goal_q: np.ndarray,
    obstacles: list[int],
    finger_joint: float,
    rng: np.random.Generator,
    params: PlannerParams | None = None,
) -> PlanResult:
    """Collision-free joint path from (7,) ``start_q`` to (7,) ``goal_q``, rad.

    Args:
        panda: the robot in the world client.
        obstacles: body ids the whole robot must keep ``params.margin`` from (the table, the
            target and the other objects).
        finger_joint: finger joint position during the motion, m.
        rng: seeds OMPL (one draw per query) and the shortcutting.

    Returns:
        PlanResult with ``path`` a list of (7,) arrays spaced at most ``interp_step`` rad, or
        None with ``reason`` one of "start invalid: ...", "goal invalid: ...", "no path found".
    """
    params = params or PlannerParams()
    t0 = time.perf_counter()
    start_q = np.asarray(start_q, dtype=float)
    goal_q = np.asarray(goal_q, dtype=float)
    checker = CollisionChecker(
        panda,
        list(obstacles),
        finger_joint,
        params.margin,
        params.self_margin,
        joint_margin=params.joint_margin,
    )
    seed = int(rng.integers(1, 2**31 - 1))
    with probe(panda):
        for name, q in (("start", start_q), ("goal", goal_q)):
            if not panda.within_limits(q, params.joint_margin):
                return PlanResult(None, f"{name} invalid: joint limits", time.perf_counter() - t0)
            hits = checker.collisions(q)
            if hits:
                return PlanResult(
                    None, f"{name} invalid: collision {hits[0]}", time.perf_counter() - t0
                )
        # Straight joint-space segment first: cheap, and the common case in open space.
        step = params.resolution * float(np.linalg.norm(panda.upper - panda.lower))
        if _segment_valid(checker, start_q, goal_q, step):
            path = [start_q, goal_q]
        else:
            path = _ompl_plan(panda, checker, start_q, goal_q, seed, params)
            if path is None:
                return PlanResult(None, "no path found", time.perf_counter() - t0, checker.checks)
            if params.shortcut_tries > 0:
                path = _shortcut(checker, path, rng, params.shortcut_tries, step)
    path = interpolate(path, params.interp_step)
    return PlanResult(path, "ok", time.perf_counter() - t0, checker.checks)


def _ompl_plan(
    panda: Panda,
    checker: CollisionChecker,
    start_q: np.ndarray,
    goal_q: np.ndarray,
    seed: int,
    params: PlannerParams,
) -> list[np.ndarray] | None:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(seed)
    finally:
        ou.setLogLevel(level)
    space = ob.RealVectorStateSpace(7)
    bounds = ob.RealVectorBounds(7)
    for i in range(7):
        bounds.setLow(i, float(panda.lower[i] + params.joint_margin))
        bounds.setHigh(i, float(panda.upper[i] - params.joint_margin))
    space.setBounds(bounds)
    space.setLongestValidSegmentFraction(params.resolution)
    ss = og.SimpleSetup(space)

    def valid(s) -> bool:
        return checker.is_valid(np.array([s[i] for i in range(7)]))

    ss.setStateValidityChecker(valid)
    start, goal = space.allocState(), space.allocState()
    for i in range(7):
        start[i] = float(start_q[i])
        goal[i] = float(goal_q[i])
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(ss.getSpaceInformation()))
    spent, deadline = checker.checks, time.perf_counter() + params.time_limit

    def give_up() -> bool:
        return checker.checks - spent >= params.check_limit or time.perf_counter() > deadline

    ou.setLogLevel(ou.LOG_WARN)
    try:
        solved = ss.solve(ob.PlannerTerminationCondition(give_up))
    finally:
        ou.setLogLevel(level)
    if not solved or not ss.haveExactSolutionPath():
        return None
    p = ss.getSolutionPath()
    return [np.array([p.getState(k)[i] for i in range(7)]) for k in range(p.getStateCount())]


@dataclass
class StraightResult:
    """A straight-line Cartesian move.

    Attributes:
        path: (7,) joint configurations from the start pose to the end pose; None on failure.
        reason: "ok" or why it failed.
        poses: (4, 4) TCP poses the path passes through, one per waypoint.
    """

    path: list[np.ndarray] | None
    reason: str
    poses: list[np.ndarray] = field(default_factory=list)


def straight_line(
    panda: Panda,
    start_q: np.ndarray,
    start_pose: np.ndarray,
    end_pose: np.ndarray,
    obstacles: list[int],
    finger_joint: float,
    allowed_finger_bodies: list[int],
    params: PlannerParams | None = None,
    rng: np.random.Generator | None = None,
    check_collisions: bool = True,
) -> StraightResult:
    """Joint path that moves the TCP on a straight line from ``start_pose`` to ``end_pose``.

    Each waypoint (every ``approach_step`` m, orientation slerped) is solved by IK seeded with the
    previous one and must stay within ``approach_max_joint_jump`` of it. With ``check_collisions``
    every waypoint must keep ``approach_margin`` from ``obstacles``, except that the finger links
    may touch ``allowed_finger_bodies`` (the grasp target).

    Args:
        start_q: (7,) joint angles at ``start_pose``, rad.
        start_pose, end_pose: (4, 4) grasp-convention TCP poses in the world frame.
    """
    from scipy.spatial.transform import Rotation, Slerp

    params = params or PlannerParams()
    dist = float(np.linalg.norm(end_pose[:3, 3] - start_pose[:3, 3]))
    n = max(1, int(np.ceil(dist / params.approach_step)))
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix([start_pose[:3, :3], end_pose[:3, :3]]))
    checker = CollisionChecker(
        panda,
        list(obstacles),
        finger_joint,
        params.approach_margin,
        params.self_margin,
        allowed_finger_bodies=list(allowed_finger_bodies),
        joint_margin=params.joint_margin,
    )
    q = np.asarray(start_q, dtype=float)
    path, poses = [q], [np.asarray(start_pose, dtype=float)]
    with probe(panda):
        for k in range(1, n + 1):
            t = k / n
            pose = np.eye(4)
            pose[:3, :3] = slerp([t]).as_matrix()[0]
            pose[:3, 3] = start_pose[:3, 3] + t * (end_pose[:3, 3] - start_pose[:3, 3])
            q_next = panda.ik(pose, seed_q=q, rng=rng, allow_flip=False)
            if q_next is None:
                return StraightResult(None, f"no IK at {t:.2f} of the line")
            if np.max(np.abs(q_next - q)) > params.approach_max_joint_jump:
                return StraightResult(None, f"IK branch jump at {t:.2f} of the line")
            if check_collisions:
                hits = checker.collisions(q_next)
                if hits:
                    return StraightResult(None, f"blocked at {t:.2f} of the line: {hits[0]}")
            q = q_next
            path.append(q)
            poses.append(pose)
    return StraightResult(path, "ok", poses)
