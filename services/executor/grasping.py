"""Executing one grasp with the simulated Panda, and trying ranked candidates in order.

Sequence of ``execute_grasp`` (all motion by the joint position controllers under the URDF's
force limits, never teleported):

1. plan (nothing moves): IK for the pre-grasp (``pregrasp_distance`` back along the grasp's -Z),
   straight-line approach to the grasp and straight lift (+Z world) checked for collisions with
   everything but the target (fingers may touch it), RRTConnect from the current configuration
   to the pre-grasp with the fingers at the commanded opening; any failure -> NO_PLAN;
2. open the fingers to ``min(width + open_margin, max_width)``;
3. transit along the planned path (trapezoidal time scaling, ``transit_speed`` rad/s);
4. approach along the straight line at ``approach_speed`` m/s;
5. close at ``finger_force`` N per finger until the fingers stop (settled, not a fixed time);
6. lift ``lift_height`` m at ``lift_speed`` m/s; 7. hold ``hold_time`` s of simulated time;
8. SUCCESS if the target touches both fingers and is still lifted above the table.

Any contact of a robot link (base excluded) with a body other than the target, or of a non-finger
link with the target, during opening, transit, approach or lift aborts with COLLISION.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from enum import StrEnum

import numpy as np
from pybullet_utils.bullet_client import BulletClient

from .planner import PlannerParams, plan, straight_line
from .robot import BASE_LINK, FINGER_LINKS, Panda, flip_grasp

log = logging.getLogger(__name__)


class Outcome(StrEnum):
    """Result of one attempt."""

    SUCCESS = "SUCCESS"
    NO_PLAN = "NO_PLAN"
    COLLISION = "COLLISION"
    GRASP_FAILED = "GRASP_FAILED"


@dataclass(frozen=True)
class GraspParams:
    """Everything that defines a grasp attempt (SI units: m, s, rad, N).

    Attributes:
        pregrasp_distance: pre-grasp stand-off along the grasp's -Z, m.
        open_margin: opening beyond the grasp width, m (capped at the gripper's max_width).
        transit_speed_fraction: joint speed cap as a fraction of the URDF velocity limits.
        accel_time: ramp time of the trapezoidal profile, s.
        approach_speed: TCP speed on the straight approach, m/s.
        lift_height: lift after closing, m (world +Z).
        lift_speed: TCP speed while lifting, m/s.
        hold_time: simulated hold after the lift, s; success is judged after it.
        settle_tol: joint error that counts as "arrived", rad.
        settle_timeout: longest wait for the arm to arrive after a trajectory, s.
        finger_settle_speed: finger speed below which the fingers count as stopped, m/s.
        finger_settle_time: how long they must stay stopped, s.
        close_timeout: longest closing time, s.
        min_gap: pad gap below which the hand closed on nothing, m.
        lifted_fraction: the target must have risen by this fraction of ``lift_height``.
        table_z: table top height, m (the target's lowest point must be above it + 5 mm).
        drop_check_period: how often the hold checks for a drop, s.
        planner: motion-planning settings.
    """

    pregrasp_distance: float = 0.10
    open_margin: float = 0.02
    transit_speed_fraction: float = 0.5
    accel_time: float = 0.3
    approach_speed: float = 0.05
    lift_height: float = 0.17
    lift_speed: float = 0.10
    hold_time: float = 5.0
    settle_tol: float = 0.002
    settle_timeout: float = 1.0
    finger_settle_speed: float = 0.001
    finger_settle_time: float = 0.1
    close_timeout: float = 3.0
    min_gap: float = 0.002
    lifted_fraction: float = 0.5
    table_z: float = 0.0
    drop_check_period: float = 0.25
    planner: PlannerParams = field(default_factory=PlannerParams)

    def as_dict(self) -> dict:
        """All parameters as plain Python values (planner settings nested)."""
        return asdict(self)


@dataclass
class ContactRecord:
    """One robot contact: phase, robot link, other body / link, world position (3,) m, normal
    force N, signed distance m."""

    phase: str
    robot_link: int
    body: int
    link: int
    position: tuple[float, float, float]
    normal_force: float
    distance: float


@dataclass
class AttemptResult:
    """One grasp attempt.

    Attributes:
        outcome: SUCCESS / NO_PLAN / COLLISION / GRASP_FAILED.
        reason: human-readable cause.
        phase: the phase that decided the outcome ("plan", "open", "transit", "approach",
            "close", "lift", "hold", "done").
        grasp_pose: (4, 4) the requested TCP pose, world frame.
        width: requested width, m. opening: commanded pad opening, m.
        plan_time_s: wall time of IK + planning, s.
        exec_time_s: simulated time of the execution, s.
        wall_time_s: wall time of the whole attempt, s.
        sim_steps: simulation steps taken.
        finger_gap: pad gap at the end, m.
        lifted_height: rise of the target's centre of mass at the end, m.
        contacts: robot contacts that mattered (collisions) and a sample of the grasp contacts.
        candidate_index: position in the candidate list (``execute_candidates``).
    """

    outcome: Outcome
    reason: str
    phase: str
    grasp_pose: np.ndarray
    width: float
    opening: float = 0.0
    plan_time_s: float = 0.0
    exec_time_s: float = 0.0
    wall_time_s: float = 0.0
    sim_steps: int = 0
    finger_gap: float = 0.0
    lifted_height: float = 0.0
    contacts: list[ContactRecord] = field(default_factory=list)
    candidate_index: int = 0

    def as_dict(self) -> dict:
        """Plain-Python view (pose as nested lists, outcome as its name)."""
        d = asdict(self)
        d["outcome"] = self.outcome.value
        d["grasp_pose"] = np.asarray(self.grasp_pose).tolist()
        return d


class _Abort(Exception):
    def __init__(self, outcome: Outcome, reason: str) -> None:
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


@dataclass
class _Plan:
    transit: list[np.ndarray]
    approach: list[np.ndarray]
    lift: list[np.ndarray]
    finger_joint: float


def time_parametrize(
    path: Sequence[np.ndarray],
    vmax: np.ndarray,
    accel_time: float,
    min_segment_time: float = 0.0,
) -> np.ndarray:
    """(N,) times, s, for the N waypoints of ``path`` under a trapezoidal speed profile.

    The path parameter advances at most at the rate where the fastest joint moves at ``vmax``
    (7,) rad/s (each segment also lasts at least ``min_segment_time`` s), ramping up and down
    over ``accel_time`` s.
    """
    q = np.asarray(path, dtype=float)
    seg = np.maximum(np.max(np.abs(np.diff(q, axis=0)) / vmax, axis=1), min_segment_time)
    u = np.concatenate([[0.0], np.cumsum(seg)])  # path parameter in "seconds at full speed"
    total = u[-1]
    if total <= 0:
        return np.zeros(len(q))
    ta = accel_time
    if total >= ta:  # trapezoid: ramps cover ta/2 of u each
        t_total = total + ta
        t = np.empty_like(u)
        for i, ui in enumerate(u):
            if ui <= ta / 2:
                t[i] = np.sqrt(2 * ui * ta)
            elif ui <= total - ta / 2:
                t[i] = ta + (ui - ta / 2)
            else:
                t[i] = t_total - np.sqrt(max(0.0, 2 * (total - ui) * ta))
        return t
    # triangle: peak rate r = sqrt(total / ta) < 1, reached at t_half = r * ta
    r = np.sqrt(total / ta)
    th = r * ta
    t = np.where(
        u <= total / 2,
        np.sqrt(2 * u * ta),
        2 * th - np.sqrt(np.maximum(0.0, 2 * (total - u) * ta)),
    )
    return t


class _Executor:
    """Holds one attempt's world state: stepping, contact monitoring, counters."""

    def __init__(
        self,
        client: BulletClient,
        panda: Panda,
        target: int,
        params: GraspParams,
        result: AttemptResult,
        step_fn: Callable[[], None] | None = None,
    ) -> None:
        self.c = client
        self._step = step_fn or client.stepSimulation
        self.panda = panda
        self.target = target
        self.p = params
        self.r = result
        self.dt = float(client.getPhysicsEngineParameters()["fixedTimeStep"])
        self.phase = "plan"
        self.collision_phases = {"open", "transit", "approach", "lift"}
        self._grasp_contacts_logged = 0

    def step(self) -> None:
        """One simulation step, then the contact check of the current phase."""
        self._step()
        self.r.sim_steps += 1
        self.r.exec_time_s += self.dt
        for pt in self.c.getContactPoints(bodyA=self.panda.body):
            other, link = pt[2], pt[3]
            if other == self.panda.body or link == BASE_LINK:
                continue
            if pt[9] <= 0.0 and pt[8] >= 0.0:
                continue
            allowed = other == self.target and link in FINGER_LINKS
            if allowed:
                if self._grasp_contacts_logged < 4 and self.phase in ("close", "hold"):
                    self._grasp_contacts_logged += 1
                    self.r.contacts.append(self._record(pt))
                continue
            self.r.contacts.append(self._record(pt))
            if self.phase in self.collision_phases:
                what = "the target" if other == self.target else f"body {other}"
                raise _Abort(Outcome.COLLISION, f"robot link {link} hit {what} during {self.phase}")

    def _record(self, pt) -> ContactRecord:
        return ContactRecord(
            self.phase,
            int(pt[3]),
            int(pt[2]),
            int(pt[4]),
            tuple(float(v) for v in pt[6]),
            float(pt[9]),
            float(pt[8]),
        )

    def follow(self, path: list[np.ndarray], vmax: np.ndarray, min_seg: float) -> None:
        """Track ``path`` with position + velocity targets, then wait until settled."""
        times = time_parametrize(path, vmax, self.p.accel_time, min_seg)
        q = np.asarray(path, dtype=float)
        qd = np.zeros_like(q)
        if len(q) > 1:
            dtimes = np.maximum(np.diff(times), 1e-9)
            vel = np.diff(q, axis=0) / dtimes[:, None]
            qd[1:-1] = 0.5 * (vel[:-1] + vel[1:])
        n_steps = int(np.ceil(times[-1] / self.dt))
        for k in range(1, n_steps + 1):
            t = min(k * self.dt, times[-1])
            qt = np.array([np.interp(t, times, q[:, j]) for j in range(7)])
            qdt = np.array([np.interp(t, times, qd[:, j]) for j in range(7)])
            self.panda.command_arm(qt, qdt)
            self.step()
        self.panda.command_arm(q[-1])
        self.settle_arm(q[-1])

    def settle_arm(self, goal: np.ndarray) -> None:
        """Step until the arm is within ``settle_tol`` of ``goal`` and nearly still."""
        for _ in range(int(self.p.settle_timeout / self.dt)):
            err = np.max(np.abs(self.panda.arm_q() - goal))
            if err < self.p.settle_tol and np.max(np.abs(self.panda.arm_qd())) < 0.02:
                return
            self.step()
        log.debug("arm did not settle in %.2f s (err %.4f rad)", self.p.settle_timeout, err)

    def move_fingers(self, joint_target: float, timeout: float) -> None:
        """Command the fingers and step until they stop moving (or ``timeout`` s)."""
        self.panda.command_fingers(joint_target)
        need = max(1, int(self.p.finger_settle_time / self.dt))
        still = 0
        for k in range(int(timeout / self.dt)):
            self.step()
            v = np.max(np.abs(self.panda.finger_velocities()))
            near = np.max(np.abs(self.panda.finger_positions() - joint_target)) < 1e-4
            still = still + 1 if (v < self.p.finger_settle_speed or near) else 0
            if still >= need and k * self.dt >= self.p.finger_settle_time:
                return

    def finger_contacts(self) -> set[int]:
        """Finger links currently touching the target."""
        pts = self.c.getContactPoints(bodyA=self.panda.body, bodyB=self.target)
        return {pt[3] for pt in pts if pt[3] in FINGER_LINKS}


def _vmax(panda: Panda, fraction: float) -> np.ndarray:
    return fraction * np.asarray(panda.params.arm_max_velocity, dtype=float)


def _plan_attempt(
    panda: Panda,
    grasp_pose: np.ndarray,
    finger_joint: float,
    grip_joint: float,
    target: int,
    obstacles: list[int],
    rng: np.random.Generator,
    params: GraspParams,
) -> tuple[_Plan | None, str]:
    """Plan without moving anything: (plan, "ok") or (None, reason)."""
    reasons = []
    start_q = panda.arm_q()
    variants = [np.asarray(grasp_pose, dtype=float), flip_grasp(grasp_pose)]
    solved = []
    for g in variants:
        pre = g.copy()
        pre[:3, 3] = g[:3, 3] - params.pregrasp_distance * g[:3, 2]
        q_pre = panda.ik(pre, rng=rng, allow_flip=False)
        if q_pre is None:
            reasons.append("no IK for the pre-grasp")
            continue
        solved.append((float(np.abs(q_pre - panda.task_seed(g[:3, 3])).sum()), g, pre, q_pre))
    solved.sort(key=lambda s: s[0])
    pp = params.planner
    for _, g, pre, q_pre in solved:
        approach = straight_line(
            panda, q_pre, pre, g, [*obstacles, target], finger_joint, [target], pp, rng
        )
        if approach.path is None:
            reasons.append(f"approach: {approach.reason}")
            continue
        lifted = g.copy()
        lifted[2, 3] += params.lift_height
        lift = straight_line(
            panda,
            approach.path[-1],
            g,
            lifted,
            [*obstacles, target],
            grip_joint,
            [target],
            pp,
            rng,
        )
        if lift.path is None:
            reasons.append(f"lift: {lift.reason}")
            continue
        transit = plan(panda, start_q, q_pre, [*obstacles, target], finger_joint, rng, pp)
        if transit.path is None:
            reasons.append(f"transit: {transit.reason}")
            continue
        return _Plan(transit.path, approach.path, lift.path, finger_joint), "ok"
    return None, "; ".join(reasons) if reasons else "no IK"


def execute_grasp(
    client: BulletClient,
    panda: Panda,
    grasp_pose: np.ndarray,
    width: float,
    target_body: int,
    obstacle_bodies: Sequence[int],
    rng: np.random.Generator,
    params: GraspParams | None = None,
    step_fn: Callable[[], None] | None = None,
) -> AttemptResult:
    """Plan and execute one grasp in the world simulated by ``client``.

    Args:
        client: the world's physics client (the Panda lives in it).
        panda: the robot, at rest (normally at home).
        grasp_pose: (4, 4) TCP pose in the world frame (+Z approach, +X closing).
        width: expected object width between the pads, m.
        target_body: body id of the object to pick.
        obstacle_bodies: every other body the robot must avoid, the table included.
        rng: seeds IK restarts and the planner.
        params: attempt settings.
        step_fn: advances the simulation one fixed step (default ``client.stepSimulation``;
            pass e.g. ``lambda: world.step()`` so the world's clock counts the steps).

    Returns:
        AttemptResult. NO_PLAN attempts leave the world exactly as they found it.
    """
    params = params or GraspParams()
    t_wall = time.perf_counter()
    obstacles = [int(b) for b in obstacle_bodies if b not in (target_body, panda.body)]
    max_w = panda.gripper.max_width
    opening = float(min(width + params.open_margin, max_w))
    result = AttemptResult(
        Outcome.NO_PLAN, "", "plan", np.asarray(grasp_pose), float(width), opening=opening
    )
    finger_joint = panda.finger_joint_for_width(opening)
    grip_joint = panda.finger_joint_for_width(max(0.0, min(width, max_w)))
    t0 = time.perf_counter()
    attempt_plan, reason = _plan_attempt(
        panda, grasp_pose, finger_joint, grip_joint, target_body, obstacles, rng, params
    )
    result.plan_time_s = time.perf_counter() - t0
    if attempt_plan is None:
        result.reason = reason
        result.wall_time_s = time.perf_counter() - t_wall
        result.finger_gap = panda.pad_gap()
        return result

    ex = _Executor(client, panda, target_body, params, result, step_fn)
    z0 = float(client.getBasePositionAndOrientation(target_body)[0][2])
    vmax = _vmax(panda, params.transit_speed_fraction)
    pp = params.planner
    try:
        ex.phase = "open"
        ex.move_fingers(finger_joint, timeout=2.0)
        ex.phase = "transit"
        ex.follow(attempt_plan.transit, vmax, 0.0)
        ex.phase = "approach"
        ex.follow(attempt_plan.approach, vmax, pp.approach_step / params.approach_speed)
        ex.phase = "close"
        ex.move_fingers(0.0, timeout=params.close_timeout)
        gap = panda.pad_gap()
        if gap < params.min_gap:
            raise _Abort(Outcome.GRASP_FAILED, f"closed on nothing (gap {gap * 1e3:.1f} mm)")
        ex.phase = "lift"
        ex.follow(attempt_plan.lift, vmax, pp.approach_step / params.lift_speed)
        ex.phase = "hold"
        _hold(ex, params)
        ex.phase = "done"
        _judge(ex, z0, params)
    except _Abort as a:
        result.outcome, result.reason = a.outcome, a.reason
    result.phase = ex.phase
    result.finger_gap = panda.pad_gap()
    result.lifted_height = float(client.getBasePositionAndOrientation(target_body)[0][2]) - z0
    result.wall_time_s = time.perf_counter() - t_wall
    log.info(
        "grasp %s (%s) in %.2f s wall, %d steps",
        result.outcome.value,
        result.reason,
        result.wall_time_s,
        result.sim_steps,
    )
    return result


def _hold(ex: _Executor, params: GraspParams) -> None:
    n = round(params.hold_time / ex.dt)
    period = max(1, int(params.drop_check_period / ex.dt))
    lost = 0
    for k in range(1, n + 1):
        ex.step()
        if k % period == 0:
            lost = lost + 1 if not ex.finger_contacts() else 0
            if lost >= 2:
                raise _Abort(Outcome.GRASP_FAILED, f"dropped during hold at {k * ex.dt:.2f} s")


def _judge(ex: _Executor, z0: float, params: GraspParams) -> None:
    fingers = ex.finger_contacts()
    z = float(ex.c.getBasePositionAndOrientation(ex.target)[0][2])
    low = float(ex.c.getAABB(ex.target)[0][2])
    if len(fingers) < 2:
        raise _Abort(Outcome.GRASP_FAILED, f"target touches {len(fingers)} finger(s) after hold")
    if z - z0 < params.lifted_fraction * params.lift_height or low < params.table_z + 0.005:
        raise _Abort(Outcome.GRASP_FAILED, f"target not lifted (rise {z - z0:.3f} m)")
    ex.r.outcome, ex.r.reason = Outcome.SUCCESS, f"held {params.hold_time:.1f} s after the lift"


def execute_candidates(
    client: BulletClient,
    panda: Panda,
    candidates: Sequence[tuple],
    target_body: int,
    obstacle_bodies: Sequence[int],
    rng: np.random.Generator,
    params: GraspParams | None = None,
    step_fn: Callable[[], None] | None = None,
) -> list[AttemptResult]:
    """Try ``candidates`` in order until one plans; execute that one and stop.

    Args:
        candidates: sequence of (pose (4, 4), width m[, score]) in ranked order.
        Other arguments: as ``execute_grasp``.

    Returns:
        Every attempt made: zero or more NO_PLAN attempts, then at most one executed attempt
        (SUCCESS / COLLISION / GRASP_FAILED) which is the last.
    """
    attempts = []
    for i, cand in enumerate(candidates):
        pose, width = cand[0], float(cand[1])
        r = execute_grasp(
            client, panda, pose, width, target_body, obstacle_bodies, rng, params, step_fn
        )
        r.candidate_index = i
        attempts.append(r)
        if r.outcome is not Outcome.NO_PLAN:
            break
    return attempts
