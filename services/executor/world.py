"""The simulated tabletop: a PyBullet world with a static table and dynamic objects.

Frames and units: metres, kilograms, seconds; world z up; the table top is the plane z = 0; the
Panda base (loaded by ``robot.py``) sits at the world origin, so the table leaves it room at
x < 0.15. Objects live in the workspace x in [0.35, 0.70], y in [-0.25, 0.25]. Quaternions are
(x, y, z, w). A body's pose is its object frame, which is the ``ObjectModel`` frame (origin at the
centre of mass), so ``object_pose`` needs no inertial offset.

Collision geometry: a dynamic ``GEOM_MESH`` collides as ONE convex hull, so concave objects are
built from convex pieces (``ObjectModel.parts`` when given, else a decomposition of the mesh, cached
on disk keyed by a hash of the mesh). Convex objects use their hull directly. See
``decompose`` for the methods.

Every ``World`` owns its own ``BulletClient`` in DIRECT mode; no global connection is used.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pybullet
import trimesh
from pybullet_utils.bullet_client import BulletClient
from scipy.cluster.vq import kmeans2
from scipy.spatial import ConvexHull, QhullError, cKDTree

from scgrasp.geometry import matrix_to_pose, pose_matrix
from scgrasp.objects.model import ObjectModel

log = logging.getLogger(__name__)

#: Categories treated as round (small rolling/spinning friction so they do not roll forever).
ROUND_CATEGORIES: tuple[str, ...] = ("apple", "bottle", "bowl", "can")

#: Version of the decomposition code; part of the cache key so stale caches are never reused.
_DECOMP_VERSION = "1"


@dataclass(frozen=True)
class PhysicsParams:
    """Every physical parameter of the world, reported with results (``as_dict``).

    Attributes:
        gravity: m/s^2 along world z.
        time_step: s per simulation step (1/240, as VGN).
        solver_iterations: constraint solver iterations per step. 50: the top of the range the
            grasp trials held in (10-50); VGN uses 150, which costs ~2x the wall time.
        deterministic_overlapping_pairs: 1 makes runs bit-identical across processes.
        table_size: (x, y, thickness) in m of the static table box.
        table_center_xy: (x, y) in m of the table centre; the top is at z = 0.
        table_friction: lateral friction of the table.
        table_rgba: table colour for rendering.
        restitution: restitution of objects and table (0: no bouncing).
        rolling_friction: rolling friction of round objects (``ROUND_CATEGORIES``).
        spinning_friction: spinning (torsional) friction of round objects.
        other_rolling_friction: rolling friction of the other objects.
        other_spinning_friction: spinning friction of the other objects.
        linear_damping: PyBullet linear damping of objects.
        angular_damping: PyBullet angular damping of objects.
        rest_linear_velocity: m/s; an object is "at rest" below this linear speed ...
        rest_angular_velocity: rad/s; ... and this angular speed.
        collision_margin: m; Bullet's convex margin on object shapes (its default, ~1 mm,
            leaves objects floating 1 mm above the table; 0.5 mm floats them 0.4 mm).
        hull_categories: categories whose collision is their convex hull whatever the mesh
            (an apple's stem dimple or a can's rim recess do not matter for grasping).
        convex_tolerance: a mesh counts as convex when volume / hull volume >= 1 - this.
        decomposition: ``"voxel"`` (default, fast) or ``"vhacd"`` (pybullet V-HACD) for concave
            meshes without ``parts``.
        max_parts: upper bound on convex pieces per object.
    """

    gravity: float = -9.81
    time_step: float = 1.0 / 240.0
    solver_iterations: int = 50
    deterministic_overlapping_pairs: int = 1
    table_size: tuple[float, float, float] = (1.1, 1.2, 0.05)
    table_center_xy: tuple[float, float] = (0.35, 0.0)
    table_friction: float = 0.5
    table_rgba: tuple[float, float, float, float] = (0.82, 0.71, 0.55, 1.0)
    restitution: float = 0.0
    rolling_friction: float = 1e-4
    spinning_friction: float = 1e-3
    other_rolling_friction: float = 0.0
    other_spinning_friction: float = 1e-3
    linear_damping: float = 0.04
    angular_damping: float = 0.04
    rest_linear_velocity: float = 5e-3
    rest_angular_velocity: float = 5e-2
    collision_margin: float = 0.0005
    convex_tolerance: float = 0.03
    hull_categories: tuple[str, ...] = ("apple", "box", "can")
    decomposition: str = "voxel"
    max_parts: int = 24

    def as_dict(self) -> dict:
        """Plain-JSON dict of all parameters."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


@dataclass
class SettleResult:
    """Outcome of ``World.settle``.

    Attributes:
        settled: every object below the rest velocities at the end.
        steps: simulation steps taken.
        sim_time: simulated seconds taken.
        wall_time: wall-clock seconds taken.
    """

    settled: bool
    steps: int
    sim_time: float
    wall_time: float


@dataclass
class _ShapeEntry:
    collision: int
    visual_file: str
    n_parts: int


def mesh_key(mesh: trimesh.Trimesh) -> str:
    """Hex digest identifying a mesh by its vertices (float64, rounded to 1 um) and faces."""
    h = hashlib.sha1()
    h.update(np.round(np.asarray(mesh.vertices, dtype=np.float64), 6).tobytes())
    h.update(np.asarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()[:24]


def is_convex(mesh: trimesh.Trimesh, tolerance: float = 0.03) -> bool:
    """True when the mesh volume is within ``tolerance`` of its convex hull's volume."""
    hull_volume = float(mesh.convex_hull.volume)
    return hull_volume > 0 and abs(float(mesh.volume)) / hull_volume >= 1.0 - tolerance


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence C-level stdout (V-HACD prints its progress there)."""
    fd = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        yield
    finally:
        os.dup2(fd, 1)
        os.close(fd)
        os.close(null)


def _hull_of(points: np.ndarray) -> trimesh.Trimesh | None:
    if len(points) < 4:
        return None
    try:
        m = trimesh.convex.convex_hull(points)
    except QhullError:
        return None
    return m if m.volume > 1e-12 else None


def _voxel_decompose(
    mesh: trimesh.Trimesh, max_parts: int, gap_tol: float = 0.003
) -> list[trimesh.Trimesh]:
    """Fast approximate convex decomposition: split clusters of occupied cells until convex.

    The mesh's occupancy is sampled on a grid (pitch 1/56 of its largest extent, 2-3 mm, Open3D
    ``compute_occupancy``). Clusters of occupied cells are split in two (2-means seeded on the
    median plane of their main axis), the most concave first, while the empty cells inside a
    cluster's convex hull reach deeper than ``gap_tol`` metres below the hull, up to
    ``max_parts`` clusters. Each piece is the convex hull of the mesh surface points
    (vertices plus a fixed sampling) nearest to that cluster, plus its interior cell centres, so
    pieces lie on the true surface rather than on voxel corners.
    """
    import open3d as o3d
    from scipy.ndimage import binary_erosion, generate_binary_structure

    ndimage_cross = generate_binary_structure(3, 1)

    pitch = float(np.clip(mesh.extents.max() / 56.0, 0.002, 0.003))
    lo, hi = mesh.bounds[0] - pitch, mesh.bounds[1] + pitch
    axes = [np.arange(lo[i], hi[i] + 0.5 * pitch, pitch) for i in range(3)]
    shape = tuple(len(a) for a in axes)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)),
    )
    occ = scene.compute_occupancy(o3d.core.Tensor(grid.astype(np.float32))).numpy() > 0.5
    occ3 = occ.reshape(shape)
    cell_ijk = np.argwhere(occ3)
    centers = grid[np.flatnonzero(occ)]
    if len(centers) < 8:
        return [mesh.convex_hull]

    # the hull of a cluster is the hull of its cells that touch an empty cell
    boundary3 = occ3 & ~binary_erosion(occ3, structure=ndimage_cross, border_value=0)
    boundary = boundary3[cell_ijk[:, 0], cell_ijk[:, 1], cell_ijk[:, 2]]

    def concavity(idx: np.ndarray) -> float:
        """Depth (m) of the deepest empty cell inside the hull of the cluster's cell centres."""
        if len(idx) < 8:
            return 0.0
        shell = centers[idx[boundary[idx]]]
        try:
            hull = ConvexHull(shell)
        except QhullError:
            return 0.0
        i0, i1 = cell_ijk[idx].min(axis=0), cell_ijk[idx].max(axis=0) + 1
        empty = ~occ3[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]]
        if not empty.any():
            return 0.0
        pts = np.argwhere(empty)
        pts = pts[:: max(1, len(pts) // 3000)] + i0  # a strided subset ranks clusters as well
        pts = np.stack([axes[k][pts[:, k]] for k in range(3)], axis=1)
        depth = -(pts @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1)
        deepest = float(depth.max()) if len(depth) else 0.0
        return deepest if deepest > gap_tol else 0.0

    clusters = [np.arange(len(centers))]
    scores = [concavity(clusters[0])]
    while len(clusters) < max_parts:
        i = int(np.argmax(scores))
        if scores[i] <= 0.0:
            break
        idx = clusters.pop(i)
        scores.pop(i)
        pts = centers[idx]
        mu = pts.mean(axis=0)
        axis = np.linalg.svd(pts - mu, full_matrices=False)[2][0]
        side = (pts - mu) @ axis > 0
        init = np.stack([pts[side].mean(axis=0), pts[~side].mean(axis=0)])
        _, lab = kmeans2(pts, init, iter=8, minit="matrix")
        if lab.min() == lab.max():
            lab = side.astype(int)
        for k in (0, 1):
            sub_idx = idx[lab == k]
            if len(sub_idx):
                clusters.append(sub_idx)
                scores.append(concavity(sub_idx))

    surf, _ = trimesh.sample.sample_surface(mesh, 4000, seed=0)
    surf = np.concatenate([np.asarray(mesh.vertices), np.asarray(surf)])
    label_of_cell = np.empty(len(centers), dtype=int)
    for k, idx in enumerate(clusters):
        label_of_cell[idx] = k
    _, near = cKDTree(centers).query(surf)
    surf_label = label_of_cell[near]
    inner3 = binary_erosion(occ3, structure=np.ones((3, 3, 3), bool))
    interior = inner3[cell_ijk[:, 0], cell_ijk[:, 1], cell_ijk[:, 2]]
    parts = []
    for k, idx in enumerate(clusters):
        hull = _hull_of(np.concatenate([surf[surf_label == k], centers[idx][interior[idx]]]))
        if hull is not None:
            parts.append(hull)
    return parts


def _vhacd_decompose(mesh: trimesh.Trimesh, max_parts: int) -> list[trimesh.Trimesh]:
    """PyBullet V-HACD (resolution 50k, depth 10): 1-20 s for thin-walled meshes; quiet."""
    with tempfile.TemporaryDirectory() as tmp:
        src, dst, logf = (os.path.join(tmp, n) for n in ("in.obj", "out.obj", "log.txt"))
        mesh.export(src)
        with _quiet_stdout():
            pybullet.vhacd(
                src, dst, logf, resolution=50000, depth=10, concavity=0.0025, maxNumVerticesPerCH=64
            )
        parts = [g for g in read_parts_obj(Path(dst)) if len(g.faces) >= 4]
    parts.sort(key=lambda m: -m.volume)
    return [p.convex_hull for p in parts[:max_parts]]


def decompose(
    mesh: trimesh.Trimesh,
    method: str = "voxel",
    max_parts: int = 24,
    convex_tolerance: float = 0.03,
) -> list[trimesh.Trimesh]:
    """Convex pieces covering ``mesh`` (same frame, metres).

    Args:
        mesh: watertight mesh.
        method: ``"voxel"`` (fast, see ``_voxel_decompose``), ``"vhacd"`` (PyBullet V-HACD) or
            ``"hull"`` (one convex hull).
        max_parts: upper bound on pieces.
        convex_tolerance: meshes this close to convex return their hull whatever the method.

    Returns:
        list of convex watertight meshes.
    """
    if method == "hull" or is_convex(mesh, convex_tolerance):
        return [mesh.convex_hull]
    if method == "voxel":
        parts = _voxel_decompose(mesh, max_parts)
    elif method == "vhacd":
        parts = _vhacd_decompose(mesh, max_parts)
    else:
        raise ValueError(f"unknown decomposition method {method!r}")
    return parts or [mesh.convex_hull]


def _write_parts_obj(parts: Sequence[trimesh.Trimesh], path: Path) -> None:
    """One OBJ with one ``o`` group per convex piece (PyBullet makes a compound of hulls)."""
    lines, offset = [], 1
    for i, part in enumerate(parts):
        lines.append(f"o part{i}")
        lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in part.vertices]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in part.faces]
        offset += len(part.vertices)
    _atomic_write(path, "\n".join(lines) + "\n")


def read_parts_obj(path: Path) -> list[trimesh.Trimesh]:
    """The pieces of a multi-object OBJ (one per ``o`` group; global vertex numbering)."""
    verts: list[list[float]] = []
    groups: list[list[list[int]]] = []
    for line in Path(path).read_text().splitlines():
        if line.startswith("o ") or (line.startswith("f ") and not groups):
            groups.append([])
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            groups[-1].append([int(tok.split("/")[0]) - 1 for tok in line.split()[1:4]])
    v = np.asarray(verts)
    out = []
    for faces in groups:
        if not faces:
            continue
        f = np.asarray(faces)
        used, inv = np.unique(f, return_inverse=True)
        out.append(trimesh.Trimesh(v[used], inv.reshape(f.shape), process=False))
    return out


def _write_visual_obj(mesh: trimesh.Trimesh, path: Path) -> None:
    """OBJ with per-vertex normals, split at sharp edges so boxes shade flat."""
    shaded = mesh.smooth_shaded
    v, n, f = shaded.vertices, shaded.vertex_normals, shaded.faces + 1
    lines = [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in v]
    lines += [f"vn {x:.5f} {y:.5f} {z:.5f}" for x, y, z in n]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in f]
    _atomic_write(path, "\n".join(lines) + "\n")


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)


def default_cache_dir() -> Path:
    """``$SCGRASP_COLLISION_CACHE`` or ``~/.cache/scgrasp/collision``."""
    env = os.environ.get("SCGRASP_COLLISION_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "scgrasp" / "collision"


@dataclass
class ObjectInfo:
    """What the world knows about one dynamic object body.

    Attributes:
        body: PyBullet body id in this world's client.
        model: the object.
        n_parts: convex pieces in its collision shape.
    """

    body: int
    model: ObjectModel
    n_parts: int


@dataclass
class _Stats:
    decompositions: int = 0
    decomposition_time: float = 0.0
    cache_hits: int = 0
    timings: dict = field(default_factory=dict)


class World:
    """A PyBullet world: gravity, a static table (top at z = 0) and dynamic objects.

    Args:
        params: physics parameters (defaults: ``PhysicsParams()``).
        cache_dir: where decompositions and visual OBJs are cached (default
            ``default_cache_dir()``).

    Attributes:
        client: this world's own ``BulletClient`` (DIRECT). Pass ``physicsClientId`` nowhere:
            call methods on it.
        params: the physics parameters.
        table_id: body id of the table (static, mass 0).
        objects: body id -> ``ObjectInfo`` for the dynamic objects added here.
    """

    def __init__(
        self, params: PhysicsParams | None = None, cache_dir: str | os.PathLike | None = None
    ) -> None:
        self.params = params or PhysicsParams()
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self.client = BulletClient(connection_mode=pybullet.DIRECT)
        self.objects: dict[int, ObjectInfo] = {}
        self.stats = _Stats()
        self._shapes: dict[str, _ShapeEntry] = {}
        self._reset_hooks: list = []
        self._sim_steps = 0
        self._configure()
        self.table_id = self._make_table()

    def reset(self) -> None:
        """Empty the simulation (``resetSimulation``), rebuild the table and run the reset hooks.

        Body ids restart (table 0, then whatever the hooks add, then objects), so a scene built
        after ``reset`` is bit-identical whatever was simulated before.
        """
        self.client.resetSimulation()
        self.objects.clear()
        self._shapes.clear()
        self._sim_steps = 0
        self._configure()
        self.table_id = self._make_table()
        for hook in self._reset_hooks:
            hook(self)

    def add_reset_hook(self, hook) -> None:
        """Call ``hook(world)`` after every ``reset`` (e.g. to reload the robot)."""
        self._reset_hooks.append(hook)

    # ------------------------------------------------------------------ setup
    def _configure(self) -> None:
        c, pp = self.client, self.params
        c.setGravity(0.0, 0.0, pp.gravity)
        c.setPhysicsEngineParameter(
            fixedTimeStep=pp.time_step,
            numSolverIterations=pp.solver_iterations,
            deterministicOverlappingPairs=pp.deterministic_overlapping_pairs,
            numSubSteps=0,
        )

    def _make_table(self) -> int:
        c, pp = self.client, self.params
        half = [pp.table_size[0] / 2, pp.table_size[1] / 2, pp.table_size[2] / 2]
        col = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        vis = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=pp.table_rgba)
        body = c.createMultiBody(
            0.0, col, vis, [pp.table_center_xy[0], pp.table_center_xy[1], -half[2]]
        )
        c.changeDynamics(body, -1, lateralFriction=pp.table_friction, restitution=pp.restitution)
        return body

    # ---------------------------------------------------------------- objects
    def collision_parts(self, obj: ObjectModel) -> list[trimesh.Trimesh]:
        """The convex pieces used for ``obj`` (object frame), computing and caching them."""
        return read_parts_obj(self._collision_file(obj))

    def _collision_file(self, obj: ObjectModel) -> Path:
        pp = self.params
        key = mesh_key(obj.mesh)
        if obj.parts:
            h = hashlib.sha1(key.encode())
            for part in obj.parts:
                h.update(mesh_key(part).encode())
            tag = "parts-" + h.hexdigest()[:24]
        else:
            method = "hull" if obj.category in pp.hull_categories else pp.decomposition
            tag = f"{method}{pp.max_parts}-{key}"
        path = self.cache_dir / f"col-v{_DECOMP_VERSION}-{tag}.obj"
        if path.exists():
            self.stats.cache_hits += 1
            return path
        t0 = time.perf_counter()
        if obj.parts:
            parts = [p.convex_hull for p in obj.parts]
        elif obj.category in pp.hull_categories:
            parts = [obj.mesh.convex_hull]
        else:
            parts = decompose(obj.mesh, pp.decomposition, pp.max_parts, pp.convex_tolerance)
        _write_parts_obj(parts, path)
        dt = time.perf_counter() - t0
        self.stats.decompositions += 1
        self.stats.decomposition_time += dt
        log.debug("decomposed %s into %d parts in %.3f s", obj.name, len(parts), dt)
        return path

    def _shape_for(self, obj: ObjectModel) -> _ShapeEntry:
        key = mesh_key(obj.mesh) + str(len(obj.parts))
        entry = self._shapes.get(key)
        if entry is not None:
            return entry
        col_path = self._collision_file(obj)
        n_parts = sum(1 for line in col_path.read_text().splitlines() if line.startswith("o "))
        vis_path = self.cache_dir / f"vis-v{_DECOMP_VERSION}-{mesh_key(obj.mesh)}.obj"
        if not vis_path.exists():
            _write_visual_obj(obj.mesh, vis_path)
        col = self.client.createCollisionShape(pybullet.GEOM_MESH, fileName=str(col_path))
        if col < 0:
            raise RuntimeError(f"PyBullet could not load collision shape {col_path}")
        entry = _ShapeEntry(col, str(vis_path), n_parts)
        self._shapes[key] = entry
        return entry

    def add_object(
        self,
        obj: ObjectModel,
        position: Sequence[float] = (0.5, 0.0, 0.1),
        quat: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    ) -> int:
        """Add a dynamic body for ``obj`` with its object frame at (position, quat).

        Visual: ``obj.mesh`` in ``obj.rgba``. Collision: convex pieces (see module docstring).
        Mass ``obj.mass`` kg, inertia diagonal of the uniform-density mesh in the object frame,
        lateral friction ``obj.friction``, rolling/spinning friction from ``params`` by category,
        restitution ``params.restitution``.

        Args:
            obj: the object (mesh in metres, origin at its centre of mass).
            position: (3,) world position in m of the object frame origin.
            quat: (4,) world orientation (x, y, z, w).

        Returns:
            the PyBullet body id.
        """
        c, pp = self.client, self.params
        entry = self._shape_for(obj)
        vis = c.createVisualShape(
            pybullet.GEOM_MESH, fileName=entry.visual_file, rgbaColor=list(obj.rgba)
        )
        body = c.createMultiBody(obj.mass, entry.collision, vis, list(position), list(quat))
        inertia = np.asarray(obj.mesh.moment_inertia) * (obj.density / obj.mesh.density)
        diag = np.maximum(np.diag(inertia), 1e-9)
        rnd = obj.category in ROUND_CATEGORIES
        c.changeDynamics(
            body,
            -1,
            lateralFriction=obj.friction,
            rollingFriction=pp.rolling_friction if rnd else pp.other_rolling_friction,
            spinningFriction=pp.spinning_friction if rnd else pp.other_spinning_friction,
            restitution=pp.restitution,
            linearDamping=pp.linear_damping,
            angularDamping=pp.angular_damping,
            localInertiaDiagonal=diag.tolist(),
            collisionMargin=pp.collision_margin,
        )
        self.objects[body] = ObjectInfo(body, obj, entry.n_parts)
        return body

    def remove_object(self, body: int) -> None:
        """Remove a dynamic object body (its cached shape stays for reuse)."""
        self.objects.pop(body)
        self.client.removeBody(body)

    def clear_objects(self) -> None:
        """Remove every dynamic object added with ``add_object``."""
        for body in list(self.objects):
            self.remove_object(body)

    @property
    def object_ids(self) -> list[int]:
        """Body ids of the dynamic objects, in insertion order."""
        return list(self.objects)

    def object_pose(self, body: int) -> np.ndarray:
        """(4, 4) world pose of a body's object frame (for objects: the ``ObjectModel`` frame)."""
        pos, quat = self.client.getBasePositionAndOrientation(body)
        return pose_matrix(pos, quat)

    def set_object_pose(self, body: int, pose: np.ndarray) -> None:
        """Teleport a body to a (4, 4) world pose and zero its velocity."""
        pos, quat = matrix_to_pose(pose)
        self.client.resetBasePositionAndOrientation(body, pos.tolist(), quat.tolist())
        self.client.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    def velocities(self, bodies: Sequence[int] | None = None) -> np.ndarray:
        """(N, 2) linear (m/s) and angular (rad/s) speeds of the bodies (default: all objects)."""
        bodies = self.object_ids if bodies is None else list(bodies)
        out = np.zeros((len(bodies), 2))
        for i, b in enumerate(bodies):
            lin, ang = self.client.getBaseVelocity(b)
            out[i] = np.linalg.norm(lin), np.linalg.norm(ang)
        return out

    def at_rest(self, bodies: Sequence[int] | None = None) -> bool:
        """True when every body is below ``params.rest_*_velocity``."""
        v = self.velocities(bodies)
        pp = self.params
        return bool(
            np.all(v[:, 0] < pp.rest_linear_velocity) and np.all(v[:, 1] < pp.rest_angular_velocity)
        )

    # ---------------------------------------------------------------- stepping
    @property
    def sim_time(self) -> float:
        """Simulated seconds stepped so far."""
        return self._sim_steps * self.params.time_step

    def step(self, n: int = 1) -> None:
        """Advance the simulation ``n`` fixed steps."""
        for _ in range(n):
            self.client.stepSimulation()
        self._sim_steps += n

    def settle(
        self,
        max_s: float = 2.0,
        min_s: float = 0.1,
        check_every: int = 12,
        bodies: Sequence[int] | None = None,
    ) -> SettleResult:
        """Step until every object is at rest (checked every ``check_every`` steps after
        ``min_s``) or ``max_s`` simulated seconds have passed."""
        t0 = time.perf_counter()
        dt = self.params.time_step
        max_steps = round(max_s / dt)
        min_steps = round(min_s / dt)
        steps = 0
        settled = False
        while steps < max_steps:
            n = min(check_every, max_steps - steps)
            self.step(n)
            steps += n
            if steps >= min_steps and self.at_rest(bodies):
                settled = True
                break
        if not settled:
            settled = self.at_rest(bodies)
        return SettleResult(settled, steps, steps * dt, time.perf_counter() - t0)

    def in_collision(
        self, body: int, others: Sequence[int] | None = None, margin: float = 0.0
    ) -> bool:
        """True when ``body`` is within ``margin`` m of (or penetrates) any of ``others``
        (default: every other object and the table). Needs no stepping."""
        others = [
            b
            for b in ([*self.object_ids, self.table_id] if others is None else others)
            if b != body
        ]
        return any(self.client.getClosestPoints(body, other, margin) for other in others)

    # ---------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Disconnect this world's client."""
        with contextlib.suppress(Exception):
            self.client.disconnect()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
