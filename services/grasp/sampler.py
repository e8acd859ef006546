"""Antipodal grasp candidates on an object's points, and the pads closed on them (pure numpy).

World frame throughout (metres, z up); grasp poses follow ``scgrasp.grippers`` (TCP origin,
+Z approach, +X closing).

1. ``prepare_object``: the object as (N, 3) points with unit outward normals: sampled from a
   mesh, taken from a cloud with normals, or, for a raw cloud, outliers removed (kNN statistics)
   and normals estimated with Open3D (oriented away from the centroid);
2. ``propose``: from seed points, closing axes along the inward normal (one more tilted inside
   the friction cone, and the inward normal levelled where that is inside the cone); the
   opposite contact is the first point near that ray (within the aperture) whose normal is
   antipodal; without one (the far side of a partial cloud is missing) the candidate centre is
   guessed from the farthest point near the ray. Approach directions are perpendicular to the
   axis, from the most downward one rotated about it, at a few depths;
3. ``close_pads``: the pads close on the points between them (the finger's y extent and the pad's
   z extent): the first contacts are the extreme points along X; the TCP is recentred between
   them and the width is their distance; contact-normal alignment, pad coverage and contact
   depth come from the points within a band of each contact.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh

from scgrasp.grippers import GripperSpec
from scgrasp.types import PointCloud, TriMesh
from services.grasp.collision import outer_dot

log = logging.getLogger(__name__)

DOWN = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class SamplerParams:
    """Candidate sampling and pad closing (metres, degrees where named).

    Attributes:
        n_work: object points kept for proposals and closing.
        n_close: of those, the ones the pads close on.
        n_collide: of those, the ones checked against the gripper boxes (self-collision).
        n_mesh_samples: points sampled on a mesh input.
        n_seeds: seed points for antipodal rays.
        friction_cone_deg: half-angle of the friction cone (the hard antipodal test uses it on
            the better contact and ``weak_cone_deg`` on the worse one).
        weak_cone_deg: loosest accepted angle between the worse contact's normal and the axis.
        estimated_cone_deg / estimated_weak_cone_deg: the same for estimated normals (a partial
            cloud: the far side is unseen and edge normals are blurred).
        ray_radius: points closer than this to a ray count as on it.
        min_width: thinner grasps are rejected.
        width_margin: widths above ``max_width - width_margin`` are rejected.
        open_margin: commanded opening = min(width + open_margin, max_width) (as the executor).
        default_half_width: centre offset from a seed when its ray meets no point.
        approach_angles_deg: rotations about the closing axis from the most downward approach.
        depths: TCP shifts along the approach beyond the guessed centre.
        seed_vertical_weight: sampling weight of a seed with a vertical normal, relative to 1
            more for a horizontal one.
        level_axes: each seed also proposes its inward normal levelled (horizontal), where
            that lies inside the friction cone and the normal tilts at least
            ``level_min_tilt_deg`` from the horizontal.
        max_candidates: cap on closed candidates (latency).
        pad_length: length of the pad along Z, from the fingertip back, m.
        contact_band: points within this distance (along X) of an extreme are its contact.
        normals_knn: neighbours for normal estimation.
        outlier_knn / outlier_std: statistical outlier removal of raw clouds.
    """

    n_work: int = 1024
    n_close: int = 640
    n_collide: int = 512
    n_mesh_samples: int = 2048
    n_seeds: int = 160
    friction_cone_deg: float = 25.0
    weak_cone_deg: float = 45.0
    estimated_cone_deg: float = 50.0
    estimated_weak_cone_deg: float = 85.0
    ray_radius: float = 0.004
    min_width: float = 0.003
    width_margin: float = 0.003
    open_margin: float = 0.02
    default_half_width: float = 0.02
    approach_angles_deg: tuple[float, ...] = (0.0, 25.0, -25.0, 50.0, -50.0, 80.0, -80.0)
    depths: tuple[float, ...] = (-0.015, -0.007, 0.0, 0.012)
    seed_vertical_weight: float = 0.15
    level_axes: bool = True
    level_min_tilt_deg: float = 5.0
    max_candidates: int = 600
    pad_length: float = 0.042
    contact_band: float = 0.003
    normals_knn: int = 20
    outlier_knn: int = 20
    outlier_std: float = 2.0


@dataclass(frozen=True)
class ObjectPoints:
    """The object as the generator sees it (world frame).

    Attributes:
        points: (N, 3) float64 surface points, m.
        normals: (N, 3) float64 unit outward normals.
        estimated: the normals were estimated (their sign is then unreliable).
        centroid: (3,) centre of mass estimate, m.
    """

    points: np.ndarray
    normals: np.ndarray
    estimated: bool
    centroid: np.ndarray

    @property
    def zmin(self) -> float:
        return float(self.points[:, 2].min())

    @property
    def height(self) -> float:
        return float(np.ptp(self.points[:, 2]))


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def prepare_object(
    cloud: PointCloud | None,
    mesh: TriMesh | None,
    p: SamplerParams,
    rng: np.random.Generator,
) -> ObjectPoints:
    """The object's working points and normals from a mesh (preferred) or a cloud."""
    if mesh is not None:
        tm = trimesh.Trimesh(mesh.vertices.astype(float), mesh.faces, process=False)
        pts, fidx = trimesh.sample.sample_surface(tm, p.n_mesh_samples, seed=rng)
        nrm = np.asarray(tm.face_normals[fidx], dtype=float)
        centroid = tm.center_mass if tm.is_watertight and tm.volume > 1e-9 else pts.mean(0)
        obj = ObjectPoints(np.asarray(pts, float), nrm, False, np.asarray(centroid, float))
    else:
        pts = np.asarray(cloud.points, dtype=float)
        if cloud.normals is not None:
            nrm = _unit(np.asarray(cloud.normals, dtype=float))
            obj = ObjectPoints(pts, nrm, False, pts.mean(0))
        else:
            obj = _estimate_normals(pts, p, rng)
    keep = rng.permutation(len(obj.points))[: p.n_work]  # random order, at most n_work
    return ObjectPoints(obj.points[keep], obj.normals[keep], obj.estimated, obj.centroid)


def _estimate_normals(pts: np.ndarray, p: SamplerParams, rng: np.random.Generator) -> ObjectPoints:
    """Outliers removed, normals by Open3D (kNN PCA), oriented away from the centroid."""
    if len(pts) > 4 * p.n_work:
        pts = pts[rng.choice(len(pts), 4 * p.n_work, replace=False)]
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    if len(pts) > p.outlier_knn * 2:
        pcd, _ = pcd.remove_statistical_outlier(p.outlier_knn, p.outlier_std)
    if len(pcd.points) >= 3:
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(min(p.normals_knn, len(pcd.points))))
        pts = np.asarray(pcd.points)
        nrm = _unit(np.asarray(pcd.normals))
    else:
        pts = np.asarray(pcd.points) if len(pcd.points) else pts
        nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    centroid = pts.mean(0)
    flip = np.sum((pts - centroid) * nrm, axis=1) < 0
    nrm[flip] *= -1.0
    return ObjectPoints(pts, nrm, True, centroid)


def _perp(v: np.ndarray) -> np.ndarray:
    """(N, 3) unit vectors perpendicular to the (N, 3) unit vectors ``v``."""
    helper = np.where(np.abs(v[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    return _unit(np.cross(v, helper))


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation of (N, 3) ``v`` about (N, 3) unit ``axis`` by ``angle`` rad."""
    c, s = np.cos(angle), np.sin(angle)
    dot = np.sum(axis * v, axis=1, keepdims=True)
    return v * c + np.cross(axis, v) * s + axis * dot * (1 - c)


def frames(x: np.ndarray, z: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(M, 4, 4) grasp poses from closing axes (M, 3), approach axes (M, 3) and TCPs (M, 3)."""
    m = np.tile(np.eye(4), (len(x), 1, 1))
    m[:, :3, 0], m[:, :3, 1], m[:, :3, 2], m[:, :3, 3] = x, np.cross(z, x), z, t
    return m


@dataclass(frozen=True)
class Proposals:
    """Candidate grasps before closing: poses (M, 4, 4), guessed widths (M,) m, and whether
    each came from a found antipodal pair (M,) bool."""

    poses: np.ndarray
    widths: np.ndarray
    paired: np.ndarray


def propose(
    obj: ObjectPoints, gripper: GripperSpec, p: SamplerParams, rng: np.random.Generator
) -> Proposals:
    """Antipodal-ray proposals with approach rotations and depths (see the module doc)."""
    pts, nrm = obj.points, obj.normals
    n = len(pts)
    # favour seeds with horizontal normals: their closing axes allow top-down approaches
    w = p.seed_vertical_weight + (1.0 - np.abs(nrm[:, 2]))
    seeds = rng.choice(n, min(p.n_seeds, n), replace=False, p=w / w.sum())
    cone = np.radians(p.friction_cone_deg)
    inward = -nrm[seeds]
    # a second direction per seed, tilted inside the friction cone
    phi = rng.uniform(0, 2 * np.pi, len(seeds))
    b1 = _perp(inward)
    b2 = np.cross(inward, b1)
    theta = rng.uniform(0.3, 1.0, len(seeds)) * cone
    tilted = inward * np.cos(theta)[:, None] + np.sin(theta)[:, None] * (
        b1 * np.cos(phi)[:, None] + b2 * np.sin(phi)[:, None]
    )
    # and a level one where that is inside the cone: a horizontal closing axis is what a
    # top-down approach needs on an object lying low (a tilted axis tilts the approach, and the
    # lower finger's outer corner then meets the table before the pads reach the object)
    level = inward * np.array([1.0, 1.0, 0.0])
    nl = np.linalg.norm(level, axis=1)
    # (only where the normal tilts: a level one would repeat its own ray)
    use = (nl > np.cos(cone)) & (nl < np.cos(np.radians(p.level_min_tilt_deg))) & p.level_axes
    level = level[use] / nl[use, None]
    origin = np.concatenate([pts[seeds], pts[seeds], pts[seeds[use]]])
    d = np.concatenate([inward, tilted, level])
    w_max = gripper.max_width - p.width_margin
    # ray coordinates of every point by matrix products: t along d, perp2 off the ray
    t = outer_dot(d, pts) - np.sum(d * origin, axis=1).astype(np.float32)[:, None]  # (S, N)
    rel2 = np.sum(pts * pts, axis=1).astype(np.float32)[None, :] - 2 * outer_dot(origin, pts)
    rel2 += np.sum(origin * origin, axis=1).astype(np.float32)[:, None]
    perp2 = rel2 - t * t
    near = (perp2 < p.ray_radius**2) & (t > p.min_width) & (t < w_max)
    align = outer_dot(d, nrm)  # exit normals point along d
    partner = near & (align > np.cos(cone))
    t_pair = np.where(partner, t, np.inf).min(axis=1)
    paired = np.isfinite(t_pair)
    t_far = np.where(near, t, -np.inf).max(axis=1)
    t_guess = np.where(np.isfinite(t_far), t_far, 2 * p.default_half_width)
    width = np.where(paired, t_pair, t_guess)
    centre = origin + d * (width / 2)[:, None]

    zb = DOWN - (d @ DOWN)[:, None] * d
    nz = np.linalg.norm(zb, axis=1, keepdims=True)
    zb = np.where(nz > 1e-3, zb / np.maximum(nz, 1e-9), _perp(d))
    xs, zs, ts, ws, ps = [], [], [], [], []
    for ang in p.approach_angles_deg:
        z = _rotate(zb, d, np.radians(ang))
        for depth in p.depths:
            xs.append(d)
            zs.append(z)
            ts.append(centre + depth * z)
            ws.append(width)
            ps.append(paired)
    poses = frames(np.concatenate(xs), np.concatenate(zs), np.concatenate(ts))
    return Proposals(poses, np.concatenate(ws), np.concatenate(ps))


@dataclass(frozen=True)
class Closed:
    """Candidates after closing the pads (all arrays over the M surviving candidates).

    Attributes:
        index: (M,) indices into the input candidates.
        poses: (M, 4, 4) recentred TCP poses, world.
        widths: (M,) distance between the first contacts, m.
        align: (M, 2) mean normal . (+X) at the +X contact and normal . (-X) at the -X one
            (1: the outward normal faces the pad; <= 0: it does not).
        coverage: (M, 2) fraction of a 3 x 4 pad grid touched by each contact.
        depth: (M,) mean contact position along the pad, 0 = fingertip, 1 = pad end.
        between: (M,) fraction of the object's points between the pads.
        band_count: (M,) points in the sparser contact band.
    """

    index: np.ndarray
    poses: np.ndarray
    widths: np.ndarray
    align: np.ndarray
    coverage: np.ndarray
    depth: np.ndarray
    between: np.ndarray
    band_count: np.ndarray


def close_pads(
    obj: ObjectPoints, poses: np.ndarray, gripper: GripperSpec, p: SamplerParams
) -> Closed:
    """Close the pads of the (M, 4, 4) candidates on the object's points. Candidates whose
    width does not fit are dropped; the survivors' TCPs are recentred between the contacts."""
    fy = gripper.finger_size[1]
    tip = gripper.finger_tip_depth
    m_all = len(poses)
    pts = obj.points[: p.n_close]  # the working points are in random order
    # the slab between the pads: z first (one dense pass), then x and y only where it holds
    z = outer_dot(poses[:, :3, 2], pts)
    z -= np.sum(poses[:, :3, 2] * poses[:, :3, 3], axis=1).astype(np.float32)[:, None]
    flat = np.flatnonzero((z > tip - p.pad_length) & (z < tip))  # grouped by candidate
    zs = z.ravel()[flat]
    rows, cols = np.divmod(flat, len(pts))
    del z
    t32 = poses[:, :3, 3].astype(np.float32)
    rel = pts.astype(np.float32)[cols] - t32[rows]
    ys = np.einsum("kj,kj->k", rel, poses[:, :3, 1].astype(np.float32)[rows])
    keep = np.abs(ys) < fy / 2
    rows, cols, zs, ys, rel = rows[keep], cols[keep], zs[keep], ys[keep], rel[keep]
    xs = np.einsum("kj,kj->k", rel, poses[:, :3, 0].astype(np.float32)[rows])
    keep = np.abs(xs) < gripper.max_width / 2
    rows, cols, xs, ys, zs = rows[keep], cols[keep], xs[keep], ys[keep], zs[keep]
    counts = np.bincount(rows, minlength=m_all)
    has = counts > 0
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])[has]
    xmax = np.full(m_all, -np.inf)
    xmin = np.full(m_all, np.inf)
    if len(xs):
        xmax[has] = np.maximum.reduceat(xs, starts)
        xmin[has] = np.minimum.reduceat(xs, starts)
    width = xmax - xmin
    ok = np.isfinite(width) & (width > p.min_width) & (width < gripper.max_width - p.width_margin)
    idx = np.flatnonzero(ok)
    m = len(idx)
    if m == 0:
        e = np.zeros((0,))
        return Closed(idx, poses[:0], e, np.zeros((0, 2)), np.zeros((0, 2)), e, e, e)
    # keep the slab points of the surviving candidates, renumbered 0..m-1
    new_id = np.full(m_all, -1)
    new_id[idx] = np.arange(m)
    sel = ok[rows]
    r, c, xs, ys, zs = new_id[rows[sel]], cols[sel], xs[sel], ys[sel], zs[sel]
    shift = (xmax[idx] + xmin[idx]) / 2
    out = poses[idx].copy()
    out[:, :3, 3] += shift[:, None] * out[:, :3, 0]
    xs = xs - shift[r]
    half = width[idx] / 2
    nx = np.sum(obj.normals[c] * out[r, :3, 0], axis=1)  # outward normals: +x at the +X pad
    gy = np.clip(((ys + fy / 2) / fy * 3).astype(int), 0, 2)
    gz = np.clip(((tip - zs) / p.pad_length * 4).astype(int), 0, 3)
    cell = gy * 4 + gz
    align = np.empty((m, 2))
    cover = np.empty((m, 2))
    counts = np.empty((m, 2))
    depth_sum = np.zeros(m)
    for k, band in enumerate((xs > half[r] - p.contact_band, xs < -half[r] + p.contact_band)):
        rb = r[band]
        cnt = np.bincount(rb, minlength=m)
        counts[:, k] = cnt
        sign = 1.0 if k == 0 else -1.0
        align[:, k] = np.bincount(rb, weights=sign * nx[band], minlength=m) / np.maximum(cnt, 1)
        occ = np.zeros(m * 12, dtype=bool)
        occ[rb * 12 + cell[band]] = True
        cover[:, k] = occ.reshape(m, 12).mean(axis=1)
        depth_sum += np.bincount(rb, weights=tip - zs[band], minlength=m) / np.maximum(cnt, 1)
    depth = depth_sum / 2 / p.pad_length
    between = np.bincount(r, minlength=m) / len(pts)
    return Closed(idx, out, width[idx], align, cover, depth, between, counts.min(axis=1))
