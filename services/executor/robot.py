"""The simulated Franka Panda: URDF loading, finger physics, and inverse kinematics.

Frames and units: metres, radians, world frame z up with the Panda base at the origin.
Quaternions are (x, y, z, w). A grasp pose is the project's TCP frame (``scgrasp.grippers``):
+Z approach, +X closing. The Panda's hand link is that frame rotated by ``FRANKA.hand_yaw`` about
+Z and moved ``FRANKA.tcp_offset`` back along -Z; link 11 (``panda_grasptarget``) is the TCP.

IK runs on a kinematic copy of the arm in a private DIRECT client, so it never moves the robot in
the world the caller simulates.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from scgrasp.grippers import FRANKA, GripperSpec

log = logging.getLogger(__name__)

ARM_JOINTS: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6)
FINGER_JOINTS: tuple[int, int] = (9, 10)
HAND_LINK = 8
TCP_LINK = 11
FINGER_LINKS: tuple[int, int] = (9, 10)
BASE_LINK = -1

# Link pairs that can actually collide with each other (URDF_USE_SELF_COLLISION_EXCLUDE_ALL_PARENTS
# turns off every ancestor pair in the simulation, which in a serial chain is all of them, so the
# planner checks these explicitly). Adjacent links and the permanently touching link7/hand and
# hand/finger pairs are left out.
SELF_COLLISION_PAIRS: tuple[tuple[int, int], ...] = tuple(
    [(a, b) for a in (4, 5, 6, 8, 9, 10) for b in (-1, 0, 1, 2)] + [(a, 3) for a in (6, 8, 9, 10)]
)


@dataclass(frozen=True)
class PandaParams:
    """Everything that defines the simulated Panda. All values SI (m, rad, N, s).

    Attributes:
        urdf: path inside ``pybullet_data``.
        home_q: (7,) home joint angles: hand pointing down with the TCP at about (0.21, 0, 0.45),
            behind the workspace and above the camera's line of sight to the objects.
        finger_force: force limit of EACH finger joint, N. The real Franka Hand grips with 70 N
            continuous; the two jaws press on the object with equal and opposite forces, so each
            prismatic joint gets the full 70 N (the squeeze is 70 N, not 140 N).
        finger_speed: closing / opening speed of each finger, m/s (Franka Hand: ~0.05 m/s).
        finger_max: travel of each finger joint, m (URDF: 0.04). Pad gap = 2 * joint - pad offset.
        pad_gap_offset: full-open joint sum minus the real pad gap (0.08 - 0.0778), m.
        finger_lateral_friction: pad friction (rubber ~1.0; PyBullet multiplies it by the object's
            own coefficient, so the effective friction is the object's).
        finger_spinning_friction: URDF value kept, multiplied by the object's (small) value.
        finger_contact_stiffness / finger_contact_damping: stiff pads (URDF's 3e4 lets the fingers
            sink 1-4 mm into objects; 1e6 / 1e3 cuts it to ~0.05 mm).
        arm_forces: (7,) joint force/torque limits, N m (URDF efforts 87 / 12).
        arm_max_velocity: (7,) joint velocity limits, rad/s (URDF: 2.175 / 2.61).
        ik_max_iterations / ik_residual: pybullet IK settings per call.
        ik_refinements: IK calls per seed, each restarted from the previous answer.
        ik_random_restarts: extra seeds drawn around the task-like seed when the fixed ones fail.
        ik_give_up_after: stop after this many seeds converged to the pose outside the limits.
        ik_pos_tol: FK position check, m. ik_ang_tol: FK orientation check, rad.
        joint_limit_margin: keep IK answers this far inside the joint limits, rad.
    """

    urdf: str = "franka_panda/panda.urdf"
    home_q: tuple[float, ...] = (0.0, -1.1, 0.0, -2.6, 0.0, 1.64, math.pi / 4.0)
    finger_force: float = 70.0
    finger_speed: float = 0.05
    finger_max: float = 0.04
    pad_gap_offset: float = 0.0022
    finger_lateral_friction: float = 1.0
    finger_spinning_friction: float = 0.1
    finger_contact_stiffness: float = 1.0e6
    finger_contact_damping: float = 1.0e3
    arm_forces: tuple[float, ...] = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
    arm_max_velocity: tuple[float, ...] = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
    ik_max_iterations: int = 100
    ik_residual: float = 1.0e-5
    ik_refinements: int = 4
    ik_random_restarts: int = 6
    ik_give_up_after: int = 5
    ik_pos_tol: float = 0.005
    ik_ang_tol: float = math.radians(3.0)
    joint_limit_margin: float = 0.01
    gripper: GripperSpec = field(default=FRANKA)

    def as_dict(self) -> dict:
        """All parameters as plain Python values."""
        d = asdict(self)
        d["gripper"] = self.gripper.name
        return d


def grasp_to_tcp_link_pose(grasp_pose: np.ndarray, gripper: GripperSpec = FRANKA) -> np.ndarray:
    """(4, 4) world pose of link 11 (``panda_grasptarget``) for a (4, 4) grasp (TCP) pose.

    Same origin; orientation rotated by ``gripper.hand_yaw`` about the grasp +Z.
    """
    rz = np.eye(4)
    rz[:3, :3] = Rotation.from_euler("z", gripper.hand_yaw).as_matrix()
    return np.asarray(grasp_pose, dtype=float) @ rz


def flip_grasp(grasp_pose: np.ndarray) -> np.ndarray:
    """The same parallel-jaw grasp rotated by pi about its approach axis (X and Y negated)."""
    g = np.array(grasp_pose, dtype=float, copy=True)
    g[:3, 0] *= -1.0
    g[:3, 1] *= -1.0
    return g


class Panda:
    """A Franka Panda in a caller's BulletClient, plus a kinematic copy for IK.

    Args:
        client: the world's physics client (never the global pybullet connection).
        params: robot parameters.
        base_position: (3,) world position of the base, m (the origin by convention).
    """

    def __init__(
        self,
        client: BulletClient,
        params: PandaParams | None = None,
        base_position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.client = client
        self.params = params or PandaParams()
        self.gripper = self.params.gripper
        self.base_position = tuple(float(v) for v in base_position)
        urdf = f"{pybullet_data.getDataPath()}/{self.params.urdf}"
        self.body = self._load(urdf)
        self._ik_client = BulletClient(connection_mode=pybullet.DIRECT)
        self._ik_body = self._ik_client.loadURDF(urdf, base_position, useFixedBase=True)
        info = [client.getJointInfo(self.body, j) for j in ARM_JOINTS]
        self.lower = np.array([i[8] for i in info])
        self.upper = np.array([i[9] for i in info])
        self.home_q = np.asarray(self.params.home_q, dtype=float)
        self._configure_fingers()
        self.reset(self.home_q, self.params.finger_max)

    # ------------------------------------------------------------------ state

    def _load(self, urdf: str) -> int:
        flags = pybullet.URDF_USE_SELF_COLLISION_EXCLUDE_ALL_PARENTS
        return self.client.loadURDF(urdf, self.base_position, useFixedBase=True, flags=flags)

    def reload(self) -> None:
        """Load the robot again into the world client, at home with the fingers open (after the
        world called ``resetSimulation``, which removes every body). The IK copy is kept."""
        self.body = self._load(f"{pybullet_data.getDataPath()}/{self.params.urdf}")
        self._configure_fingers()
        self.reset(self.home_q, self.params.finger_max)

    def _configure_fingers(self) -> None:
        p = self.params
        for link in FINGER_LINKS:
            self.client.changeDynamics(
                self.body,
                link,
                lateralFriction=p.finger_lateral_friction,
                spinningFriction=p.finger_spinning_friction,
                contactStiffness=p.finger_contact_stiffness,
                contactDamping=p.finger_contact_damping,
            )

    def reset(self, q: np.ndarray, finger: float | None = None) -> None:
        """Teleport the arm to (7,) ``q`` (rad) and each finger joint to ``finger`` (m), at rest,
        and hold there with the position controllers. For scene setup only, never during a trial.
        """
        c = self.client
        for j, v in zip(ARM_JOINTS, q, strict=True):
            c.resetJointState(self.body, j, float(v), 0.0)
        if finger is not None:
            for j in FINGER_JOINTS:
                c.resetJointState(self.body, j, float(finger), 0.0)
        self.command_arm(np.asarray(q, dtype=float))
        f = self.finger_positions().mean() if finger is None else finger
        self.command_fingers(float(f))

    def arm_q(self) -> np.ndarray:
        """(7,) current arm joint angles, rad."""
        return np.array([s[0] for s in self.client.getJointStates(self.body, ARM_JOINTS)])

    def arm_qd(self) -> np.ndarray:
        """(7,) current arm joint velocities, rad/s."""
        return np.array([s[1] for s in self.client.getJointStates(self.body, ARM_JOINTS)])

    def finger_positions(self) -> np.ndarray:
        """(2,) finger joint positions, m (0 closed, 0.04 open)."""
        return np.array([s[0] for s in self.client.getJointStates(self.body, FINGER_JOINTS)])

    def finger_velocities(self) -> np.ndarray:
        """(2,) finger joint velocities, m/s."""
        return np.array([s[1] for s in self.client.getJointStates(self.body, FINGER_JOINTS)])

    def pad_gap(self) -> float:
        """Current gap between the finger pads, m (the width the hand would report)."""
        return max(0.0, float(self.finger_positions().sum()) - self.params.pad_gap_offset)

    def finger_joint_for_width(self, width: float) -> float:
        """Finger joint position (m, each finger) that opens the pads to ``width`` (m)."""
        j = (min(width, self.gripper.max_width) + self.params.pad_gap_offset) / 2.0
        return float(np.clip(j, 0.0, self.params.finger_max))

    def save_state(self) -> list[tuple[float, float]]:
        """(position, velocity) of every joint, for ``restore_state`` after collision probing."""
        n = self.client.getNumJoints(self.body)
        return [(s[0], s[1]) for s in self.client.getJointStates(self.body, range(n))]

    def restore_state(self, state: list[tuple[float, float]]) -> None:
        """Put every joint back exactly as ``save_state`` found it."""
        for j, (pos, vel) in enumerate(state):
            self.client.resetJointState(self.body, j, pos, vel)

    def set_probe(self, q: np.ndarray, finger: float) -> None:
        """Place the arm at (7,) ``q`` and fingers at ``finger`` for a collision query only."""
        c = self.client
        for j, v in zip(ARM_JOINTS, q, strict=True):
            c.resetJointState(self.body, j, float(v))
        for j in FINGER_JOINTS:
            c.resetJointState(self.body, j, finger)

    # --------------------------------------------------------------- control

    def command_arm(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        """Position-control targets (7,) rad with optional feed-forward velocities (7,) rad/s,
        limited by the URDF forces."""
        qd = np.zeros(7) if qd is None else qd
        self.client.setJointMotorControlArray(
            self.body,
            ARM_JOINTS,
            pybullet.POSITION_CONTROL,
            targetPositions=[float(v) for v in q],
            targetVelocities=[float(v) for v in qd],
            forces=list(self.params.arm_forces),
            positionGains=[0.3] * 7,
            velocityGains=[1.0] * 7,
        )

    def command_fingers(self, joint_target: float) -> None:
        """Drive both finger joints (the URDF mimic is not enforced) towards ``joint_target`` m
        at ``finger_speed`` with ``finger_force`` each."""
        for j in FINGER_JOINTS:
            self.client.setJointMotorControl2(
                self.body,
                j,
                pybullet.POSITION_CONTROL,
                targetPosition=float(joint_target),
                force=self.params.finger_force,
                maxVelocity=self.params.finger_speed,
            )

    # ------------------------------------------------------------ kinematics

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> bool:
        """True if (7,) ``q`` lies inside the joint limits shrunk by ``margin`` rad."""
        q = np.asarray(q)
        return bool(np.all(q >= self.lower + margin) and np.all(q <= self.upper - margin))

    def fk(self, q: np.ndarray, link: int = TCP_LINK) -> np.ndarray:
        """(4, 4) world pose of ``link`` at (7,) ``q`` (on the kinematic copy)."""
        c, b = self._ik_client, self._ik_body
        for j, v in zip(ARM_JOINTS, q, strict=True):
            c.resetJointState(b, j, float(v))
        s = c.getLinkState(b, link, computeForwardKinematics=True)
        m = np.eye(4)
        m[:3, :3] = np.array(c.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        m[:3, 3] = s[4]
        return m

    def fk_grasp(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) grasp-convention TCP pose (+X closing) at (7,) ``q``."""
        rz = np.eye(4)
        rz[:3, :3] = Rotation.from_euler("z", -self.gripper.hand_yaw).as_matrix()
        return self.fk(q) @ rz

    def task_seed(self, position: np.ndarray) -> np.ndarray:
        """(7,) a task-like IK seed for a TCP near ``position`` (anchors: base yaw towards it)."""
        x, y = float(position[0]), float(position[1])
        return np.array([math.atan2(y, x), 0.3, 0.0, -2.3, 0.0, 2.6, math.pi / 4.0])

    def _seeds(self, position: np.ndarray, seed_q: np.ndarray | None, rng) -> list[np.ndarray]:
        task = self.task_seed(position)
        seeds = [task]
        if seed_q is not None:
            seeds.insert(0, np.asarray(seed_q, dtype=float))
        seeds.append(self.home_q.copy())
        side = task.copy()
        side[1], side[3], side[5] = 0.0, -1.8, 1.8
        seeds.append(side)
        rng = rng if rng is not None else np.random.default_rng(0)
        for _ in range(self.params.ik_random_restarts):
            s = task + rng.normal(0.0, 0.6, size=7)
            seeds.append(np.clip(s, self.lower, self.upper))
        return seeds

    def ik(
        self,
        grasp_pose: np.ndarray,
        seed_q: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
        allow_flip: bool = True,
    ) -> np.ndarray | None:
        """Joint angles (7,) rad that put the TCP at a (4, 4) grasp pose, or None.

        Tries ``seed_q`` (if given), a task-like seed, home, a side-grasp seed and random restarts
        around the task seed (from ``rng``); with ``allow_flip`` also the same grasp rotated by pi
        about its approach axis (a parallel jaw is symmetric). A solution must lie inside the
        joint limits (with ``joint_limit_margin``) and reproduce the pose by FK within
        ``ik_pos_tol`` and ``ik_ang_tol``. Among the valid ones the closest to ``seed_q`` (or the
        task seed) in joint space is returned.
        """
        poses = [np.asarray(grasp_pose, dtype=float)]
        if allow_flip:
            poses.append(flip_grasp(poses[0]))
        ref = np.asarray(seed_q, dtype=float) if seed_q is not None else None
        best, best_d = None, np.inf
        for pose in poses:
            q = self._ik_one(pose, seed_q, rng)
            if q is None:
                continue
            r = ref if ref is not None else self.task_seed(pose[:3, 3])
            d = float(np.abs(q - r).sum())
            if d < best_d:
                best, best_d = q, d
        return best

    def _ik_one(self, grasp_pose, seed_q, rng) -> np.ndarray | None:
        p = self.params
        target = grasp_to_tcp_link_pose(grasp_pose, self.gripper)
        pos = target[:3, 3]
        quat = Rotation.from_matrix(target[:3, :3]).as_quat()
        c, b = self._ik_client, self._ik_body
        lower = [*list(self.lower), 0.0, 0.0]
        upper = [*list(self.upper), 0.04, 0.04]
        ranges = [u - lo for u, lo in zip(upper, lower, strict=True)]
        task = self.task_seed(pos)
        out_of_limits = 0
        for seed in self._seeds(pos, seed_q, rng):
            if out_of_limits >= p.ik_give_up_after:
                break  # converges, but only outside the limits (e.g. joint 7 wound): hopeless
            q = np.asarray(seed, dtype=float)
            for _ in range(p.ik_refinements):
                for j, v in zip(ARM_JOINTS, q, strict=True):
                    c.resetJointState(b, j, float(v))
                sol = c.calculateInverseKinematics(
                    b,
                    TCP_LINK,
                    pos.tolist(),
                    quat.tolist(),
                    lowerLimits=lower,
                    upperLimits=upper,
                    jointRanges=ranges,
                    restPoses=[*list(task), 0.02, 0.02],
                    maxNumIterations=p.ik_max_iterations,
                    residualThreshold=p.ik_residual,
                )
                q = np.asarray(sol[:7], dtype=float)
                if self._fk_ok(q, target):
                    break
            if self._fk_ok(q, target):
                if self.within_limits(q, p.joint_limit_margin):
                    return q
                out_of_limits += 1
        return None

    def _fk_ok(self, q: np.ndarray, target: np.ndarray) -> bool:
        m = self.fk(q)
        if np.linalg.norm(m[:3, 3] - target[:3, 3]) > self.params.ik_pos_tol:
            return False
        r = Rotation.from_matrix(m[:3, :3].T @ target[:3, :3])
        return bool(r.magnitude() < self.params.ik_ang_tol)

    def close(self) -> None:
        """Disconnect the private IK client (the world client belongs to the caller)."""
        try:
            self._ik_client.disconnect()
        except pybullet.error:
            log.debug("IK client already disconnected")


def time_ik(panda: Panda, poses: list[np.ndarray], rng: np.random.Generator) -> tuple[float, int]:
    """(mean milliseconds per IK query, number solved) over (4, 4) ``poses``, for benchmarks."""
    t0 = time.perf_counter()
    n = sum(panda.ik(p, rng=rng) is not None for p in poses)
    return (time.perf_counter() - t0) * 1e3 / max(1, len(poses)), n
