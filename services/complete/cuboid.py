"""Cuboid shape prior for box-like categories: the completion snapped to a box where the
observation says it is one.

Why: the box model's completions fit the observed points (1.0-1.7 mm mean |SDF|) but their hidden
part is a rounded blob, turned away from the faces the camera saw (bench complete, normal
clutter: footprints 10-20 degrees off the visible edges, F@5 0.64-0.85 at 2.4-5.5 mm Chamfer).
A box's visible faces fix its orientation and most of its extent; the completion supplies the
rest. No library fits an oriented box to a partial view with a known up direction (Open3D's
``OrientedBoundingBox`` and trimesh's ``bounding_box_oriented`` bound the points they are given,
so the observed half of a box gets a half-box, and their orientation is the minimum volume's, not
the faces'), so the fit is written here, in the table frame (z up, z = 0 on the table):

1. **Yaw** about the vertical from the observed points' normals (Open3D, oriented to the camera):
   the side faces' horizontal normals, folded modulo 90 degrees (the 4-phi circular mean);
   without enough side-face points, the minimum-area rectangle of the observed footprint
   (``trimesh.bounds.oriented_bounds_2D``).
2. **Extent** along each of the three axes: the union of the observed points' range (robust
   percentiles) and the completion's, the latter moment-matched from the inside points of the
   completed SDF grid (a uniform box of half-width ``sqrt(3)`` standard deviations about their
   mean: exact for a box, the box of equal spread for a blob). A bottom within
   ``table_snap_m`` of the table is put on the table.
3. **Acceptance**: the observed points must lie on the cuboid (median and 90th-percentile
   distance under ``max_median_m`` / ``max_p90_m``) and their normals must be the cuboid's
   (``min_aligned`` of them within ``align_deg`` of a face normal). A gable-top carton, a box
   leaning on something or any object that is not a gravity-aligned box fails and keeps the
   model's completion.

All lengths metres, world frame unless said otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh


@dataclass(frozen=True)
class CuboidConfig:
    """Settings of ``fit_cuboid``. Lengths metres, angles degrees."""

    normal_neighbours: int = 24
    max_points: int = 2048  # observed points used (a random subset beyond this)
    side_max_abs_nz: float = 0.34  # a side-face normal: |n_z| under this (within ~20 deg)
    min_side_points: int = 30
    min_side_fraction: float = 0.05
    min_side_coherence: float = 0.5  # resultant length of the 4-phi mean, else the footprint
    percentile: float = 0.5  # robust observed extremes: this and 100 - this percentile
    table_snap_m: float = 0.015
    max_median_m: float = 0.003
    max_p90_m: float = 0.0035
    align_deg: float = 25.0
    min_aligned: float = 0.80
    min_inside_points: int = 8
    # observed points with a face's normal (at least this many and this fraction), on the side
    # of its plane the camera is on: that face was seen
    min_face_points: int = 20
    min_face_fraction: float = 0.01
    free_step_m: float = 0.002
    # a cross-section of an unseen side is probed on a k x k grid, ``free_inset_m`` inside its
    # edges; more than ``free_max_fraction`` of it seen empty ends the box (a box is solid:
    # behind its far top edge the camera sees only a thin band under the top, so a small
    # fraction already says the box cannot reach that far)
    free_section_points: int = 12
    free_inset_m: float = 0.001
    free_max_fraction: float = 0.02


@dataclass(frozen=True)
class Cuboid:
    """A box: ``center`` (3,), ``axes`` (3, 3) whose columns are its unit axes (the last one the
    table's up), ``half`` (3,) half-extents along them. World frame, metres."""

    center: np.ndarray
    axes: np.ndarray
    half: np.ndarray

    def local(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> the box frame (centre at 0, axes along x, y, z)."""
        return (np.asarray(points, dtype=float) - self.center) @ self.axes

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distance of world points to the box surface, negative inside."""
        q = np.abs(self.local(points)) - self.half
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)

    def mesh(self) -> trimesh.Trimesh:
        """The box as 12 outward triangles, world frame."""
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = self.axes, self.center
        return trimesh.creation.box(extents=2.0 * self.half, transform=m)


@dataclass(frozen=True)
class CuboidFit:
    """Result of ``fit_cuboid``.

    Attributes:
        cuboid: the fitted box (None when no fit was possible).
        accepted: whether it passed the acceptance tests (use it instead of the completion).
        reason: why not, when not accepted ("" otherwise).
        yaw_source: "side_normals" or "footprint".
        median_m, p90_m: distance of the observed points to its surface.
        aligned_fraction: of the observed normals within ``align_deg`` of a face normal.
        seen_faces: the faces placed by their observed points ("+z" the top, "-u", ...).
    """

    cuboid: Cuboid | None
    accepted: bool
    reason: str = ""
    yaw_source: str = ""
    median_m: float = float("nan")
    p90_m: float = float("nan")
    aligned_fraction: float = float("nan")
    seen_faces: tuple[str, ...] = ()

    def summary(self) -> dict:
        """JSON-able description (for ``CompletionResult.metadata``)."""
        out = {
            "accepted": self.accepted,
            "reason": self.reason,
            "yaw_source": self.yaw_source,
            "median_mm": round(1e3 * self.median_m, 3),
            "p90_mm": round(1e3 * self.p90_m, 3),
            "aligned_fraction": round(self.aligned_fraction, 4),
            "seen_faces": list(self.seen_faces),
        }
        if self.cuboid is not None:
            out["extents_mm"] = [round(float(2e3 * h), 2) for h in self.cuboid.half]
            out["center"] = [round(float(c), 5) for c in self.cuboid.center]
            out["yaw_deg"] = round(
                float(np.degrees(np.arctan2(self.cuboid.axes[1, 0], self.cuboid.axes[0, 0]))), 2
            )
        return out


def upright_axes(yaw: float) -> np.ndarray:
    """(3, 3) columns: a box's axes turned ``yaw`` radians about the up axis (the last column)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def camera_oriented_normals(points: np.ndarray, camera: np.ndarray, neighbours: int) -> np.ndarray:
    """(N, 3) unit normals of a single-view cloud (Open3D PCA normals, flipped to the camera)."""
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=float)))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(neighbours))
    pc.orient_normals_towards_camera_location(np.asarray(camera, dtype=float))
    return np.asarray(pc.normals)


def _yaw(points_t: np.ndarray, normals_t: np.ndarray, cfg: CuboidConfig) -> tuple[float, str]:
    """Yaw (radians, in [-pi/4, pi/4)) of the box's first axis, and where it came from."""
    side = np.abs(normals_t[:, 2]) < cfg.side_max_abs_nz
    if side.sum() >= max(cfg.min_side_points, cfg.min_side_fraction * len(normals_t)):
        n = normals_t[side]
        w = np.hypot(n[:, 0], n[:, 1])
        c = np.sum(w * np.exp(4j * np.arctan2(n[:, 1], n[:, 0])))
        if abs(c) / w.sum() >= cfg.min_side_coherence:
            return float(np.angle(c) / 4.0), "side_normals"
    m, _ = trimesh.bounds.oriented_bounds_2D(points_t[:, :2])
    # m maps the points into the rectangle's frame: its first row is the rectangle's x axis
    yaw = float(np.arctan2(m[0, 1], m[0, 0]))
    return float((yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4), "footprint"


def _free_limit(
    axis: int,
    sign: float,
    start: float,
    end: float,
    bounds: np.ndarray,
    axes: np.ndarray,
    t: np.ndarray,
    is_free,
    cfg: CuboidConfig,
) -> float:
    """How far a hidden side may go from ``start`` (the observed extreme) towards ``end`` (the
    completion's) before more than ``free_max_fraction`` of its cross-section is space the
    camera saw empty (one probe step before the first such cross-section)."""
    others = [a for a in range(3) if a != axis]
    k, inset = cfg.free_section_points, cfg.free_inset_m
    g = np.stack(
        np.meshgrid(
            *(np.linspace(bounds[0, a] + inset, bounds[1, a] - inset, k) for a in others),
            indexing="ij",
        ),
        -1,
    ).reshape(-1, 2)
    steps = np.arange(start, end, sign * cfg.free_step_m)[1:]
    for x in steps:
        q = np.empty((len(g), 3))
        q[:, axis], q[:, others[0]], q[:, others[1]] = x, g[:, 0], g[:, 1]
        if is_free(q @ axes.T + t).mean() > cfg.free_max_fraction:
            return float(x - sign * cfg.free_step_m)
    return float(end)


def fit_cuboid(
    observed: np.ndarray,
    inside: np.ndarray,
    camera: np.ndarray,
    world_from_table: np.ndarray,
    config: CuboidConfig | None = None,
    rng: np.random.Generator | None = None,
    is_free=None,
) -> CuboidFit:
    """Fit a gravity-aligned box to an observation and a completion (module docstring).

    Args:
        observed: (N, 3) observed points of the object, world.
        inside: (M, 3) inside points of the completion (its SDF grid's negative points), world.
        camera: (3,) camera position, world.
        world_from_table: (4, 4) world <- table frame (z up, z = 0 on the table).
        config: settings (default ``CuboidConfig()``).
        rng: for subsampling large clouds (default seed 0).
        is_free: optional ``(K, 3) world points -> (K,) bool``, whether the camera saw them
            empty (``geometry.observed_free`` on the scene depth): an unseen side stops where
            its cross-section becomes seen-empty.
    """
    cfg = config or CuboidConfig()
    rng = rng or np.random.default_rng(0)
    observed = np.asarray(observed, dtype=float)
    if len(observed) > cfg.max_points:
        observed = observed[rng.choice(len(observed), cfg.max_points, replace=False)]
    if len(observed) < cfg.normal_neighbours or len(inside) < cfg.min_inside_points:
        return CuboidFit(None, False, "too few observed or inside points")
    r, t = world_from_table[:3, :3], world_from_table[:3, 3]
    obs_t = (observed - t) @ r
    nrm_t = camera_oriented_normals(observed, camera, cfg.normal_neighbours) @ r
    yaw, source = _yaw(obs_t, nrm_t, cfg)
    axes_t = upright_axes(yaw)  # columns u, v, up in the table frame
    axes = r @ axes_t  # the same in the world: box coordinates are (p - t) @ axes
    q_obs = obs_t @ axes_t
    q_in = (np.asarray(inside, dtype=float) - t) @ axes
    n_box = nrm_t @ axes_t
    mean, spread = q_in.mean(axis=0), np.sqrt(3.0) * q_in.std(axis=0)
    obs_lo, obs_hi = np.percentile(q_obs, [cfg.percentile, 100.0 - cfg.percentile], axis=0)
    # (2, 3): [lo, hi] per axis; lo and hi below are views of its rows
    bounds = np.stack([np.minimum(obs_lo, mean - spread), np.maximum(obs_hi, mean + spread)])
    seen_faces = []
    cos_align = np.cos(np.radians(cfg.align_deg))
    cam_q = (np.asarray(camera, dtype=float) - t) @ axes
    min_face = max(cfg.min_face_points, cfg.min_face_fraction * len(q_obs))
    for axis in range(3):
        for side, sign in ((0, -1.0), (1, 1.0)):
            on_face = sign * n_box[:, axis] > cos_align
            if on_face.sum() < min_face:
                continue
            at = float(np.median(q_obs[on_face, axis]))
            if sign * (cam_q[axis] - at) <= 0:  # a camera behind that plane cannot see the face
                continue
            # a face the camera saw: where its points are, not where the completion ends
            bounds[side, axis] = at
            seen_faces.append(("-+"[side]) + "uvz"[axis])
    lo, hi = bounds
    if lo[2] < cfg.table_snap_m:
        lo[2] = 0.0
    if is_free is not None:
        for axis in range(2):  # the horizontal sides nobody saw: not into seen-empty space
            for side, sign in ((0, -1.0), (1, 1.0)):
                if ("-+"[side]) + "uvz"[axis] in seen_faces:
                    continue
                start = (obs_lo, obs_hi)[side][axis]
                end = bounds[side, axis]
                if sign * (end - start) <= cfg.free_step_m:
                    continue
                bounds[side, axis] = _free_limit(
                    axis, sign, start, end, bounds, axes, t, is_free, cfg
                )
    cuboid = Cuboid(
        center=axes @ (0.5 * (lo + hi)) + t, axes=axes, half=np.maximum(0.5 * (hi - lo), 1e-4)
    )
    dist = np.abs(cuboid.sdf(observed))
    median, p90 = float(np.median(dist)), float(np.percentile(dist, 90))
    aligned = float((np.abs(n_box).max(axis=1) > cos_align).mean())
    reasons = []
    if median > cfg.max_median_m:
        reasons.append(f"median distance {1e3 * median:.1f} mm > {1e3 * cfg.max_median_m:g}")
    if p90 > cfg.max_p90_m:
        reasons.append(f"p90 distance {1e3 * p90:.1f} mm > {1e3 * cfg.max_p90_m:g}")
    if aligned < cfg.min_aligned:
        reasons.append(f"aligned normals {aligned:.2f} < {cfg.min_aligned:g}")
    return CuboidFit(
        cuboid, not reasons, "; ".join(reasons), source, median, p90, aligned, tuple(seen_faces)
    )
