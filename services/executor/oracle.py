"""Oracle grasps from the true mesh and pose (benchmarks and the demo, not the method).

All inputs and outputs are in the world frame (metres, z up, table top at ``table_z``); grasp
poses follow ``scgrasp.grippers``: TCP origin, +Z approach, +X closing.

Algorithm (``oracle_grasps``):
1. sample surface points + outward normals; from each, cast rays into the object along directions
   inside the friction cone around the inward normal; the exit point is the opposite contact;
   keep pairs whose exit normal is inside the cone too and whose width fits the gripper;
2. for each pair: approach directions perpendicular to the closing axis, starting from the one
   closest to straight down and rotated about the axis; a few depths (TCP pushed further along
   the approach so more of the object is between the pads);
3. "close" the pads by ray casting from both finger faces over a grid on the pad: the first hits
   are the real contacts; recentre the TCP between them, re-test the cone at those contacts and
   take the width there;
4. reject fingertips closer than ``fingertip_clearance`` to the table, then check the gripper's
   collision boxes (``GripperSpec.collision_boxes`` at the commanded opening, swept back over the
   pre-grasp stand-off) against the object, the obstacles and the table;
5. score = antipodal quality, closeness of the centre of mass to the closing line, verticality
   and pad coverage; order in-cone (top-down within ``top_down_cone_deg``) grasps first, then
   the others, each by score, with a small pose NMS.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np
import open3d as o3d
import trimesh

from scgrasp.grippers import FRANKA, Box, GripperSpec

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OracleParams:
    """Oracle settings (metres, degrees where named).

    Attributes:
        n_points: surface samples.
        rays_per_point: ray directions per sample (the first along the inward normal).
        friction_cone_deg: half-angle of the friction cone used for antipodality.
        width_margin: widths above ``max_width - width_margin`` are rejected.
        min_width: thinner than this is not graspable.
        open_margin: commanded opening = min(width + open_margin, max_width) (as the executor).
        approach_angles_deg: rotations about the closing axis from the most downward approach.
        depths: TCP shifts along the approach beyond the contact midpoint.
        pad_y / pad_z: pad grid in the grasp frame (y across the finger, z along the approach)
            used to find the first contacts while closing.
        fingertip_clearance: lowest finger-box corner must be this far above the table.
        clearance: box surface points must be this far above the table.
        point_spacing: spacing of the points sampled on the collision boxes (palm).
        finger_spacing: the same on the fingers (below the thinnest wall to be grasped, 3 mm).
        pregrasp_distance: the boxes are swept back this far along -Z (the approach path).
        box_inflation: the collision boxes grow by this much, m: the palm on every side (the real
            hand's palm reaches ~4 mm closer to the TCP than the spec's box), the fingers on every
            side but their inner (pad) face. This is the clearance kept from meshes.
        coarse_spacing: point spacing of the cheap batched pre-check, m.
        batch: candidates per pre-check batch.
        max_batches: cap on pre-check batches (bounds the run time when little is feasible).
        top_down_cone_deg: approaches within this angle of straight down are preferred.
        com_scale: length scale of the centre-of-mass term (the lever arm of gravity about the
            closing axis, i.e. the torque the pads must resist by torsional friction alone).
        max_lever: grasps whose gravity lever arm about the closing axis exceeds this are
            dropped (kept only when no grasp is nearer), m.
        weights: antipodal, centre of mass, verticality, pad coverage.
        nms_distance / nms_angle_deg: two grasps closer than both are duplicates.
        max_collision_checks: cap on collision-checked candidates.
    """

    n_points: int = 500
    rays_per_point: int = 4
    friction_cone_deg: float = 17.0
    width_margin: float = 0.003
    min_width: float = 0.002
    open_margin: float = 0.02
    approach_angles_deg: tuple[float, ...] = (0.0, 20.0, -20.0, 40.0, -40.0, 65.0, -65.0, 90.0)
    depths: tuple[float, ...] = (-0.012, -0.006, 0.0, 0.01, 0.02)
    pad_y: tuple[float, ...] = (-0.008, 0.0, 0.008)
    pad_z: tuple[float, ...] = (0.008, -0.004, -0.016, -0.028)
    fingertip_clearance: float = 0.004
    clearance: float = 0.0015
    point_spacing: float = 0.004
    finger_spacing: float = 0.0025
    pregrasp_distance: float = 0.10
    box_inflation: float = 0.005
    coarse_spacing: float = 0.008
    batch: int = 64
    max_batches: int = 40
    top_down_cone_deg: float = 40.0
    com_scale: float = 0.04
    max_lever: float = 0.035
    weights: tuple[float, float, float, float] = (0.3, 0.3, 0.25, 0.15)
    nms_distance: float = 0.01
    nms_angle_deg: float = 20.0
    max_collision_checks: int = 150

    def as_dict(self) -> dict:
        """All parameters as plain Python values."""
        return asdict(self)


def _scene(meshes: list[trimesh.Trimesh]) -> o3d.t.geometry.RaycastingScene:
    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(
            o3d.core.Tensor(np.asarray(m.vertices, dtype=np.float32)),
            o3d.core.Tensor(np.asarray(m.faces, dtype=np.uint32)),
        )
    return scene


def _cast(scene, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) hit distance (inf on a miss) and (N, 3) unit normals at the hits."""
    rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
    ans = scene.cast_rays(o3d.core.Tensor(rays))
    t = ans["t_hit"].numpy().astype(float)
    n = ans["primitive_normals"].numpy().astype(float)
    return t, n


def _perp_basis(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two (N, 3) unit vectors perpendicular to the (N, 3) unit vectors ``v`` and each other."""
    helper = np.where(np.abs(v[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    b1 = np.cross(v, helper)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    return b1, np.cross(v, b1)


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation of (N, 3) ``v`` about (N, 3) unit ``axis`` by ``angle`` rad."""
    c, s = np.cos(angle), np.sin(angle)
    dot = np.sum(axis * v, axis=1, keepdims=True)
    return v * c + np.cross(axis, v) * s + axis * dot * (1 - c)


def box_surface_points(box: Box, spacing: float) -> np.ndarray:
    """(N, 3) points on the surface of ``box`` (grasp frame), at most ``spacing`` m apart."""
    c, s = np.asarray(box.center), np.asarray(box.size)
    axes = [np.linspace(-h / 2, h / 2, max(2, int(np.ceil(h / spacing)) + 1)) for h in s]
    pts = []
    for k in range(3):
        i, j = [a for a in range(3) if a != k]
        gi, gj = np.meshgrid(axes[i], axes[j], indexing="ij")
        for sign in (-1.0, 1.0):
            p = np.zeros((gi.size, 3))
            p[:, i], p[:, j], p[:, k] = gi.ravel(), gj.ravel(), sign * s[k] / 2
            pts.append(p)
    return np.concatenate(pts) + c


def swept_boxes(
    gripper: GripperSpec, opening: float, sweep: float, inflation: float = 0.0
) -> list[Box]:
    """The gripper boxes at ``opening`` extended by ``sweep`` m back along -Z and grown by
    ``inflation`` m on every side (grasp frame): the volume they pass through on the straight
    approach from the pre-grasp."""
    out = []
    for k, b in enumerate(gripper.collision_boxes(opening)):
        cx, cy, cz = b.center
        sx, sy, sz = (v + 2 * inflation for v in b.size)
        if k < 2:  # fingers: keep the inner pad face where it is
            sx -= inflation
            cx += np.sign(cx) * inflation / 2
        out.append(Box((cx, cy, cz - sweep / 2), (sx, sy, sz + sweep)))
    return out


def _frames(x: np.ndarray, z: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses from closing axes (N, 3), approach axes (N, 3) and origins (N, 3)."""
    y = np.cross(z, x)
    m = np.tile(np.eye(4), (len(x), 1, 1))
    m[:, :3, 0], m[:, :3, 1], m[:, :3, 2], m[:, :3, 3] = x, y, z, t
    return m


def oracle_grasps(
    obj_mesh_world: trimesh.Trimesh,
    table_z: float = 0.0,
    obstacle_meshes_world: list[trimesh.Trimesh] | tuple = (),
    gripper: GripperSpec = FRANKA,
    rng: np.random.Generator | None = None,
    max_grasps: int = 20,
    params: OracleParams | None = None,
) -> list[tuple[np.ndarray, float, float]]:
    """Antipodal grasps on the true object.

    Args:
        obj_mesh_world: watertight object mesh in the world frame, metres.
        table_z: table top height, m.
        obstacle_meshes_world: other objects (watertight, world frame) to avoid.
        gripper: gripper geometry (boxes, max width).
        rng: random generator (surface sampling, ray directions).
        max_grasps: at most this many grasps.

    Returns:
        list of (pose (4, 4) world TCP frame, width m, score in [0, 1]), best first: approaches
        within ``top_down_cone_deg`` of straight down first, then the rest. Widths are the object's
        extent between the pads and never exceed ``gripper.max_width - width_margin``.
    """
    p = params or OracleParams()
    rng = rng if rng is not None else np.random.default_rng(0)
    cone = np.radians(p.friction_cone_deg)
    cos_cone = np.cos(cone)
    w_max = gripper.max_width - p.width_margin
    obj_scene = _scene([obj_mesh_world])

    # 1. antipodal pairs
    pts, fidx = trimesh.sample.sample_surface(obj_mesh_world, p.n_points, seed=rng)
    nrm = np.asarray(obj_mesh_world.face_normals[fidx], dtype=float)
    k = p.rays_per_point
    pts_k = np.repeat(pts, k, axis=0)
    inward = -np.repeat(nrm, k, axis=0)
    b1, b2 = _perp_basis(inward)
    theta = rng.uniform(0.0, cone, size=len(inward))
    theta[::k] = 0.0
    phi = rng.uniform(0.0, 2 * np.pi, size=len(inward))
    d = (
        inward * np.cos(theta)[:, None]
        + (b1 * np.cos(phi)[:, None] + b2 * np.sin(phi)[:, None]) * np.sin(theta)[:, None]
    )
    t_hit, n_hit = _cast(obj_scene, pts_k + 1e-4 * d, d)
    ok = np.isfinite(t_hit) & (np.sum(n_hit * d, axis=1) > cos_cone)
    ok &= (t_hit > p.min_width) & (t_hit < w_max)
    if not ok.any():
        log.info("oracle: no antipodal pairs")
        return []
    axis = d[ok]
    mid = pts_k[ok] + axis * (t_hit[ok, None] / 2)

    # 2. approach directions and depths
    down = np.array([0.0, 0.0, -1.0])
    zb = down - (axis @ down)[:, None] * axis
    nz = np.linalg.norm(zb, axis=1, keepdims=True)
    fallback = _perp_basis(axis)[0]
    zb = np.where(nz > 1e-3, zb / np.maximum(nz, 1e-9), fallback)
    xs, zs, ts = [], [], []
    for ang in p.approach_angles_deg:
        z = _rotate(zb, axis, np.radians(ang))
        for depth in p.depths:
            xs.append(axis)
            zs.append(z)
            ts.append(mid + depth * z)
    poses = _frames(np.concatenate(xs), np.concatenate(zs), np.concatenate(ts))

    # 3. close the pads by ray casting from both finger faces
    poses, widths, quality, coverage = _close_pads(obj_scene, poses, gripper, p, cos_cone)
    if len(poses) == 0:
        log.info("oracle: no grasp survives pad closing")
        return []
    openings = np.minimum(widths + p.open_margin, gripper.max_width)

    # 4a. fingertips above the table
    keep = _lowest_finger_z(poses, openings, gripper) >= table_z + p.fingertip_clearance
    poses, widths, quality, coverage, openings = (
        a[keep] for a in (poses, widths, quality, coverage, openings)
    )
    if len(poses) == 0:
        return []

    # 4b. cheap pre-check for all: the palm's underside must be clear of the object
    keep = ~_palm_underside_hits(obj_scene, poses, gripper, p)
    poses, widths, quality, coverage, openings = (
        a[keep] for a in (poses, widths, quality, coverage, openings)
    )
    if len(poses) == 0:
        return []

    # 5. scores
    com = np.asarray(obj_mesh_world.center_mass, dtype=float)
    rel = com - poses[:, :3, 3]
    x = poses[:, :3, 0]
    dist = np.abs(np.sum(np.cross(rel, down) * x, axis=1))  # gravity lever arm about the axis
    # the pads resist gravity's torque about the closing axis by torsional friction alone:
    # grasps far from the centre of mass let long, heavy objects (hammers) swing out
    near = dist <= p.max_lever
    if near.any():
        poses, widths, quality, coverage, openings, dist = (
            a[near] for a in (poses, widths, quality, coverage, openings, dist)
        )
    vert_ang = np.arccos(np.clip(poses[:, :3, 2] @ down, -1.0, 1.0))
    q_com = np.exp(-dist / p.com_scale)
    q_vert = np.clip(1.0 - vert_ang / (np.pi / 2), 0.0, 1.0)
    wa, wc, wv, wp = p.weights
    score = wa * quality + wc * q_com + wv * q_vert + wp * coverage
    in_cone = vert_ang <= np.radians(p.top_down_cone_deg)
    order = np.lexsort((-score, ~in_cone))

    # 4c. collision boxes, in rank order, with NMS
    scene_all = _scene([obj_mesh_world, *obstacle_meshes_world])
    chosen: list[int] = []
    checks = 0
    cos_nms = np.cos(np.radians(p.nms_angle_deg))
    for start in range(0, min(len(order), p.batch * p.max_batches), p.batch):
        if len(chosen) >= max_grasps or checks >= p.max_collision_checks:
            break
        batch = order[start : start + p.batch]
        coarse = _collides_batch(
            scene_all, poses[batch], openings[batch], gripper, table_z, p, p.coarse_spacing
        )
        for i in batch[~coarse]:
            if len(chosen) >= max_grasps or checks >= p.max_collision_checks:
                break
            if any(_duplicate(poses[i], poses[j], p.nms_distance, cos_nms) for j in chosen):
                continue
            checks += 1
            if _collides_batch(
                scene_all,
                poses[i : i + 1],
                openings[i : i + 1],
                gripper,
                table_z,
                p,
                p.point_spacing,
            )[0]:
                continue
            chosen.append(i)
    log.info(
        "oracle: %d pairs, %d poses, %d checked, %d grasps",
        len(axis),
        len(poses),
        checks,
        len(chosen),
    )
    return [(poses[i].copy(), float(widths[i]), float(score[i])) for i in chosen]


def _close_pads(scene, poses, gripper, p: OracleParams, cos_cone):
    """Find first contacts of both pads; recentre the TCP between them.

    Returns the surviving (M, 4, 4) poses, (M,) widths m, (M,) antipodal quality in [0, 1] and
    (M,) fraction of pad rays that touch the object.
    """
    half = gripper.max_width / 2.0
    gy, gz = np.meshgrid(np.asarray(p.pad_y), np.asarray(p.pad_z), indexing="ij")
    grid = np.stack([gy.ravel(), gz.ravel()], axis=1)  # (G, 2)
    g = len(grid)
    n = len(poses)
    x, y, z, t = (poses[:, :3, i] for i in range(4))
    base = t[:, None, :] + grid[None, :, 0:1] * y[:, None, :] + grid[None, :, 1:2] * z[:, None, :]
    base = base.reshape(-1, 3)
    xr = np.repeat(x, g, axis=0)
    length = gripper.max_width
    tl, nl = _cast(scene, base + half * xr, -xr)  # left pad at +x, closing along -x
    tr, nr = _cast(scene, base - half * xr, xr)  # right pad at -x, closing along +x
    tl = np.where(tl < length, tl, np.inf).reshape(n, g)
    tr = np.where(tr < length, tr, np.inf).reshape(n, g)
    il, ir = np.argmin(tl, axis=1), np.argmin(tr, axis=1)
    rows = np.arange(n)
    dl, dr = tl[rows, il], tr[rows, ir]
    nl = nl.reshape(n, g, 3)[rows, il]
    nr = nr.reshape(n, g, 3)[rows, ir]
    # outward normal at the left contact should point along +x, at the right one along -x
    cl = np.sum(nl * x, axis=1)
    cr = -np.sum(nr * x, axis=1)
    width = gripper.max_width - dl - dr
    ok = np.isfinite(dl) & np.isfinite(dr) & (cl > cos_cone) & (cr > cos_cone)
    ok &= (width > p.min_width) & (width < gripper.max_width - p.width_margin)
    cone = np.arccos(cos_cone)
    ang = np.arccos(np.clip(np.minimum(cl, cr), -1.0, 1.0))
    quality = np.clip(1.0 - ang / cone, 0.0, 1.0)
    coverage = (np.isfinite(tl).sum(axis=1) + np.isfinite(tr).sum(axis=1)) / (2.0 * g)
    out = poses.copy()
    both = np.isfinite(dl) & np.isfinite(dr)
    shift = np.zeros_like(dl)
    shift[both] = (dr[both] - dl[both]) / 2.0
    out[:, :3, 3] = t + shift[:, None] * x
    return out[ok], width[ok], quality[ok], coverage[ok]


def _lowest_finger_z(poses: np.ndarray, openings: np.ndarray, gripper: GripperSpec) -> np.ndarray:
    """(N,) lowest world z of the two finger boxes' corners of each (4, 4) pose at its opening."""
    fx, fy, fz = gripper.finger_size
    z_mid = gripper.collision_boxes(0.0)[0].center[2]
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
    low = np.full(len(poses), np.inf)
    for side in (-1.0, 1.0):
        cx = side * (openings / 2.0 + fx / 2.0)  # (N,)
        corners = np.empty((len(poses), 8, 3))
        corners[:, :, 0] = cx[:, None] + signs[None, :, 0] * fx / 2
        corners[:, :, 1] = signs[None, :, 1] * fy / 2
        corners[:, :, 2] = z_mid + signs[None, :, 2] * fz / 2
        z = np.einsum("nk,nck->nc", poses[:, 2, :3], corners) + poses[:, 2, 3][:, None]
        low = np.minimum(low, z.min(axis=1))
    return low


def _collides_batch(
    scene,
    poses,
    openings,
    gripper: GripperSpec,
    table_z: float,
    p: OracleParams,
    spacing: float,
) -> np.ndarray:
    """(N,) bool: the swept, inflated gripper boxes of each (4, 4) pose at its opening reach
    inside a mesh or within ``clearance`` of the table (surface points every ``spacing`` m; the
    fingers, which pass closest to thin walls, at ``finger_spacing`` at most)."""
    chunks, owner = [], []
    for k, (pose, opening) in enumerate(zip(poses, openings, strict=True)):
        boxes = swept_boxes(gripper, float(opening), p.pregrasp_distance, p.box_inflation)
        pts = np.concatenate(
            [
                box_surface_points(b, min(spacing, p.finger_spacing) if j < 2 else spacing)
                for j, b in enumerate(boxes)
            ]
        )
        chunks.append(pts @ pose[:3, :3].T + pose[:3, 3])
        owner.append(np.full(len(pts), k))
    world = np.concatenate(chunks)
    owner = np.concatenate(owner)
    bad = world[:, 2] < table_z + p.clearance
    bad |= _inside(scene, world)
    hit = np.zeros(len(poses), dtype=bool)
    hit[owner[bad]] = True
    return hit


def _inside(scene, points: np.ndarray) -> np.ndarray:
    """(N,) bool: the (N, 3) points lie inside a (watertight) mesh of the scene.

    Occupancy by ray parity is ~100x faster than signed distance here; the margin comes from
    inflating the boxes instead."""
    occ = scene.compute_occupancy(o3d.core.Tensor(points.astype(np.float32)))
    return occ.numpy() > 0.5


def _palm_underside_hits(scene, poses, gripper: GripperSpec, p: OracleParams) -> np.ndarray:
    """(N,) bool: a 3 x 5 grid on the (inflated) palm's underside lies inside the object at the
    grasp pose (vectorised over all N poses)."""
    palm = gripper.collision_boxes(0.0)[2]
    (cx, cy, cz), (sx, sy, sz) = palm.center, palm.size
    gx, gy = np.meshgrid(
        np.linspace(-sx / 2 - p.box_inflation, sx / 2 + p.box_inflation, 3) + cx,
        np.linspace(-sy / 2 - p.box_inflation, sy / 2 + p.box_inflation, 5) + cy,
        indexing="ij",
    )
    local = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, cz + sz / 2 + p.box_inflation)], 1)
    world = np.einsum("nij,kj->nki", poses[:, :3, :3], local) + poses[:, None, :3, 3]
    return np.any(_inside(scene, world.reshape(-1, 3)).reshape(len(poses), -1), axis=1)


def _duplicate(a: np.ndarray, b: np.ndarray, dist: float, cos_ang: float) -> bool:
    if np.linalg.norm(a[:3, 3] - b[:3, 3]) > dist:
        return False
    # a parallel jaw is symmetric under a pi turn about Z: compare approach and |closing| axes
    return bool(a[:3, 2] @ b[:3, 2] > cos_ang and abs(a[:3, 0] @ b[:3, 0]) > cos_ang)
