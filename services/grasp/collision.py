"""Gripper collision geometry against point clouds and a support plane (pure numpy).

All boxes live in the grasp frame of ``scgrasp.grippers`` (TCP origin, +Z approach, +X closing).
A grasp's gripper volume is the palm and the two fingers at the commanded opening, each swept
back along -Z over the pre-grasp stand-off (the straight approach the executor drives) and grown
by an inflation margin on every side but the fingers' inner pad faces. A point cloud collides
when one of its points lies inside that volume; a plane collides when a box corner lies below
it (boxes are convex, so the corners decide exactly).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scgrasp.grippers import GripperSpec
from scgrasp.types import Plane


@dataclass(frozen=True)
class CollisionParams:
    """Margins of the collision model, metres.

    Attributes:
        sweep: the boxes are extended this far back along -Z (the executor's pre-grasp stand-off).
        inflation: boxes grow by this much on every side (fingers: not on the inner pad face),
            covering the gaps between cloud points and depth noise.
        hidden_inflation: the same against the obstacles' unseen volume (``HeightMap``).
        table_clearance: every corner of the swept (uninflated) boxes, the fingertips included,
            must stay this far above the table.
    """

    sweep: float = 0.10
    inflation: float = 0.005
    hidden_inflation: float = 0.002
    table_clearance: float = 0.004


def finger_boxes(
    gripper: GripperSpec, openings: np.ndarray, p: CollisionParams, swept: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (M, 2, 3) of the +X and -X finger boxes at (M,) openings, m,
    in the grasp frame (swept back and inflated per ``p`` when ``swept``)."""
    fx, fy, fz = gripper.finger_size
    tip = gripper.finger_tip_depth
    infl = p.inflation if swept else 0.0
    sweep = p.sweep if swept else 0.0
    half = np.asarray(openings, dtype=float)[:, None] / 2.0  # (M, 1)
    lo = np.empty((len(half), 2, 3))
    hi = np.empty((len(half), 2, 3))
    # +X finger: inner face at +opening/2, outer face fx (+ inflation) further out
    lo[:, 0, 0], hi[:, 0, 0] = half[:, 0], half[:, 0] + fx + infl
    lo[:, 1, 0], hi[:, 1, 0] = -half[:, 0] - fx - infl, -half[:, 0]
    lo[:, :, 1], hi[:, :, 1] = -fy / 2 - infl, fy / 2 + infl
    lo[:, :, 2], hi[:, :, 2] = tip - fz - sweep - infl, tip + infl
    return lo, hi


def palm_box(gripper: GripperSpec, p: CollisionParams, swept: bool = True) -> np.ndarray:
    """(2, 3) lower and upper corner of the palm box in the grasp frame."""
    palm = gripper.collision_boxes(0.0)[2]
    c, s = np.asarray(palm.center), np.asarray(palm.size)
    infl = p.inflation if swept else 0.0
    lo, hi = c - s / 2 - infl, c + s / 2 + infl
    if swept:
        lo[2] -= p.sweep
    return np.stack([lo, hi])


def outer_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, N) float32 dot products of (M, 3) ``a`` with (N, 3) ``b``, elementwise (a K = 3
    matrix product is faster without BLAS threads on a busy 2-core machine)."""
    a = np.asarray(a, dtype=np.float32)
    b = np.asarray(b, dtype=np.float32)
    out = a[:, 0:1] * b[None, :, 0]
    out += a[:, 1:2] * b[None, :, 1]
    out += a[:, 2:3] * b[None, :, 2]
    return out


def frame_coords(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(3, M, N) float32: the x, y and z coordinates of world (N, 3) points in each of the
    (M, 4, 4) grasp frames."""
    pts = np.asarray(points, dtype=np.float32)
    out = np.empty((3, len(poses), len(pts)), dtype=np.float32)
    for k in range(3):
        axis = poses[:, :3, k]  # (M, 3)
        out[k] = outer_dot(axis, pts)
        out[k] -= np.sum(axis * poses[:, :3, 3], axis=1).astype(np.float32)[:, None]
    return out


def hits_gripper(
    coords: np.ndarray,
    openings: np.ndarray,
    gripper: GripperSpec,
    p: CollisionParams,
    min_points: int = 1,
) -> np.ndarray:
    """(M,) bool: at least ``min_points`` points of grasp-frame coordinates ``coords``
    (3, M, N) lie inside grasp m's swept, inflated palm or finger boxes at opening
    ``openings[m]``."""
    if coords.shape[2] == 0 or coords.shape[1] == 0:
        return np.zeros(coords.shape[1], dtype=bool)
    x, y, z = coords
    palm = palm_box(gripper, p).astype(np.float32)
    in_palm = (
        (z > palm[0, 2])
        & (z < palm[1, 2])
        & (np.abs(y) < palm[1, 1])
        & (x > palm[0, 0])
        & (x < palm[1, 0])
    )
    lo, hi = finger_boxes(gripper, openings, p)
    lo, hi = lo.astype(np.float32), hi.astype(np.float32)
    # y and z ranges are shared by both fingers; the fingers are symmetric about x = 0
    ax = np.abs(x)
    fingers = (
        (z > lo[0, 0, 2])
        & (z < hi[0, 0, 2])
        & (np.abs(y) < hi[0, 0, 1])
        & (ax > lo[:, None, 0, 0])
        & (ax < hi[:, None, 0, 0])
    )
    if min_points <= 1:
        return in_palm.any(axis=1) | fingers.any(axis=1)
    return (in_palm | fingers).sum(axis=1) >= min_points


def plane_clearance(
    poses: np.ndarray,
    openings: np.ndarray,
    gripper: GripperSpec,
    plane: Plane,
    p: CollisionParams,
) -> np.ndarray:
    """(M,) signed height above ``plane`` (along its normal), m, of the lowest corner of each
    grasp's swept (not inflated: the plane is known exactly) palm and finger boxes.

    A box with centre c and half sizes h (grasp frame) reaches down to n . c - |n| . h along
    the plane normal n expressed in the grasp frame."""
    n = np.asarray(plane.normal, dtype=float)
    q = CollisionParams(sweep=p.sweep, inflation=0.0)
    rn = np.einsum("mij,i->mj", poses[:, :3, :3], n)  # (M, 3) the normal in each grasp frame
    base = poses[:, :3, 3] @ n - plane.offset
    lo, hi = finger_boxes(gripper, openings, q)  # (M, 2, 3)
    c, h = (lo + hi) / 2, (hi - lo) / 2
    fingers = np.einsum("mbj,mj->mb", c, rn) - np.einsum("mbj,mj->mb", h, np.abs(rn))
    palm = palm_box(gripper, q)
    pc, ph = (palm[0] + palm[1]) / 2, (palm[1] - palm[0]) / 2
    low = np.minimum(fingers.min(axis=1), rn @ pc - np.abs(rn) @ ph)
    return low + base


def table_ok(
    poses: np.ndarray,
    openings: np.ndarray,
    gripper: GripperSpec,
    plane: Plane | None,
    p: CollisionParams,
) -> np.ndarray:
    """(M,) bool: the gripper stays ``table_clearance`` above the table (all True without one)."""
    if plane is None or len(poses) == 0:
        return np.ones(len(poses), dtype=bool)
    return plane_clearance(poses, openings, gripper, plane, p) >= p.table_clearance


def lift_off_table(
    poses: np.ndarray,
    openings: np.ndarray,
    gripper: GripperSpec,
    plane: Plane | None,
    p: CollisionParams,
    margin: float,
    max_lift: float,
    min_sink: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Grasps whose gripper dips below ``table_clearance`` moved back along their approach
    until it clears by ``margin`` more, by at most ``max_lift`` m, if their approach descends at
    least ``min_sink`` m per m (its cosine to straight down) -> (poses (M, 4, 4), ok (M,) bool:
    clear now). A low object (a hammer lying flat, 26-30 mm tall) then gets the deepest
    grasp the table allows, pads over its widest section, instead of none at the deeper sampled
    depths and only shallow ones that pinch its top."""
    poses = np.array(poses, dtype=float, copy=True)
    if plane is None or len(poses) == 0:
        return poses, np.ones(len(poses), dtype=bool)
    clear = plane_clearance(poses, openings, gripper, plane, p)
    sink = -(poses[:, :3, 2] @ np.asarray(plane.normal, dtype=float))  # height lost per m of z
    need = p.table_clearance + margin - clear
    low = clear < p.table_clearance
    lift = np.where(sink >= min_sink, need / np.maximum(sink, 1e-3), np.inf)
    movable = low & (lift <= max_lift)
    poses[movable, :3, 3] -= poses[movable, :3, 2] * lift[movable, None]
    return poses, ~low | movable


# --------------------------------------------------------------------------- hidden obstacles


@dataclass(frozen=True)
class HeightMap:
    """Obstacles seen from one view, extruded down to the table: a single view sees the tops
    and the camera-facing sides of the other objects, not what lies behind and below them; an
    object resting on the table fills (roughly) the space under its visible surface.

    Attributes:
        basis: (3, 3) rows u, v, n: two in-plane axes and the table normal (up).
        offset: the table plane's offset along n, m.
        origin: (2,) (u, v) of cell (0, 0)'s corner, m.
        cell: cell size, m.
        heights: (I, J) float32 highest obstacle point per cell above the table, m (-inf: none).
    """

    basis: np.ndarray
    offset: float
    origin: np.ndarray
    cell: float
    heights: np.ndarray

    @classmethod
    def build(cls, points: np.ndarray, plane: Plane, cell: float = 0.005) -> HeightMap | None:
        """The height map of (S, 3) obstacle points over ``plane`` (None without points): each
        cell holds its highest point."""
        if len(points) == 0:
            return None
        n = np.asarray(plane.normal, dtype=float)
        helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(n, helper)
        u /= np.linalg.norm(u)
        basis = np.stack([u, np.cross(n, u), n])
        q = points @ basis.T
        origin = q[:, :2].min(axis=0) - 2 * cell
        ij = np.floor((q[:, :2] - origin) / cell).astype(int)
        shape = tuple(ij.max(axis=0) + 3)
        h = np.full(shape, -np.inf, dtype=np.float32)
        np.maximum.at(h, (ij[:, 0], ij[:, 1]), (q[:, 2] - plane.offset).astype(np.float32))
        return cls(basis, float(plane.offset), origin, cell, h)

    def below(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the (N, 3) world points lie under the obstacles' surface (and above the
        table), i.e. inside an extruded obstacle."""
        q = points @ self.basis.T
        ij = np.floor((q[:, :2] - self.origin) / self.cell).astype(int)
        inside = np.all((ij >= 0) & (ij < self.heights.shape), axis=1)
        out = np.zeros(len(points), dtype=bool)
        k = np.flatnonzero(inside)
        out[k] = (q[k, 2] - self.offset) < self.heights[ij[k, 0], ij[k, 1]]
        return out


def _box_surface(lo: np.ndarray, hi: np.ndarray, spacing: float) -> np.ndarray:
    """(P, 3) points on the surface of the box [lo, hi], at most ``spacing`` apart."""
    axes = [
        np.linspace(a, b, max(2, int(np.ceil((b - a) / spacing)) + 1))
        for a, b in zip(lo, hi, strict=True)
    ]
    pts = []
    for k in range(3):
        i, j = (a for a in range(3) if a != k)
        gi, gj = np.meshgrid(axes[i], axes[j], indexing="ij")
        for side in (lo[k], hi[k]):
            p = np.empty((gi.size, 3))
            p[:, i], p[:, j], p[:, k] = gi.ravel(), gj.ravel(), side
            pts.append(p)
    return np.concatenate(pts)


def hits_heightmap(
    poses: np.ndarray,
    openings: np.ndarray,
    gripper: GripperSpec,
    p: CollisionParams,
    hmap: HeightMap | None,
    spacing: float = 0.007,
) -> np.ndarray:
    """(M,) bool: some point on the swept boxes of grasp m (inflated by ``p.hidden_inflation``)
    lies inside the extruded obstacles of ``hmap`` (all False without one)."""
    if hmap is None or len(poses) == 0:
        return np.zeros(len(poses), dtype=bool)
    p = CollisionParams(sweep=p.sweep, inflation=p.hidden_inflation)
    palm = palm_box(gripper, p)
    palm_pts = _box_surface(palm[0], palm[1], 2 * spacing)
    lo, hi = finger_boxes(gripper, np.zeros(1), p)  # at opening 0; shifted per grasp below
    finger = [_box_surface(lo[0, k], hi[0, k], spacing) for k in range(2)]
    n_palm, n_f = len(palm_pts), len(finger[0])
    local = np.empty((len(poses), n_palm + 2 * n_f, 3))
    local[:, :n_palm] = palm_pts
    local[:, n_palm : n_palm + n_f] = finger[0]
    local[:, n_palm + n_f :] = finger[1]
    half = np.asarray(openings, dtype=float)[:, None] / 2
    local[:, n_palm : n_palm + n_f, 0] += half
    local[:, n_palm + n_f :, 0] -= half
    rot = poses[:, None, :3, :3]
    world = poses[:, None, :3, 3] + local[..., 0:1] * rot[..., 0]
    world += local[..., 1:2] * rot[..., 1]
    world += local[..., 2:3] * rot[..., 2]
    return hmap.below(world.reshape(-1, 3)).reshape(len(poses), -1).any(axis=1)
