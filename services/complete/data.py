"""Training data for category-level shape completion: partial views + SDF samples per shape.

For each shape of one category this module

1. finds the poses the shape rests in on a table (PyBullet DIRECT: drop from random rotations onto
   a plane, let it settle, cluster the settled "up" directions) and poses each view in one of them
   with a random turn about vertical, or (a fraction of views) in a fully random rotation;
2. places a virtual D435-like camera 0.5-0.9 m away at 20-60 degrees elevation looking at the
   shape, raycasts a depth image with Open3D ``RaycastingScene`` (640x480, fx=fy=615), adds
   z-dependent Gaussian depth noise and edge / grazing-angle dropouts (or, with
   ``DataConfig.sensor`` "executor", the executor camera's own noise model) and back-projects the
   object pixels to a partial cloud in the world frame (table plane z=0, +z up);
3. occludes the view as clutter does (a box or cylinder standing on the table between the camera
   and the shape, clear of its bounding circle or of its footprint, or a straight image-space cut
   of the mask), removing 0-60% of the visible pixels, and records the visible fraction;
4. samples the shape's SDF (70% near the surface, 30% uniform in the category's fixed cube) and
   clean surface points with normals, all in the view's *canonical frame* (see
   ``canonical_from_observation``), the frame the model works in;
5. renders the whole scene's depth (object, occluder, table) and keeps ``shadow_points``: points
   on the boundary of what the camera did not see empty (``shadow_points``), as inference
   computes them from a real scene's depth.

One compressed ``.npz`` per shape holds all its views; ``manifest.json`` records the settings.
``services/complete/README.md`` documents every array. Deterministic by ``--seed``.

CLI::

    python -m services.complete.data --category bottle --num-shapes 30 --views-per-shape 4 \
        --out data/complete/bottle [--objects DIR] [--split train] [--seed 0] [--workers 1]
"""

from __future__ import annotations

import argparse
import json
import logging
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

log = logging.getLogger(__name__)

FORMAT_VERSION = 1

# --------------------------------------------------------------------------- cube per category

#: Half-size (metres) of the fixed normalisation cube per category (see ``Cube``); it must cover the
#: largest object of the category as seen from any resting pose, with the origin at the visible
#: points' footprint centroid (which can sit several cm off the object's centre). The manifest
#: records the fraction of surface points that fell outside (``outside_cube_fraction``).
CUBE_HALF: dict[str, float] = {
    "apple": 0.08,
    "bowl": 0.15,
    "can": 0.17,
    "bottle": 0.20,
    "box": 0.22,
    # 0.24 cut 3.1% of the occluded training views (a 35 cm hammer seen by its head: the handle
    # end up to 33 cm from the visible footprint), 0.28 cuts 0.5% (session 20)
    "hammer": 0.28,
}
DEFAULT_CUBE_HALF = 0.20
#: A view counts as cut by the cube when more than this fraction of its surface samples fall
#: outside (manifest ``stats.views_cut_by_cube``); data generation warns when more than
#: ``CUT_VIEWS_WARN`` of the views are cut.
CUT_VIEW_FRACTION = 0.01
CUT_VIEWS_WARN = 0.01
CUBE_Z_MIN = -0.02
#: The cube is shifted away from the camera (+x) by this fraction of its half-size: the hidden
#: part of an object lies behind its visible points, so shapes reach further along +x than -x.
CUBE_X_SHIFT = 0.1


@dataclass(frozen=True)
class Cube:
    """Axis-aligned normalisation cube in the canonical frame (metres): x in
    [(s - 1) half, (s + 1) half] with s = ``CUBE_X_SHIFT``, y in [-half, half],
    z in [``CUBE_Z_MIN``, ``CUBE_Z_MIN`` + 2 half].

    ``normalised = (p - center) / half`` maps the cube to [-1, 1]^3.
    """

    half: float
    center: tuple[float, float, float]

    @classmethod
    def for_category(cls, category: str, half: float | None = None) -> Cube:
        """The category's cube from ``CUBE_HALF`` (``DEFAULT_CUBE_HALF`` when not listed)."""
        h = float(half if half is not None else CUBE_HALF.get(category, DEFAULT_CUBE_HALF))
        return cls(half=h, center=(CUBE_X_SHIFT * h, 0.0, CUBE_Z_MIN + h))

    @property
    def lo(self) -> np.ndarray:
        """(3,) lower corner, metres."""
        return np.asarray(self.center) - self.half

    @property
    def hi(self) -> np.ndarray:
        """(3,) upper corner, metres."""
        return np.asarray(self.center) + self.half

    def outside_fraction(self, points: np.ndarray) -> float:
        """Fraction of the (N, 3) canonical-frame ``points`` outside the cube."""
        return float(np.mean(np.any((points < self.lo) | (points > self.hi), axis=1)))


# --------------------------------------------------------------------------- settings


#: Where a box or cylinder occluder stands (``DataConfig.occluder_clearance``).
OCCLUDER_CLEARANCES = ("circle", "footprint")
#: The views' depth sensor model (``DataConfig.sensor``).
SENSORS = ("simple", "executor")
#: Pixels around the object's projected box in a view's image: the executor sensor's dropouts
#: reach 3 px from an edge, so an edge just outside the box must be in the image.
ROI_MARGIN_PX = {"simple": 2, "executor": 4}


@dataclass
class DataConfig:
    """Every knob of the pipeline (recorded in the manifest). Lengths in metres, angles degrees."""

    # camera (D435i-like colour-aligned depth)
    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 320.0
    cy: float = 240.0
    distance_range: tuple[float, float] = (0.5, 0.9)
    elevation_range_deg: tuple[float, float] = (20.0, 60.0)
    target_jitter: float = 0.03
    # poses
    drops: int = 32
    cluster_angle_deg: float = 10.0
    upright_fraction: float = 0.35
    random_rotation_fraction: float = 0.2
    # sensor model: "simple" (the committed datasets) = the four knobs below; "executor" = the
    # executor camera's own noise (``scgrasp.sensor.DepthNoise``) on the view's depth image with
    # the table and the occluder in it: pixels up to 0-3 px (a smooth random width) from every
    # depth edge dropped at 70%, where "simple" drops half of the mask's 1-px rim (the bench's
    # normal hammers keep 0.51 / 0.60 / 0.92 of their pixels 1 / 2 / 3 px inside the rim)
    sensor: str = "simple"
    # sensor noise: sigma_z = depth_sigma_07 * (z / 0.7)^2, divided by max(|cos(incidence)|, 0.3)
    depth_sigma_07: float = 0.0015
    edge_dropout: float = 0.5
    grazing_cos: float = 0.15
    grazing_dropout: float = 0.5
    random_dropout: float = 0.01
    # occlusion
    occlusion_prob: float = 0.75
    max_removed: float = 0.6
    occluder_weights: tuple[float, float, float] = (0.4, 0.3, 0.3)  # box, cylinder, image cut
    occluder_tries: int = 6
    # where a box or cylinder occluder stands (``_occluder``): "circle" = just outside the
    # object's horizontal bounding circle (the datasets of the committed checkpoints), "footprint"
    # = just outside the object's own footprint on the line of sight, as the executor's clutter
    # stands (for a 35 cm hammer the circle puts it 17 cm from the handle, where it hides nothing)
    occluder_clearance: str = "circle"
    # occluder heights are U(0.3, 1.5) x max(object height, this) + 1 cm: 0 = the object's height
    # alone (the committed datasets: a 3 cm hammer lying flat gets 2-5 cm occluders); the
    # executor's occluders are the scene's tallest objects, 10-30 cm
    occluder_ref_height: float = 0.0
    min_visible_pixels: int = 60
    # samples
    partial_points: int = 2048
    sdf_samples: int = 8192
    near_fractions: tuple[float, float] = (0.45, 0.25)
    near_sigmas: tuple[float, float] = (0.005, 0.02)
    surface_points: int = 2048
    sign_rays: int = 3
    # the scene's shadow (``shadow_points``): points per view (0 = none stored; 512 for a
    # ``cond_shadow`` checkpoint, ``--shadow-points``)
    shadow_points: int = 0

    def __post_init__(self) -> None:
        if self.sensor not in SENSORS:
            raise ValueError(f"sensor {self.sensor!r}: one of {SENSORS}")
        if self.occluder_clearance not in OCCLUDER_CLEARANCES:
            raise ValueError(
                f"occluder_clearance {self.occluder_clearance!r}: one of {OCCLUDER_CLEARANCES}"
            )

    def to_dict(self) -> dict:
        """JSON-ready dict (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> DataConfig:
        """Inverse of ``to_dict``; unknown keys are ignored."""
        known = {f.name: f for f in fields(cls)}
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in known}
        return cls(**kw)

    @property
    def intrinsics(self) -> np.ndarray:
        """(3, 3) pinhole matrix K (pixel centres at u + 0.5)."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=float)


OCCLUSION_KINDS = ("none", "box", "cylinder", "cut")
POSE_KINDS = ("dropped", "random", "upright")

# --------------------------------------------------------------------------- geometry helpers


def _rot_z(psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """(3, 3) uniformly random rotation (from a random unit quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _transform(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ m[:3, :3].T + m[:3, 3]


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) world_from_camera, OpenCV convention (x right, y down, z forward), z-up world."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, eye
    return m


#: How ``canonical_from_observation`` turns the frame about z (``ModelConfig.canonical_yaw``).
CANONICAL_YAWS = ("camera", "principal")


def principal_yaw(points: np.ndarray, camera_position: np.ndarray) -> np.ndarray:
    """(4, 4) rotation about z, ``frame_from_principal``: x along the principal axis of the
    (N, 3) ``points``' horizontal spread (the eigenvector of the largest eigenvalue of their
    xy covariance), signed so that the camera lies on the -y side of that axis (on it, the -x
    side). Both arguments in the same z-up frame, metres.

    A hammer's handle (or, when the handle is hidden, its head) then lies along x whatever its
    turn on the table, so the model need not learn every turn of it."""
    xy = points[:, :2] - points[:, :2].mean(0)
    _, vec = np.linalg.eigh(xy.T @ xy)
    a = vec[:, 1]
    b = np.array([-a[1], a[0]])  # z x a
    c = np.asarray(camera_position, dtype=float)[:2] - points[:, :2].mean(0)
    side = float(c @ b)
    if side > 1e-9 or (abs(side) <= 1e-9 and float(c @ a) > 0):
        a, b = -a, -b
    m = np.eye(4)
    m[:2, 0], m[:2, 1] = a, b
    return m


def canonical_from_observation(
    points_world: np.ndarray, camera_position_world: np.ndarray, yaw: str = "camera"
) -> np.ndarray:
    """The model's canonical frame for one observation, as a (4, 4) ``world_from_canonical``.

    Needs gravity (world +z up, table at z=0) and the camera position. Origin: (mean x, mean y)
    of the visible points, z=0 (their footprint centroid on the table). Axes: z stays up; the
    frame is turned about z so that the camera lies on the canonical -x axis (canonical
    camera position = (-d, 0, h) with d > 0), or with ``yaw="principal"`` then turned again by
    ``principal_yaw`` (x along the visible points' longest horizontal extent). Metric scale (no
    normalisation).

    Args:
        points_world: (N, 3) float partial cloud, metres, world frame.
        camera_position_world: (3,) camera centre, metres, world frame.
        yaw: one of ``CANONICAL_YAWS``.
    """
    if yaw not in CANONICAL_YAWS:
        raise ValueError(f"yaw must be one of {CANONICAL_YAWS}, got {yaw!r}")
    o = np.array([points_world[:, 0].mean(), points_world[:, 1].mean(), 0.0])
    d = np.asarray(camera_position_world, dtype=float)[:2] - o[:2]
    n = float(np.linalg.norm(d))
    d = d / n if n > 1e-9 else np.array([1.0, 0.0])
    ex = np.array([-d[0], -d[1], 0.0])
    ez = np.array([0.0, 0.0, 1.0])
    ey = np.cross(ez, ex)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = ex, ey, ez, o
    if yaw == "principal":
        inv = np.linalg.inv(m)
        p = _transform(inv, np.asarray(points_world, dtype=float))
        cam = _transform(inv, np.asarray(camera_position_world, dtype=float)[None])[0]
        m = m @ principal_yaw(p, cam)
    return m


#: The scene's shadow (``shadow_points``): cells per cube edge, the margin (m) by which a cell must
#: lie in front of its pixel's depth to count as seen empty, the height (m) under which an observed
#: point is taken to be the table, and the depth pooling the training views use (the
#: orchestrator's ``free_space_pool``). Checkpoints trained with shadow tokens expect these.
SHADOW_GRID = 32
SHADOW_MARGIN_M = 0.005
TABLE_SNAP_M = 0.01
SHADOW_POOL = 4


def snap_table_depth(
    depth: np.ndarray, intrinsics, frame_from_camera: np.ndarray, snap: float = TABLE_SNAP_M
) -> np.ndarray:
    """A copy of a (H', W') z-depth image (any downsampling of ``intrinsics``' image, NaN =
    unknown) in which every pixel whose observed point lies less than ``snap`` above the table
    (z = 0 of the frame ``frame_from_camera`` maps the camera into, +z up) gets the table's exact
    depth along its centre ray: the table's depth noise would otherwise leave a layer of cells
    above it that the camera did not see empty."""
    k = intrinsics
    hp, wp = depth.shape
    uu, vv = np.meshgrid(
        (np.arange(wp) + 0.5) * (k.width / wp), (np.arange(hp) + 0.5) * (k.height / hp)
    )
    dirs = np.stack([(uu - k.cx) / k.fx, (vv - k.cy) / k.fy, np.ones_like(uu)], -1)
    oz = float(frame_from_camera[2, 3])
    dz = dirs @ frame_from_camera[2, :3]  # height change per metre of z-depth
    out = np.array(depth, dtype=np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):
        on_table = np.isfinite(out) & (dz < 0) & (oz + out * dz < snap)
        out[on_table] = (-oz / dz)[on_table]
    return out


def shadow_points(
    depth: np.ndarray,
    intrinsics,
    frame_from_camera: np.ndarray,
    cube: Cube,
    count: int,
    rng: np.random.Generator,
) -> np.ndarray | None:
    """(count, 3) float32 points, in the frame of ``frame_from_camera`` (a canonical frame: table
    z = 0, origin on the object's footprint), on the boundary of the space the camera did *not*
    see empty: where the hidden part of the object may be. None if there is no such boundary.
    Cells outside the camera's view, or on pixels without a depth, are neither (the frustum's
    sides, and the sky beyond the table at a low elevation, carry no information).

    Cells of a ``SHADOW_GRID``^3 grid of ``cube`` (cell centres inside the upright cylinder of
    radius 0.9 ``cube.half`` about the frame's z axis, above the table: a region a turn about z
    keeps) are seen empty when they lie in front of their pixel's depth (``snap_table_depth``
    first) by more than ``SHADOW_MARGIN_M``; the others that have a seen-empty 6-neighbour form
    the boundary: the observed surface and the sides of the shadows that the object and its
    occluders cast. ``count`` of them are drawn (with replacement when fewer), each jittered
    uniformly within its cell, so the grid's orientation leaves no trace.
    """
    from scgrasp.geometry import observed_free, pixels_of

    g = SHADOW_GRID
    step = 2 * cube.half / g
    ax = cube.lo[:, None] + (np.arange(g) + 0.5) * step  # (3, G)
    c = np.stack(np.meshgrid(ax[0], ax[1], ax[2], indexing="ij"), -1).reshape(-1, 3)
    region = ((c[:, 0] ** 2 + c[:, 1] ** 2 <= (0.9 * cube.half) ** 2) & (c[:, 2] > 0)).reshape(
        g, g, g
    )
    d = snap_table_depth(depth, intrinsics, frame_from_camera)
    free = observed_free(c, d, intrinsics, frame_from_camera, SHADOW_MARGIN_M).reshape(g, g, g)
    row, col, _, inside = pixels_of(c, intrinsics, frame_from_camera, d.shape)
    seen = np.zeros(len(c), dtype=bool)
    seen[inside] = np.isfinite(d[row[inside], col[inside]])
    in_view = seen.reshape(g, g, g)
    unknown = region & in_view & ~free
    fp = np.pad(free, 1, constant_values=False)
    near_free = np.zeros_like(free)
    for a in range(3):
        for s in (0, 2):
            sl = [slice(1, -1)] * 3
            sl[a] = slice(s, s + g)
            near_free |= fp[tuple(sl)]
    pts = c[(unknown & near_free).reshape(-1)]
    if len(pts) == 0:
        return None
    sel = rng.choice(len(pts), size=count, replace=len(pts) < count)
    return (pts[sel] + rng.uniform(-0.5, 0.5, (count, 3)) * step).astype(np.float32)


def sample_surface(
    mesh: trimesh.Trimesh, n: int, rng: np.random.Generator, smooth: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted surface samples: ((n, 3) points, (n, 3) unit normals), mesh frame.

    Normals are the faces' own, or with ``smooth`` the vertex normals interpolated across each
    face (a coarse marching-cubes mesh's facets tilt its face normals by tens of degrees where
    the surface curves tightly, as round on a 26 mm hammer handle resolved by 5 mm cells)."""
    tri = mesh.triangles
    area = mesh.area_faces
    face = rng.choice(len(area), size=n, p=area / area.sum())
    r1, r2 = rng.random((2, n))
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], 1)
    pts = np.einsum("nk,nkd->nd", w, tri[face])
    if not smooth:
        return pts, np.asarray(mesh.face_normals[face])
    nrm = np.einsum("nk,nkd->nd", w, np.asarray(mesh.vertex_normals)[mesh.faces[face]])
    length = np.linalg.norm(nrm, axis=1, keepdims=True)
    # a vertex shared by opposing faces (a thin sheet) can cancel out: keep the face's normal
    nrm = np.where(length > 1e-6, nrm / np.maximum(length, 1e-12), mesh.face_normals[face])
    return pts, nrm


# --------------------------------------------------------------------------- shapes


@dataclass
class Shape:
    """What the pipeline needs of an object: a watertight mesh (metres, origin at the COM)."""

    name: str
    source: str
    mesh: trimesh.Trimesh


def _primitive(category: str, rng: np.random.Generator) -> trimesh.Trimesh:
    """A crude stand-in per category, used only while ``scgrasp.objects`` has no ``generate``."""
    u = rng.uniform
    if category == "box":
        m = trimesh.creation.box(extents=np.sort(u([0.04, 0.05, 0.08], [0.08, 0.16, 0.25])))
    elif category in ("bottle", "can"):
        tall = category == "bottle"
        r, h = (u(0.03, 0.045), u(0.18, 0.28)) if tall else (u(0.03, 0.04), u(0.08, 0.2))
        m = trimesh.creation.cylinder(radius=r, height=h, sections=48)
        if category == "bottle":
            neck = trimesh.creation.cylinder(radius=0.013, height=0.05, sections=24)
            neck.apply_translation([0, 0, h / 2 + 0.02])
            m = trimesh.boolean.union([m, neck], engine="manifold")
    elif category == "apple":
        m = trimesh.creation.icosphere(subdivisions=3, radius=u(0.028, 0.037))
        m.apply_scale([1.0, 1.0, u(0.82, 1.0)])
    elif category == "hammer":
        length = u(0.22, 0.35)
        handle = trimesh.creation.box(extents=[length, 0.025, 0.02])
        head = trimesh.creation.box(extents=[0.03, u(0.08, 0.12), 0.025])
        head.apply_translation([length / 2, 0, 0])
        m = trimesh.boolean.union([handle, head], engine="manifold")
    else:  # bowl and anything else: a lathed cup wall
        r, h, t = u(0.056, 0.088), u(0.045, 0.08), 0.006
        prof = np.array([[0, 0], [r * 0.5, 0], [r, h], [r - t, h], [r * 0.5 - t, t], [0, t]])
        m = trimesh.creation.revolve(prof, sections=48)
    m.apply_translation(-m.center_mass)
    return m


def shape_source(
    category: str, objects_dir: str | None, split: str
) -> Callable[[int, np.random.Generator], Shape]:
    """A function ``(index, rng) -> Shape`` drawing shapes of ``category``.

    Uses ``scgrasp.objects.open_catalog(objects_dir, split).sample(category, rng)`` when the
    objects package exports it; otherwise ``scgrasp.objects.generate`` with train/test seed
    ranges; otherwise crude trimesh primitives (development only, logged as a warning).
    """
    try:
        from scgrasp.objects import open_catalog  # type: ignore[attr-defined]

        catalog = open_catalog(objects_dir, split=split)

        def from_catalog(index: int, rng: np.random.Generator) -> Shape:
            obj = catalog.sample(category, rng)
            return Shape(obj.name, obj.source, obj.mesh)

        return from_catalog
    except ImportError:
        pass
    try:
        from scgrasp.objects import generate  # type: ignore[attr-defined]

        base = 0 if split == "train" else 1_000_000

        def from_generate(index: int, rng: np.random.Generator) -> Shape:
            obj = generate(category, base + index)
            return Shape(obj.name, obj.source, obj.mesh)

        return from_generate
    except ImportError:
        log.warning("scgrasp.objects exports no catalog/generate: using trimesh primitives")

    def from_primitive(index: int, rng: np.random.Generator) -> Shape:
        return Shape(
            f"{category}-prim-{index:05d}",
            f"primitive:{category}:{index}",
            _primitive(category, rng),
        )

    return from_primitive


# --------------------------------------------------------------------------- resting poses


@dataclass
class RestingPoses:
    """Settled orientations of a shape on a plane.

    Attributes:
        rotations: (D, 3, 3) world_from_object rotations, one per drop (yaw as it landed).
        cluster: (D,) int cluster index per drop (clusters of the object-frame up direction).
        cluster_up: (C, 3) unit up direction (world +z) in the object frame per cluster.
        cluster_count: (C,) drops per cluster.
    """

    rotations: np.ndarray
    cluster: np.ndarray
    cluster_up: np.ndarray
    cluster_count: np.ndarray


def resting_poses(
    mesh: trimesh.Trimesh, drops: int, rng: np.random.Generator, cluster_angle_deg: float = 10.0
) -> RestingPoses:
    """Drop the shape's convex hull on a plane ``drops`` times from random rotations.

    Resting on a plane depends only on the convex hull and the centre of mass (the mesh origin),
    so the hull is exact here. PyBullet DIRECT, dt 1/240 s, settles when the body is slow for
    0.1 s (at most 6 s simulated per drop).
    """
    import pybullet as p

    cid = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.setPhysicsEngineParameter(
            fixedTimeStep=1 / 240,
            numSolverIterations=50,
            deterministicOverlappingPairs=1,
            physicsClientId=cid,
        )
        plane = p.createMultiBody(
            0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid
        )
        hull = mesh.convex_hull
        verts = np.asarray(hull.vertices)
        col = p.createCollisionShape(p.GEOM_MESH, vertices=verts.tolist(), physicsClientId=cid)
        body = p.createMultiBody(0.3, col, physicsClientId=cid)
        for b in (plane, body):
            p.changeDynamics(
                b,
                -1,
                lateralFriction=0.6,
                rollingFriction=0.0,
                spinningFriction=0.002,
                restitution=0.0,
                physicsClientId=cid,
            )
        rots = []
        for _ in range(drops):
            r0 = _random_rotation(rng)
            z0 = -float((verts @ r0.T)[:, 2].min()) + 0.003
            quat = _quat_from_matrix(r0)
            p.resetBasePositionAndOrientation(body, [0, 0, z0], quat, physicsClientId=cid)
            # a small random spin breaks balances on edges and vertices
            p.resetBaseVelocity(body, [0, 0, 0], rng.normal(size=3).tolist(), physicsClientId=cid)
            rots.append(_settle(p, cid, body))
    finally:
        p.disconnect(cid)
    rots = np.stack(rots)
    ups = rots[:, 2, :]  # R^T e_z: world up in the object frame
    cos_t = np.cos(np.radians(cluster_angle_deg))
    centers: list[np.ndarray] = []
    labels = np.zeros(len(ups), dtype=np.int64)
    for i, u in enumerate(ups):
        for c, cu in enumerate(centers):
            if float(u @ cu) > cos_t:
                labels[i] = c
                break
        else:
            centers.append(u)
            labels[i] = len(centers) - 1
    counts = np.bincount(labels, minlength=len(centers))
    return RestingPoses(rots, labels, np.stack(centers), counts)


def _settle(p, cid: int, body: int, max_steps: int = 2400) -> np.ndarray:
    """Step until the body is slow for 0.25 s and then keeps its orientation for 0.5 s more.

    Returns the (3, 3) world_from_object rotation it came to rest in.
    """
    slow, step, ref, ref_step = 0, 0, None, 0
    while step < max_steps:
        p.stepSimulation(physicsClientId=cid)
        step += 1
        if step % 6:
            continue
        lin, ang = p.getBaseVelocity(body, physicsClientId=cid)
        slow = slow + 1 if (np.linalg.norm(lin) < 2e-3 and np.linalg.norm(ang) < 2e-2) else 0
        q = p.getBasePositionAndOrientation(body, physicsClientId=cid)[1]
        rot = np.asarray(p.getMatrixFromQuaternion(q)).reshape(3, 3)
        if slow < 10 or step < 240:
            ref = None
            continue
        if ref is None:
            ref, ref_step = rot, step
        elif step - ref_step >= 120:
            if float(np.trace(ref.T @ rot)) > 1 + 2 * np.cos(np.radians(1.0)):
                return rot
            ref = None
    q = p.getBasePositionAndOrientation(body, physicsClientId=cid)[1]
    return np.asarray(p.getMatrixFromQuaternion(q)).reshape(3, 3)


def _quat_from_matrix(r: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(r).as_quat().tolist()


# --------------------------------------------------------------------------- one view


@dataclass
class View:
    """One simulated observation (arrays as documented in README.md)."""

    partial_points: np.ndarray
    partial_count: int
    sdf_points: np.ndarray
    sdf_values: np.ndarray
    surface_points: np.ndarray
    surface_normals: np.ndarray
    world_from_canonical: np.ndarray
    world_from_object: np.ndarray
    world_from_camera: np.ndarray
    visible_fraction: float
    occlusion_kind: int
    pose_kind: int
    pose_cluster: int
    outside_cube_fraction: float
    shadow_points: np.ndarray | None = None
    seconds: float = 0.0
    extras: dict = field(default_factory=dict)


def _o3d_scene(meshes: list[trimesh.Trimesh]):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(
            o3d.core.Tensor(np.asarray(m.vertices, dtype=np.float32)),
            o3d.core.Tensor(np.asarray(m.faces, dtype=np.uint32)),
        )
    return scene


def _cast(scene, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t_hit (N,), world normal (N, 3)) of rays ``origin + t dirs``; t = inf on a miss."""
    import open3d as o3d

    rays = np.concatenate([np.broadcast_to(origin, dirs.shape), dirs], 1).astype(np.float32)
    out = scene.cast_rays(o3d.core.Tensor(rays))
    return out["t_hit"].numpy().astype(np.float64), out["primitive_normals"].numpy()


def scene_depth(
    cfg: DataConfig,
    eye: np.ndarray,
    world_from_camera: np.ndarray,
    meshes: list[trimesh.Trimesh],
    rng: np.random.Generator,
) -> np.ndarray:
    """(H, W) float32 z-depth of the whole image of a camera at ``eye``: ``meshes`` (world frame)
    on the table plane z = 0, with the axial depth noise of ``cfg`` (no incidence term) and its
    random dropout (NaN); NaN where a ray meets nothing."""
    gu, gv = np.meshgrid(np.arange(cfg.width), np.arange(cfg.height))
    dirs_c = np.stack(
        [(gu + 0.5 - cfg.cx) / cfg.fx, (gv + 0.5 - cfg.cy) / cfg.fy, np.ones(gu.shape)], -1
    ).reshape(-1, 3)
    dirs_w = dirs_c @ world_from_camera[:3, :3].T
    t, _ = _cast(_o3d_scene(meshes), eye, dirs_w)  # z-depth: dirs_c z = 1
    with np.errstate(divide="ignore"):
        t_table = np.where(dirs_w[:, 2] < 0, -eye[2] / dirs_w[:, 2], np.inf)
    d = np.minimum(t, t_table)
    d = (
        d
        + rng.normal(size=d.shape)
        * (cfg.depth_sigma_07 / 0.7**2)
        * np.where(np.isfinite(d), d, 0.0) ** 2
    )
    d[~np.isfinite(d) | (rng.random(d.shape) < cfg.random_dropout)] = np.nan
    return d.reshape(gu.shape).astype(np.float32)


def _occluder(
    kind: str,
    rng: np.random.Generator,
    eye: np.ndarray,
    aim: np.ndarray,
    obj_center: np.ndarray,
    obj_radius: float,
    obj_height: float,
    footprint: cKDTree | None = None,
    ref_height: float = 0.0,
) -> trimesh.Trimesh:
    """A box or cylinder standing on the table between the camera and the object (world frame).

    It stands on the line of sight from ``eye`` to ``aim`` (a visible object point), 0.5-8 cm in
    front of the object's horizontal bounding circle, or with ``footprint`` (a KD-tree of the
    object's points projected on the table) 0.5-8 cm clear of the object itself; its height is
    0.3-1.5x max(the object's height, ``ref_height``) + 1 cm (``DataConfig.occluder_clearance``,
    ``occluder_ref_height``).
    """
    size = rng.uniform(0.03, 0.10)
    h = max(obj_height, ref_height) * rng.uniform(0.3, 1.5) + 0.01
    if kind == "box":
        depth = rng.uniform(0.03, 0.12)
        m = trimesh.creation.box(extents=[size, depth, h])
        tf = np.eye(4)
        tf[:3, :3] = _rot_z(rng.uniform(0, np.pi))
        m.apply_transform(tf)
        reach = 0.5 * float(np.hypot(size, depth))  # its footprint's circumradius
    else:
        m = trimesh.creation.cylinder(radius=size / 2, height=h, sections=24)
        reach = size / 2
    # walk along the horizontal projection of the sight line from aim toward the camera
    d = (eye - aim)[:2]
    d /= np.linalg.norm(d)
    gap = rng.uniform(0.005, 0.08)
    if footprint is None:
        want = obj_radius + gap + size / 2
        rel = aim[:2] - obj_center[:2]
        # smallest s >= 0 with |rel + s d| = want (the point leaves the circle of radius want)
        b, c = float(rel @ d), float(rel @ rel) - want**2
        s = max(-b + np.sqrt(max(b * b - c, 0.0)), 0.0)
    else:
        # the first point, in 5 mm steps, whose distance to the object's footprint is reach + gap
        steps = np.arange(0.0, 2 * obj_radius + reach + gap + 0.005, 0.005)
        clear, _ = footprint.query(aim[:2] + steps[:, None] * d)
        ok = np.flatnonzero(clear >= reach + gap)
        s = float(steps[ok[0]] if len(ok) else steps[-1])
    pos = aim[:2] + s * d
    m.apply_translation([pos[0], pos[1], h / 2])
    return m


def _executor_sensor(
    t_hit: np.ndarray,
    dirs_w: np.ndarray,
    eye: np.ndarray,
    occ_mesh: trimesh.Trimesh | None,
    cut_pixels: np.ndarray | None,
    mask: np.ndarray,
    shape: tuple[int, int],
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The executor camera's noise (``scgrasp.sensor.DepthNoise``) on a view's image of
    ``shape`` (its rays ``dirs_w``, z-depth = ray parameter): the object (``t_hit``), the
    occluder and the table z = 0 in it, so that the noise model finds the depth edges the
    executor's camera would; an image cut's hidden pixels (``cut_pixels``) are missing (their
    rim an edge, as an occluder's would be). Returns (the object's pixels in ``mask`` with a
    depth, (M,) their noisy z-depths)."""
    from scgrasp.sensor import DepthNoise

    z = np.where(np.isfinite(t_hit), t_hit, np.inf)
    if occ_mesh is not None:
        z = np.minimum(z, _cast(_o3d_scene([occ_mesh]), eye, dirs_w)[0])
    with np.errstate(divide="ignore"):
        z = np.minimum(z, np.where(dirs_w[:, 2] < 0, -eye[2] / dirs_w[:, 2], np.inf))
    if cut_pixels is not None:
        z[cut_pixels] = np.inf
    z[~np.isfinite(z)] = np.nan
    noisy = DepthNoise().apply(z.reshape(shape).astype(np.float32), rng).reshape(-1)
    final = mask & np.isfinite(noisy)
    return final, noisy[final].astype(np.float64)


def simulate_view(
    shape: Shape,
    poses: RestingPoses,
    cfg: DataConfig,
    cube: Cube,
    rng: np.random.Generator,
    shadow_rng: np.random.Generator | None = None,
) -> View:
    """One posed, observed, occluded and sampled view of ``shape`` (see the module docstring).

    With ``shadow_rng`` (and ``cfg.shadow_points`` > 0) the view also gets ``shadow_points`` from
    the whole scene's depth image (``scene_depth``); ``shadow_rng`` draws only those, so ``rng``'s
    stream, and every other array, is the same with or without them."""
    t0 = time.perf_counter()
    mesh = shape.mesh
    # ---- pose
    r = rng.random()
    if r < cfg.random_rotation_fraction:
        rot, pose_kind, cluster = _random_rotation(rng), 1, -1
    elif r < cfg.random_rotation_fraction + cfg.upright_fraction:
        rot, pose_kind, cluster = np.eye(3), 2, -1
    else:
        i = int(rng.integers(len(poses.rotations)))
        rot, pose_kind, cluster = poses.rotations[i], 0, int(poses.cluster[i])
    rot = _rot_z(rng.uniform(0, 2 * np.pi)) @ rot
    verts_w = np.asarray(mesh.vertices) @ rot.T
    world_from_object = np.eye(4)
    world_from_object[:3, :3] = rot
    world_from_object[2, 3] = -verts_w[:, 2].min()
    verts_w = verts_w + world_from_object[:3, 3]
    lo, hi = verts_w.min(0), verts_w.max(0)
    center = (lo + hi) / 2
    radius = float(np.linalg.norm((hi - lo)[:2]) / 2)
    placed = trimesh.Trimesh(verts_w, mesh.faces, process=False)
    obj_scene = _o3d_scene([placed])
    k_z = cfg.depth_sigma_07 / 0.7**2

    for _attempt in range(6):
        # ---- camera
        dist = rng.uniform(*cfg.distance_range)
        el = np.radians(rng.uniform(*cfg.elevation_range_deg))
        az = rng.uniform(0, 2 * np.pi)
        target = center + np.append(rng.uniform(-1, 1, 2) * cfg.target_jitter, 0.0)
        eye = target + dist * np.array(
            [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
        )
        w_c = _look_at(eye, target)
        # ROI: projected bounding box of the vertices
        pc = _transform(np.linalg.inv(w_c), verts_w)
        uu = cfg.fx * pc[:, 0] / pc[:, 2] + cfg.cx
        vv = cfg.fy * pc[:, 1] / pc[:, 2] + cfg.cy
        mg = ROI_MARGIN_PX[cfg.sensor]
        u0, u1 = int(max(np.floor(uu.min()) - mg, 0)), int(min(np.ceil(uu.max()) + mg, cfg.width))
        v0, v1 = int(max(np.floor(vv.min()) - mg, 0)), int(min(np.ceil(vv.max()) + mg, cfg.height))
        if u1 <= u0 or v1 <= v0:
            continue
        gu, gv = np.meshgrid(np.arange(u0, u1), np.arange(v0, v1))
        dirs_c = np.stack(
            [
                (gu + 0.5 - cfg.cx) / cfg.fx,
                (gv + 0.5 - cfg.cy) / cfg.fy,
                np.ones_like(gu, dtype=float),
            ],
            -1,
        ).reshape(-1, 3)
        dirs_w = dirs_c @ w_c[:3, :3].T
        t_hit, nrm = _cast(obj_scene, eye, dirs_w)  # t = z-depth since dirs_c z = 1
        hit = np.isfinite(t_hit)
        n_obj = int(hit.sum())
        if n_obj < cfg.min_visible_pixels:
            continue
        idx = np.flatnonzero(hit)
        keep = np.ones(n_obj, dtype=bool)
        # ---- occlusion
        occ_kind, occ_mesh, cut = 0, None, None
        if rng.random() < cfg.occlusion_prob:
            target_removed = rng.uniform(0.0, cfg.max_removed)
            kind = (
                int(rng.choice(3, p=np.asarray(cfg.occluder_weights) / sum(cfg.occluder_weights)))
                + 1
            )
            if OCCLUSION_KINDS[kind] == "cut":
                theta = rng.uniform(0, 2 * np.pi)
                proj = gu.reshape(-1)[idx] * np.cos(theta) + gv.reshape(-1)[idx] * np.sin(theta)
                n_cut = int(np.rint(target_removed * n_obj))
                if n_cut > 0:
                    order = np.argsort(proj)
                    keep[order[n_obj - n_cut :]] = False
                    cut = (theta, float(proj[order[n_obj - n_cut]]))
                occ_kind = kind
            else:
                best, best_err, best_mesh = None, np.inf, None
                hit_w = eye + dirs_w[idx] * t_hit[idx, None]
                footprint = None
                if cfg.occluder_clearance == "footprint":
                    tri = verts_w[np.asarray(mesh.faces)]
                    footprint = cKDTree(np.concatenate([verts_w, tri.mean(1)])[:, :2])
                for _ in range(cfg.occluder_tries):
                    aim = hit_w[int(rng.integers(n_obj))]
                    occ = _occluder(
                        OCCLUSION_KINDS[kind],
                        rng,
                        eye,
                        aim,
                        center,
                        radius,
                        hi[2],
                        footprint,
                        cfg.occluder_ref_height,
                    )
                    t_occ, _ = _cast(_o3d_scene([occ]), eye, dirs_w[idx])
                    k = ~(t_occ < t_hit[idx])
                    removed = 1 - k.mean()
                    err = abs(removed - target_removed)
                    if removed <= cfg.max_removed + 0.05 and err < best_err:
                        best, best_err, best_mesh = k, err, occ
                if best is not None:
                    keep, occ_kind, occ_mesh = best, kind, best_mesh
        visible_fraction = float(keep.mean())
        # ---- sensor model
        mask = np.zeros(gu.size, dtype=bool)
        mask[idx[keep]] = True
        if cfg.sensor == "executor":
            final, z_noisy = _executor_sensor(
                t_hit, dirs_w, eye, occ_mesh, idx[~keep] if cut else None, mask, gu.shape, rng
            )
            if final.sum() < cfg.min_visible_pixels:
                continue
            pts_w = eye + dirs_w[final] * z_noisy[:, None]
            break
        m2 = mask.reshape(gu.shape)
        pad = np.pad(m2, 1, constant_values=False)
        edge = m2 & ~(pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:])
        cos_inc = np.abs(np.einsum("nd,nd->n", nrm, dirs_w) / np.linalg.norm(dirs_w, axis=1))
        drop = np.zeros(gu.size, dtype=bool)
        drop |= edge.reshape(-1) & (rng.random(gu.size) < cfg.edge_dropout)
        drop |= (cos_inc < cfg.grazing_cos) & (rng.random(gu.size) < cfg.grazing_dropout)
        drop |= rng.random(gu.size) < cfg.random_dropout
        final = mask & ~drop
        if final.sum() < cfg.min_visible_pixels:
            continue
        z = t_hit[final]
        sigma = k_z * z**2 / np.maximum(cos_inc[final], 0.3)
        z_noisy = z + rng.normal(size=z.shape) * sigma
        pts_w = eye + dirs_w[final] * z_noisy[:, None]
        break
    else:
        raise RuntimeError(f"{shape.name}: no usable view after 6 camera draws")

    # ---- canonical frame and samples
    w_can = canonical_from_observation(pts_w, eye)
    can_w = np.linalg.inv(w_can)
    partial = _transform(can_w, pts_w)
    n_p = len(partial)
    sel = rng.choice(n_p, size=cfg.partial_points, replace=n_p < cfg.partial_points)
    can_obj = can_w @ world_from_object
    mesh_c = trimesh.Trimesh(
        _transform(can_obj, np.asarray(mesh.vertices)), mesh.faces, process=False
    )
    surf, surf_n = sample_surface(mesh_c, cfg.surface_points, rng)
    n_near = [int(np.rint(f * cfg.sdf_samples)) for f in cfg.near_fractions]
    n_uni = cfg.sdf_samples - sum(n_near)
    near_src, _ = sample_surface(mesh_c, sum(n_near), rng)
    sig = np.concatenate([np.full(n, s) for n, s in zip(n_near, cfg.near_sigmas, strict=True)])
    near = near_src + rng.normal(size=near_src.shape) * sig[:, None]
    uni = cube.lo + rng.random((n_uni, 3)) * (2 * cube.half)
    q = np.concatenate([near, uni]).astype(np.float32)
    import open3d as o3d

    sdf = (
        _o3d_scene([mesh_c])
        .compute_signed_distance(o3d.core.Tensor(q), nsamples=cfg.sign_rays)
        .numpy()
    )
    outside = cube.outside_fraction(surf)
    shadow = None
    if shadow_rng is not None and cfg.shadow_points > 0:
        from scgrasp.geometry import pool_depth
        from scgrasp.types import CameraIntrinsics

        full = scene_depth(cfg, eye, w_c, [placed] + ([occ_mesh] if occ_mesh else []), shadow_rng)
        roi = full[v0:v1, u0:u1].reshape(-1)
        roi[final] = z_noisy  # the object's pixels as the partial cloud saw them
        roi[mask & ~final] = np.nan  # sensor dropouts
        full[v0:v1, u0:u1] = roi.reshape(v1 - v0, u1 - u0)
        if cut is not None:
            # the image cut stands for a wall just in front of the object over the whole image
            # beyond the cut line: a wall over the object's box only (session 32's data) outlined
            # the hidden part's extent, which no real occluder does
            theta, thr = cut
            iu, iv = np.meshgrid(np.arange(cfg.width), np.arange(cfg.height))
            wall = iu * np.cos(theta) + iv * np.sin(theta) >= thr
            front = t_hit[idx[~keep]].min() - shadow_rng.uniform(0.01, 0.06)
            full[wall] = np.fmin(full[wall], front)
        k = CameraIntrinsics(cfg.width, cfg.height, cfg.fx, cfg.fy, cfg.cx, cfg.cy)
        pts = shadow_points(
            pool_depth(full, SHADOW_POOL), k, can_w @ w_c, cube, cfg.shadow_points, shadow_rng
        )
        shadow = np.full((cfg.shadow_points, 3), np.nan, dtype=np.float32) if pts is None else pts
    return View(
        partial_points=partial[sel].astype(np.float32),
        partial_count=n_p,
        sdf_points=q,
        sdf_values=sdf.astype(np.float32),
        surface_points=surf.astype(np.float32),
        surface_normals=surf_n.astype(np.float32),
        world_from_canonical=w_can,
        world_from_object=world_from_object,
        world_from_camera=w_c,
        visible_fraction=visible_fraction,
        occlusion_kind=occ_kind,
        pose_kind=pose_kind,
        pose_cluster=cluster,
        outside_cube_fraction=outside,
        shadow_points=shadow,
        seconds=time.perf_counter() - t0,
    )


# --------------------------------------------------------------------------- one shape


def held_out_view(
    category: str, k: int = 0, seed: int = 1_000_000
) -> tuple[np.ndarray, np.ndarray, trimesh.Trimesh]:
    """View ``k`` of test-split shape ``k`` made by this pipeline (rng ``[seed, k, ...]``):
    (world points (N, 3), camera_to_world (4, 4), the world ground-truth mesh). The checkpoint
    test's fixed view is ``k = 0``; ``bench diversity`` uses several."""
    shape = shape_source(category, None, "test")(k, np.random.default_rng([seed, k, 0]))
    rng = np.random.default_rng([seed, k, 1])
    cfg = DataConfig()
    poses = resting_poses(shape.mesh, cfg.drops, rng, cfg.cluster_angle_deg)
    v = simulate_view(shape, poses, cfg, Cube.for_category(category), rng)
    m = v.world_from_canonical
    gt = shape.mesh.copy()
    gt.apply_transform(v.world_from_object)
    return v.partial_points.astype(float) @ m[:3, :3].T + m[:3, 3], v.world_from_camera, gt


def build_shape(
    shape: Shape,
    views: int,
    cfg: DataConfig,
    cube: Cube,
    rng: np.random.Generator,
    shadow_rng: np.random.Generator | None = None,
) -> tuple[dict[str, np.ndarray], dict]:
    """All views of one shape as the ``.npz`` arrays (see README.md) plus a summary dict
    (``shadow_points`` only with ``shadow_rng``, see ``simulate_view``)."""
    t0 = time.perf_counter()
    poses = resting_poses(shape.mesh, cfg.drops, rng, cfg.cluster_angle_deg)
    t_pose = time.perf_counter() - t0
    vs = [simulate_view(shape, poses, cfg, cube, rng, shadow_rng) for _ in range(views)]
    arrays = {
        "partial_points": np.stack([v.partial_points for v in vs]),
        "partial_count": np.array([v.partial_count for v in vs], dtype=np.int32),
        "sdf_points": np.stack([v.sdf_points for v in vs]),
        "sdf_values": np.stack([v.sdf_values for v in vs]),
        "surface_points": np.stack([v.surface_points for v in vs]),
        "surface_normals": np.stack([v.surface_normals for v in vs]),
        "world_from_canonical": np.stack([v.world_from_canonical for v in vs]),
        "world_from_object": np.stack([v.world_from_object for v in vs]),
        "world_from_camera": np.stack([v.world_from_camera for v in vs]),
        "visible_fraction": np.array([v.visible_fraction for v in vs], dtype=np.float32),
        "occlusion_kind": np.array([v.occlusion_kind for v in vs], dtype=np.int8),
        "pose_kind": np.array([v.pose_kind for v in vs], dtype=np.int8),
        "pose_cluster": np.array([v.pose_cluster for v in vs], dtype=np.int16),
        "resting_up": poses.cluster_up.astype(np.float32),
        "resting_count": poses.cluster_count.astype(np.int32),
        "intrinsics": cfg.intrinsics.astype(np.float32),
        "cube": np.array([*cube.center, cube.half], dtype=np.float32),
        "mesh_vertices": np.asarray(shape.mesh.vertices, dtype=np.float32),
        "mesh_faces": np.asarray(shape.mesh.faces, dtype=np.int32),
    }
    if all(v.shadow_points is not None for v in vs):
        arrays["shadow_points"] = np.stack([v.shadow_points for v in vs])
    summary = {
        "name": shape.name,
        "source": shape.source,
        "resting_clusters": len(poses.cluster_count),
        "pose_seconds": round(t_pose, 4),
        "view_seconds": [round(v.seconds, 4) for v in vs],
        "visible_fraction": [round(v.visible_fraction, 4) for v in vs],
        "outside_cube_fraction": max(v.outside_cube_fraction for v in vs),
        "outside_cube_fractions": [round(v.outside_cube_fraction, 4) for v in vs],
    }
    return arrays, summary


def _shape_job(args: tuple) -> tuple[int, dict]:
    """Worker: build and write shape ``index`` (deterministic from (seed, index))."""
    index, category, objects_dir, split, views, cfg_d, cube_half, seed, out = args
    cfg = DataConfig.from_dict(cfg_d)
    cube = Cube.for_category(category, cube_half)
    src = shape_source(category, objects_dir, split)
    shape = src(index, np.random.default_rng([seed, index, 0]))
    arrays, summary = build_shape(
        shape,
        views,
        cfg,
        cube,
        np.random.default_rng([seed, index, 1]),
        np.random.default_rng([seed, index, 2]),
    )
    fname = f"{index:05d}.npz"
    np.savez_compressed(Path(out) / fname, **arrays)
    summary["file"] = fname
    return index, summary


def _git_commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).parent,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def build_dataset(
    category: str,
    num_shapes: int,
    views_per_shape: int,
    out: str | Path,
    objects_dir: str | None = None,
    split: str = "train",
    seed: int = 0,
    cfg: DataConfig | None = None,
    cube_half: float | None = None,
    workers: int = 1,
    progress: Callable[[int, int, dict], None] | None = None,
) -> dict:
    """Write ``num_shapes`` shape files and ``manifest.json`` to ``out``; returns the manifest.

    A dataset grows: shapes already in ``out`` under a manifest with the same settings (category,
    split, objects, seed, views per shape, ``DataConfig``, cube) are kept, not rebuilt (shape
    ``i`` depends only on (seed, i), so they are the same shapes); only the missing indices are
    built. Any other setting rebuilds every shape."""
    cfg = cfg or DataConfig()
    cube = Cube.for_category(category, cube_half)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    old = _reusable_manifest(out, category, split, objects_dir, seed, views_per_shape, cfg, cube)
    summaries: dict[int, dict] = {
        i: s
        for i, s in enumerate(old["shapes"] if old else [])
        if i < num_shapes and (out / s["file"]).exists()
    }
    if summaries:
        log.info("%s: keeping %d shapes already built", out, len(summaries))
    jobs = [
        (i, category, objects_dir, split, views_per_shape, cfg.to_dict(), cube.half, seed, str(out))
        for i in range(num_shapes)
        if i not in summaries
    ]
    t0 = time.perf_counter()

    def run() -> Iterator[tuple[int, dict]]:
        if workers <= 1:
            yield from map(_shape_job, jobs)
        else:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(workers) as pool:
                yield from pool.imap_unordered(_shape_job, jobs)

    for done, (i, s) in enumerate(run(), 1):
        summaries[i] = s
        if progress:
            progress(done, len(jobs), s)
    wall = time.perf_counter() - t0
    shapes = [summaries[i] for i in range(num_shapes)]
    view_s = [t for s in shapes for t in s["view_seconds"]]
    vis = [v for s in shapes for v in s["visible_fraction"]]
    # per view where the manifest has it (shapes kept from an older manifest: their maximum)
    outside = [
        f for s in shapes for f in s.get("outside_cube_fractions", [s["outside_cube_fraction"]])
    ]
    cut = float(np.mean(np.asarray(outside) > CUT_VIEW_FRACTION))
    if cut > CUT_VIEWS_WARN:
        log.warning(
            "%.1f%% of the views have more than %.0f%% of the surface outside the %s cube "
            "(half %.3f m): the completions of such views are cut off; consider --cube-half",
            100 * cut,
            100 * CUT_VIEW_FRACTION,
            category,
            cube.half,
        )
    manifest = {
        "format_version": FORMAT_VERSION,
        "category": category,
        "count": num_shapes,
        "views_per_shape": views_per_shape,
        "split": split,
        "objects_dir": objects_dir,
        "seed": seed,
        "seeds": {
            "shape_rng": "default_rng([seed, index, 0])",
            "view_rng": "default_rng([seed, index, 1])",
            "shadow_rng": "default_rng([seed, index, 2])",
        },
        "cube": {"half": cube.half, "center": list(cube.center)},
        "settings": cfg.to_dict(),
        "commit": _git_commit(),
        "timing": {
            "wall_seconds": round(wall, 2),
            "workers": workers,
            "view_seconds_mean": round(float(np.mean(view_s)), 4),
            "view_seconds_p50": round(float(np.median(view_s)), 4),
            "pose_seconds_mean": round(float(np.mean([s["pose_seconds"] for s in shapes])), 4),
        },
        "stats": {
            "visible_fraction_mean": round(float(np.mean(vis)), 4),
            "outside_cube_fraction_max": max(s["outside_cube_fraction"] for s in shapes),
            "views_cut_by_cube": round(cut, 4),
        },
        "shapes": shapes,
    }
    if old:
        kept = num_shapes - len(jobs)
        manifest["grown_from"] = {"kept_shapes": kept, "commit": old.get("commit")}
        manifest["timing"]["built_shapes"] = len(jobs)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest


def _reusable_manifest(
    out: Path,
    category: str,
    split: str,
    objects_dir: str | None,
    seed: int,
    views_per_shape: int,
    cfg: DataConfig,
    cube: Cube,
) -> dict | None:
    """The manifest in ``out`` when its shapes were built with these settings, else None."""
    path = out / "manifest.json"
    if not path.exists():
        return None
    try:
        m = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    same = (
        m.get("format_version") == FORMAT_VERSION
        and m.get("category") == category
        and m.get("split") == split
        and m.get("objects_dir") == objects_dir
        and m.get("seed") == seed
        and m.get("views_per_shape") == views_per_shape
        # a key added since (its default reproduces how the shapes were made) counts as default
        and isinstance(m.get("settings"), dict)
        and json.loads(json.dumps(DataConfig.from_dict(m["settings"]).to_dict()))
        == json.loads(json.dumps(cfg.to_dict()))
        and m.get("cube") == {"half": cube.half, "center": list(cube.center)}
    )
    return m if same else None


# --------------------------------------------------------------------------- loading

ARRAY_KEYS_PER_VIEW = (
    "partial_points",
    "partial_count",
    "sdf_points",
    "sdf_values",
    "surface_points",
    "surface_normals",
    "world_from_canonical",
    "world_from_camera",
    "visible_fraction",
    "occlusion_kind",
    "pose_kind",
)
#: per-view arrays ``load_views`` also reads when every shape file has them
OPTIONAL_KEYS_PER_VIEW = ("shadow_points",)


@dataclass
class ViewSet:
    """All views of a dataset folder stacked in memory (per-view arrays as in README.md).

    ``shape_index``: (V,) int index of the shape each view came from.
    """

    arrays: dict[str, np.ndarray]
    shape_index: np.ndarray
    manifest: dict

    def __len__(self) -> int:
        return len(self.shape_index)

    def subset(self, views: np.ndarray) -> ViewSet:
        """The views at the given indices."""
        return ViewSet(
            {k: v[views] for k, v in self.arrays.items()}, self.shape_index[views], self.manifest
        )


def load_views(folder: str | Path, keys: tuple[str, ...] = ARRAY_KEYS_PER_VIEW) -> ViewSet:
    """Read every shape file listed in ``folder/manifest.json`` (missing files are skipped),
    with the ``OPTIONAL_KEYS_PER_VIEW`` that every file has."""
    folder = Path(folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (*keys, *OPTIONAL_KEYS_PER_VIEW)}
    sidx = []
    for i, s in enumerate(manifest["shapes"]):
        f = folder / s["file"]
        if not f.exists():
            log.warning("missing %s", f)
            continue
        with np.load(f) as z:
            for k in parts:
                if k in z:
                    parts[k].append(z[k])
            sidx.append(np.full(len(z["partial_count"]), i))
    arrays = {k: np.concatenate(v) for k, v in parts.items() if v and len(v) == len(sidx)}
    return ViewSet(arrays, np.concatenate(sidx), manifest)


def reframe_views(views: ViewSet, yaw: str) -> None:
    """Turn every view of ``views`` (stored in the camera-yaw canonical frame) in place into the
    ``yaw`` frame of ``canonical_from_observation``, from its stored partial points: its point
    and normal arrays and ``world_from_canonical`` (needs ``world_from_camera`` loaded)."""
    if yaw == "camera":
        return
    if yaw not in CANONICAL_YAWS:
        raise ValueError(f"yaw must be one of {CANONICAL_YAWS}, got {yaw!r}")
    a = views.arrays
    for v in range(len(views)):
        w_can = a["world_from_canonical"][v]
        cam = _transform(np.linalg.inv(w_can), a["world_from_camera"][v][None, :3, 3])[0]
        r = principal_yaw(a["partial_points"][v], cam)
        rot = r[:3, :3].astype(a["partial_points"].dtype)
        for k in (
            "partial_points",
            "sdf_points",
            "surface_points",
            "surface_normals",
            "shadow_points",
        ):
            if k in a:
                a[k][v] = a[k][v] @ rot  # p_principal = rot^T p, as rows
        a["world_from_canonical"][v] = w_can @ r


# --------------------------------------------------------------------------- CLI


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--category", required=True)
    ap.add_argument("--num-shapes", type=int, required=True)
    ap.add_argument("--views-per-shape", type=int, default=8)
    ap.add_argument("--out", required=True)
    ap.add_argument("--objects", default=None, help="objects folder (default: procedural)")
    ap.add_argument("--split", default="train", choices=["train", "test"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cube-half", type=float, default=None, help="override the category's cube")
    ap.add_argument("--sdf-samples", type=int, default=None)
    ap.add_argument("--drops", type=int, default=None)
    ap.add_argument("--workers", type=int, default=1)
    d = DataConfig()
    ap.add_argument(
        "--occlusion-prob", type=float, default=d.occlusion_prob, help="views with an occluder"
    )
    ap.add_argument(
        "--max-removed",
        type=float,
        default=d.max_removed,
        help="an occluded view loses r ~ U(0, this) of the object's visible pixels",
    )
    ap.add_argument(
        "--shadow-points",
        type=int,
        default=d.shadow_points,
        help="shadow points per view (for a cond_shadow checkpoint; 0: none)",
    )
    ap.add_argument(
        "--occluder-clearance",
        choices=OCCLUDER_CLEARANCES,
        default=d.occluder_clearance,
        help="an occluder stands clear of the object's bounding circle or of its footprint",
    )
    ap.add_argument(
        "--occluder-ref-height",
        type=float,
        default=d.occluder_ref_height,
        help="occluders are 0.3-1.5x max(object height, this) tall (m; 0: the object's height)",
    )
    ap.add_argument(
        "--occluder-tries", type=int, default=d.occluder_tries, help="placements per occluder"
    )
    ap.add_argument(
        "--sensor",
        choices=SENSORS,
        default=d.sensor,
        help="depth sensor model: the pipeline's simple one or the executor camera's own",
    )
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stdout)
    cfg = DataConfig(
        occlusion_prob=a.occlusion_prob,
        max_removed=a.max_removed,
        shadow_points=a.shadow_points,
        occluder_clearance=a.occluder_clearance,
        occluder_ref_height=a.occluder_ref_height,
        occluder_tries=a.occluder_tries,
        sensor=a.sensor,
    )
    if a.sdf_samples:
        cfg.sdf_samples = a.sdf_samples
    if a.drops:
        cfg.drops = a.drops
    t0 = time.perf_counter()

    def progress(done: int, total: int, s: dict) -> None:
        el = time.perf_counter() - t0
        log.info(
            "[%d/%d] %s clusters=%d pose=%.2fs view=%.3fs vis=%s  elapsed %.0fs eta %.0fs",
            done,
            total,
            s["name"],
            s["resting_clusters"],
            s["pose_seconds"],
            float(np.mean(s["view_seconds"])),
            s["visible_fraction"],
            el,
            el / done * (total - done),
        )

    m = build_dataset(
        a.category,
        a.num_shapes,
        a.views_per_shape,
        a.out,
        a.objects,
        a.split,
        a.seed,
        cfg,
        a.cube_half,
        a.workers,
        progress,
    )
    log.info("done: %s", json.dumps({**m["timing"], **m["stats"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
