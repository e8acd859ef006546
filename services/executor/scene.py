"""Cluttered tabletop scenes, deterministic by seed.

A ``SceneSpec`` says what to build; ``SceneBuilder.build`` resets the ``World`` (so the result does
not depend on what was simulated before), places the objects upright with random yaw in the
workspace (x in [0.35, 0.70], y in [-0.25, 0.25], metres, world frame), drops them from
``DROP_HEIGHT`` and settles them, and measures the primary target's visible fraction from the
camera until it falls in the requested clutter band.

Visible fraction of an object = pixels where the camera sees it in the scene / pixels it covers
when it is alone at the same pose. Both counts come from an Open3D raycast of the ground-truth
meshes through the camera's pixel centres at ``visibility_scale`` of the camera resolution (the
PyBullet render agrees with such raycasts to < 1 mm in depth and > 99% of pixels in ids; the robot
is not part of the measure). Bands (``CLUTTER_BANDS``): easy > 0.70, normal 0.40-0.70,
hard 0.20-0.40.

Layouts:
- ``"A"``: targets a pringles can (can/"pringles") and a wooden block (box/"wooden_block") among
  3-5 objects of the other categories (apple, bottle, bowl, hammer); with clutter "hard" and the
  can as primary target two of them are bottles (nothing shorter hides 60% of a 23 cm can);
- ``"B"``: targets a hammer, a bowl, an apple and a bottle plus 1-3 distractors (cans, boxes);
- ``"random"``: one target (``objects[target]`` or a random category) among 2-5 random others.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

from scgrasp.objects.model import CATEGORIES, ObjectModel
from services.executor.camera import Camera, CameraIntrinsics, pixel_rays
from services.executor.world import SettleResult, World

log = logging.getLogger(__name__)

#: Workspace bounds for object centres, world metres: (x_min, x_max), (y_min, y_max).
WORKSPACE_X: tuple[float, float] = (0.35, 0.70)
WORKSPACE_Y: tuple[float, float] = (-0.25, 0.25)
#: Objects start this far (m) above their resting height and are dropped.
DROP_HEIGHT: float = 0.015
#: Visible-fraction bands (lo, hi] of the primary target per clutter level.
CLUTTER_BANDS: dict[str, tuple[float, float]] = {
    "easy": (0.70, 1.0),
    "normal": (0.40, 0.70),
    "hard": (0.20, 0.40),
}
LAYOUT_A_OTHERS: tuple[str, ...] = ("apple", "bottle", "bowl", "hammer")
LAYOUT_B_TARGETS: tuple[str, ...] = ("hammer", "bowl", "apple", "bottle")
LAYOUT_B_DISTRACTORS: tuple[tuple[str, str | None], ...] = (
    ("can", "soda"),
    ("can", None),
    ("box", "cereal"),
    ("box", None),
)

#: ``source(category, rng, variant) -> ObjectModel``; the default uses ``scgrasp.objects``.
ObjectSource = Callable[[str, np.random.Generator, "str | None"], ObjectModel]


class SceneError(RuntimeError):
    """The requested scene could not be built within the allowed tries."""


@dataclass(frozen=True)
class ObjectRequest:
    """One object to put in a scene: a given model, or a category (+ seed, variant) to generate.

    Attributes:
        category: one of ``CATEGORIES`` (ignored when ``model`` is given).
        seed: generator seed; None draws one from the scene rng.
        variant: family variant, e.g. ``"pringles"``, ``"soda"``, ``"wooden_block"``, ``"cereal"``.
        model: a ready ``ObjectModel``.
    """

    category: str | None = None
    seed: int | None = None
    variant: str | None = None
    model: ObjectModel | None = None


@dataclass(frozen=True)
class SceneSpec:
    """What scene to build.

    Attributes:
        seed: everything random in the scene (objects, poses, retries) follows from it.
        layout: ``"random" | "A" | "B"`` (module docstring).
        clutter: ``"easy" | "normal" | "hard"``: the band of the primary target's visible fraction.
        objects: for ``"random"``, the full object list (empty: random); for ``"A"``/``"B"``,
            replaces the distractors (the layout's targets always come first).
        target: index of the primary target in the scene's object list (targets come first);
            None: 0.
        depth_noise: whether frames of this scene carry depth noise (used by ``render_scene``).
        n_others: ``"random"`` layout without ``objects``: how many non-targets (None: 2-5).
    """

    seed: int
    layout: str = "random"
    clutter: str = "easy"
    objects: tuple[ObjectRequest, ...] = ()
    target: int | None = None
    depth_noise: bool = True
    n_others: int | None = None


@dataclass
class SceneObject:
    """One object of a built scene.

    Attributes:
        id: index in ``Scene.objects``.
        body: PyBullet body id in the world.
        model: the object.
        category, label, color_name: from the model.
        pose: (4, 4) settled world pose of the object frame (origin at the centre of mass).
        mass: kg. friction: lateral friction.
        visible_fraction: measured visible fraction from the camera (see module docstring).
        is_target: one of the layout's targets.
    """

    id: int
    body: int
    model: ObjectModel
    category: str
    label: str
    color_name: str
    pose: np.ndarray
    mass: float
    friction: float
    visible_fraction: float
    is_target: bool


@dataclass
class Scene:
    """A built scene (the world holds it; poses are the settled ones).

    Attributes:
        spec: what was asked.
        objects: the objects, targets first.
        target_id: index in ``objects`` of the primary target (the one the clutter band applies to).
        physics: ``PhysicsParams.as_dict()``.
        attempts: placement attempts used.
        settle: the final settling outcome.
        wall_time: s to build.
    """

    spec: SceneSpec
    objects: list[SceneObject]
    target_id: int
    physics: dict
    attempts: int
    settle: SettleResult
    wall_time: float
    timings: dict = field(default_factory=dict)

    @property
    def target(self) -> SceneObject:
        """The primary target."""
        return self.objects[self.target_id]


def default_source(category: str, rng: np.random.Generator, variant: str | None) -> ObjectModel:
    """``scgrasp.objects.generate`` with a seed drawn from ``rng``."""
    from scgrasp.objects import generate

    return generate(category, int(rng.integers(2**31 - 1)), variant=variant)


def catalog_source(catalog) -> ObjectSource:
    """An ``ObjectSource`` drawing from a catalog (``scgrasp.objects.open_catalog(...)``)."""
    return lambda category, rng, variant: catalog.sample(category, rng, variant=variant)


class VisibilityMeter:
    """Visible fractions of objects from a camera by raycasting their meshes (Open3D).

    Args:
        camera: the camera.
        scale: resolution factor for the rays (0.5: 320x240).
    """

    def __init__(self, camera: Camera, scale: float = 0.5) -> None:
        self.intrinsics: CameraIntrinsics = camera.intrinsics.scaled(scale)
        self.rays = pixel_rays(self.intrinsics, camera.cam_to_world).astype(np.float32)
        self.cam_to_world = camera.cam_to_world

    def _window(self, verts: np.ndarray) -> tuple[slice, slice] | None:
        k, m = self.intrinsics, np.linalg.inv(self.cam_to_world)
        pc = verts @ m[:3, :3].T + m[:3, 3]
        pc = pc[pc[:, 2] > 1e-3]
        if not len(pc):
            return None
        u = pc[:, 0] / pc[:, 2] * k.fx + k.cx
        v = pc[:, 1] / pc[:, 2] * k.fy + k.cy
        u0, u1 = (
            int(np.clip(np.floor(u.min()), 0, k.width)),
            int(np.clip(np.ceil(u.max()) + 1, 0, k.width)),
        )
        v0, v1 = (
            int(np.clip(np.floor(v.min()), 0, k.height)),
            int(np.clip(np.ceil(v.max()) + 1, 0, k.height)),
        )
        if u1 <= u0 or v1 <= v0:
            return None
        return slice(v0, v1), slice(u0, u1)

    def measure(
        self,
        meshes_world: Sequence[tuple[np.ndarray, np.ndarray]],
        which: Sequence[int] | None = None,
    ) -> list[float]:
        """Visible fraction of each object in ``which`` (default all).

        Args:
            meshes_world: per object (vertices (V, 3) world m, faces (F, 3)).
            which: indices into ``meshes_world``.

        Returns:
            fractions in [0, 1]; 0 for an object that covers no pixel even alone.
        """
        which = range(len(meshes_world)) if which is None else which
        full = o3d.t.geometry.RaycastingScene()
        for v, f in meshes_world:
            full.add_triangles(
                o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32))
            )
        out = []
        for i in which:
            v, f = meshes_world[i]
            win = self._window(v)
            if win is None:
                out.append(0.0)
                continue
            rays = o3d.core.Tensor(np.ascontiguousarray(self.rays[win]))
            alone = o3d.t.geometry.RaycastingScene()
            alone.add_triangles(
                o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32))
            )
            n_alone = int(np.isfinite(alone.cast_rays(rays)["t_hit"].numpy()).sum())
            ids = full.cast_rays(rays)["geometry_ids"].numpy()
            n_seen = int((ids == i).sum())
            out.append(n_seen / n_alone if n_alone else 0.0)
        return out


def primary_hint(spec: SceneSpec) -> int:
    """The primary target index a spec asks for (None -> 0)."""
    return spec.target or 0


def _yaw_quat(yaw: float) -> np.ndarray:
    return Rotation.from_euler("z", yaw).as_quat()


class SceneBuilder:
    """Builds ``Scene``s into a ``World``.

    Args:
        world: the world to build into (reset on every build); default a new ``World()``.
        camera: the camera the clutter level is measured from; default ``Camera()``.
        source: where objects come from (``default_source``: procedural families;
            ``catalog_source(open_catalog(dir, split))`` for a catalog).
        visibility_scale: resolution factor of the visibility raycast.
        max_attempts: placement attempts before ``SceneError``.
        settle_s: max simulated seconds of settling per attempt.
    """

    def __init__(
        self,
        world: World | None = None,
        camera: Camera | None = None,
        source: ObjectSource | None = None,
        visibility_scale: float = 0.5,
        max_attempts: int = 40,
        settle_s: float = 1.5,
    ) -> None:
        self.world = world or World()
        self.camera = camera or Camera()
        self.source = source or default_source
        self.meter = VisibilityMeter(self.camera, visibility_scale)
        self.max_attempts = max_attempts
        self.settle_s = settle_s

    # ---------------------------------------------------------------- composition
    def _models(
        self, spec: SceneSpec, rng: np.random.Generator
    ) -> tuple[list[ObjectModel], int, int]:
        """(models targets first, number of targets, primary target index)."""

        def make(req: ObjectRequest) -> ObjectModel:
            if req.model is not None:
                return req.model
            if req.seed is not None:
                from scgrasp.objects import generate

                return generate(req.category, req.seed, variant=req.variant)
            return self.source(req.category, rng, req.variant)

        if spec.layout == "A":
            targets = [
                ObjectRequest("can", variant="pringles"),
                ObjectRequest("box", variant="wooden_block"),
            ]
            n = int(rng.integers(3, 6))
            cats = rng.choice(LAYOUT_A_OTHERS, size=n, replace=n > len(LAYOUT_A_OTHERS))
            if spec.clutter == "hard" and primary_hint(spec) == 0:
                cats[:2] = "bottle"  # a 23 cm pringles can is only hidden by tall neighbours
            others = list(spec.objects) or [ObjectRequest(str(c)) for c in cats]
        elif spec.layout == "B":
            targets = [ObjectRequest(c) for c in LAYOUT_B_TARGETS]
            n = int(rng.integers(1, 4))
            picks = rng.choice(len(LAYOUT_B_DISTRACTORS), size=n, replace=False)
            others = list(spec.objects) or [
                ObjectRequest(LAYOUT_B_DISTRACTORS[i][0], variant=LAYOUT_B_DISTRACTORS[i][1])
                for i in picks
            ]
        elif spec.layout == "random":
            if spec.objects:
                reqs = list(spec.objects)
                t = spec.target or 0
                targets, others = [reqs[t]], reqs[:t] + reqs[t + 1 :]
            else:
                targets = [ObjectRequest(str(rng.choice(CATEGORIES)))]
                n = spec.n_others if spec.n_others is not None else int(rng.integers(2, 6))
                others = [ObjectRequest(str(c)) for c in rng.choice(CATEGORIES, size=n)]
            models = [make(r) for r in targets + others]
            return models, 1, 0
        else:
            raise ValueError(f"unknown layout {spec.layout!r}")
        models = [make(r) for r in targets + others]
        primary = spec.target or 0
        if not 0 <= primary < len(targets):
            raise ValueError(f"target {primary} is not one of the {len(targets)} layout targets")
        return models, len(targets), primary

    # ---------------------------------------------------------------- placement
    def _rest_z(self, model: ObjectModel) -> float:
        return float(-model.mesh.vertices[:, 2].min())

    def _place(
        self,
        bodies: list[int],
        models: list[ObjectModel],
        primary: int,
        clutter: str,
        rng: np.random.Generator,
    ) -> bool:
        """Put every body at a random non-colliding upright pose; occluders in front of the
        primary target for normal/hard clutter. False if some object found no free spot."""
        w = self.world
        far = 10.0
        for i, b in enumerate(bodies):  # park everything away from the table
            w.client.resetBasePositionAndOrientation(b, [far + i, far, 1.0], [0, 0, 0, 1])
        radius = [float(np.linalg.norm(m.mesh.vertices[:, :2], axis=1).max()) for m in models]
        placed: list[int] = []

        def try_put(i: int, xy_sampler, tries: int = 25) -> bool:
            for _ in range(tries):
                xy = xy_sampler()
                if xy is None:
                    continue
                if not (
                    WORKSPACE_X[0] <= xy[0] <= WORKSPACE_X[1]
                    and WORKSPACE_Y[0] <= xy[1] <= WORKSPACE_Y[1]
                ):
                    continue
                pos = [float(xy[0]), float(xy[1]), self._rest_z(models[i]) + DROP_HEIGHT]
                quat = _yaw_quat(rng.uniform(-np.pi, np.pi)).tolist()
                w.client.resetBasePositionAndOrientation(bodies[i], pos, quat)
                if not w.in_collision(bodies[i], [bodies[j] for j in placed], margin=0.003):
                    placed.append(i)
                    return True
            w.client.resetBasePositionAndOrientation(bodies[i], [far + i, far, 1.0], [0, 0, 0, 1])
            return False

        def uniform():
            return np.array([rng.uniform(*WORKSPACE_X), rng.uniform(*WORKSPACE_Y)])

        if not try_put(primary, uniform):
            return False
        others = [i for i in range(len(models)) if i != primary]
        order = list(rng.permutation(others))
        occluders: list[int] = []
        if clutter in ("normal", "hard") and others:
            k = int(rng.integers(1, 3)) if clutter == "normal" else int(rng.integers(1, 4))
            # prefer tall objects as occluders, with some randomness
            heights = np.array([models[i].extents[2] for i in others])
            score = heights * rng.uniform(0.6, 1.4, size=len(others))
            occluders = [others[j] for j in np.argsort(-score)[:k]]
            order = occluders + [i for i in order if i not in occluders]
        t_xy = np.array(w.client.getBasePositionAndOrientation(bodies[primary])[0][:2])
        cam_xy = self.camera.cam_to_world[:2, 3]
        toward = (cam_xy - t_xy) / np.linalg.norm(cam_xy - t_xy)
        side = np.array([-toward[1], toward[0]])
        spread = {"normal": 0.9, "hard": 0.5}.get(clutter, 1.0)

        for i in order:
            if i in occluders:

                def in_front(i=i):
                    d = radius[primary] * 0.5 + radius[i] * 0.5 + rng.uniform(0.0, 0.06)
                    lat = rng.uniform(-1, 1) * spread * (radius[primary] + radius[i])
                    return t_xy + toward * d + side * lat

                ok = try_put(i, in_front, tries=30) or try_put(i, uniform)
            else:
                ok = try_put(i, uniform)
            if not ok:
                return False
        return True

    def _search_placement(
        self, bodies, models, primary, clutter, rng, tries: int = 6
    ) -> float | None:
        """Up to ``tries`` placements; keeps the one whose (unsettled) primary visible fraction is
        nearest the band centre and returns that fraction (None: nothing could be placed)."""
        lo, hi = CLUTTER_BANDS[clutter]
        centre = 0.5 * (lo + hi) if clutter != "easy" else 1.0
        best, best_poses = None, None
        for _ in range(tries):
            if not self._place(bodies, models, primary, clutter, rng):
                continue
            vis = self.meter.measure(self._meshes_world(bodies, models), [primary])[0]
            if best is None or abs(vis - centre) < abs(best - centre):
                best = vis
                best_poses = [self.world.client.getBasePositionAndOrientation(b) for b in bodies]
            if lo + 0.05 < vis <= hi - 0.05 or (clutter == "easy" and vis > 0.85):
                break
        if best_poses is not None:
            for b, (pos, quat) in zip(bodies, best_poses, strict=True):
                self.world.client.resetBasePositionAndOrientation(b, pos, quat)
        return best

    def _meshes_world(self, bodies: list[int], models: list[ObjectModel]):
        out = []
        for b, m in zip(bodies, models, strict=True):
            pose = self.world.object_pose(b)
            out.append((m.mesh.vertices @ pose[:3, :3].T + pose[:3, 3], m.mesh.faces))
        return out

    def _on_table(self, bodies: list[int]) -> bool:
        for b in bodies:
            pos = self.world.client.getBasePositionAndOrientation(b)[0]
            if not (
                WORKSPACE_X[0] - 0.08 <= pos[0] <= WORKSPACE_X[1] + 0.08
                and WORKSPACE_Y[0] - 0.08 <= pos[1] <= WORKSPACE_Y[1] + 0.08
                and -0.01 < pos[2] < 0.5
            ):
                return False
        return True

    # ---------------------------------------------------------------- build
    def build(self, spec: SceneSpec) -> Scene:
        """Build ``spec`` into the world (which is reset first) and return the settled scene.

        Raises:
            SceneError: no placement met the clutter band within ``max_attempts``.
            ValueError: unknown layout/clutter or a bad target index.
        """
        if spec.clutter not in CLUTTER_BANDS:
            raise ValueError(f"unknown clutter level {spec.clutter!r}")
        t0 = time.perf_counter()
        rng = np.random.default_rng(spec.seed)
        models, n_targets, primary = self._models(spec, rng)
        t_models = time.perf_counter()
        lo, hi = CLUTTER_BANDS[spec.clutter]
        w = self.world
        best = None
        settle = SettleResult(False, 0, 0.0, 0.0)
        attempts = 0
        t_add = 0.0
        for attempts in range(1, self.max_attempts + 1):
            if attempts > 1 and attempts % 10 == 1 and not spec.objects:
                models, n_targets, primary = self._models(spec, rng)  # redraw the objects
            ta = time.perf_counter()
            w.reset()  # bodies are rebuilt every attempt so the physics never sees history
            bodies = [w.add_object(m, [10.0 + i, 10.0, 1.0]) for i, m in enumerate(models)]
            t_add += time.perf_counter() - ta
            pre = self._search_placement(bodies, models, primary, spec.clutter, rng)
            if pre is None or not lo - 0.1 < pre <= hi + 0.1:
                continue
            settle = w.settle(self.settle_s, bodies=bodies)
            if not self._on_table(bodies):
                continue
            vis = self.meter.measure(self._meshes_world(bodies, models))
            best = (bodies, vis)
            if lo < vis[primary] <= hi:
                break
            best = None
        if best is None:
            raise SceneError(
                f"no {spec.clutter!r} placement (visible fraction in ({lo}, {hi}]) "
                f"for layout {spec.layout!r} seed {spec.seed} in {attempts} attempts"
            )
        bodies, vis = best
        objects = [
            SceneObject(
                i,
                b,
                m,
                m.category,
                m.label,
                m.color_name,
                w.object_pose(b),
                m.mass,
                m.friction,
                float(vis[i]),
                i < n_targets,
            )
            for i, (b, m) in enumerate(zip(bodies, models, strict=True))
        ]
        wall = time.perf_counter() - t0
        timings = {"models_s": t_models - t0, "add_objects_s": t_add, "total_s": wall}
        log.debug(
            "scene seed=%d layout=%s clutter=%s: %d attempts, %.3f s",
            spec.seed,
            spec.layout,
            spec.clutter,
            attempts,
            wall,
        )
        return Scene(spec, objects, primary, w.params.as_dict(), attempts, settle, wall, timings)


def render_scene(camera: Camera, world: World, scene: Scene, frame_index: int = 0):
    """Render a frame of ``scene`` with the noise setting of its spec; the noise draws follow from
    (spec.seed, frame_index), so frames are reproducible."""
    rng = np.random.default_rng([scene.spec.seed, 7919, frame_index])
    return camera.render(world, noise=scene.spec.depth_noise, rng=rng)
