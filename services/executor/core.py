"""The executor core: one simulated world (PyBullet Franka Panda, table, objects, a static
D435i-like camera) behind a small, thread-safe API. No gRPC here: dataclasses in and out.

Every call is serialised by one lock (a PyBullet client is not thread-safe); the world is
deterministic by the scene seed: the same Reset, Capture and Execute give the same results.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field

import numpy as np
import trimesh

from scgrasp.errors import FailedPrecondition, InvalidArgument, NotFound, Unavailable
from scgrasp.geometry import transform_points
from scgrasp.objects import CATEGORIES, ObjectModel, open_catalog
from scgrasp.types import Camera as CameraInfo
from scgrasp.types import Grasp, Plane, RGBDFrame
from services.executor.camera import Camera
from services.executor.config import ExecutorConfig
from services.executor.grasping import GraspParams, Outcome, execute_grasp
from services.executor.robot import Panda
from services.executor.scene import ObjectRequest as SceneObjectRequest
from services.executor.scene import Scene, SceneBuilder, SceneError, SceneSpec, catalog_source
from services.executor.world import World

log = logging.getLogger(__name__)

LAYOUTS = ("random", "A", "B")
CLUTTER_LEVELS = ("easy", "normal", "hard")
MAX_SEED = 2**31 - 1
# Scenes whose clutter band cannot be met from a seed are redrawn from derived seeds.
SCENE_RETRIES = 4
_DEFAULT_DENSITY = {
    "apple": 800.0,
    "bottle": 400.0,
    "bowl": 600.0,
    "box": 300.0,
    "can": 500.0,
    "hammer": 1500.0,
}
_DEFAULT_FRICTION = {
    "apple": 0.5,
    "bottle": 0.5,
    "bowl": 0.6,
    "box": 0.6,
    "can": 0.5,
    "hammer": 0.6,
}


@dataclass(frozen=True)
class ObjectRequest:
    """One object of a Reset: a procedural family member (seed, variant), a mesh of the
    configured object folder (catalog_name), or a mesh sent inline (a dict of vertices (V, 3),
    faces (F, 3), name, label, color_name, rgba, density, friction)."""

    category: str
    seed: int | None = None
    variant: str | None = None
    catalog_name: str | None = None
    inline: dict | None = None


@dataclass(frozen=True)
class ResetSpec:
    seed: int
    layout: str = "random"
    clutter: str = "normal"
    objects: tuple[ObjectRequest, ...] = ()
    target_index: int = -1
    target_category: str | None = None
    depth_noise: bool = True
    num_objects: int | None = None


@dataclass(frozen=True)
class ObjectInfo:
    """An object as reported: pose (4, 4) world frame of its centre of mass."""

    id: str
    name: str
    category: str
    label: str
    color_name: str
    pose: np.ndarray
    mass: float
    friction: float
    visible_fraction: float
    is_target: bool
    segmentation_id: int
    removed: bool


@dataclass(frozen=True)
class SceneInfo:
    seed: int
    layout: str
    clutter: str
    objects: list[ObjectInfo]
    target_id: str
    physics: dict[str, float]
    settings: dict[str, str]


@dataclass(frozen=True)
class CaptureResult:
    """frame: the RGB-D frame; instance_mask (H, W) int32 segmentation ids (-1 background)."""

    frame: RGBDFrame
    instance_mask: np.ndarray
    objects: list[ObjectInfo]


@dataclass(frozen=True)
class AttemptInfo:
    index: int
    outcome: str  # no_plan | collision | grasp_failed | success | skipped
    detail: str
    plan_s: float
    execute_s: float
    sim_s: float
    lifted_m: float
    final_width: float
    held_object_id: str | None


@dataclass(frozen=True)
class ExecuteResult:
    attempts: list[AttemptInfo]
    success: bool
    executed_index: int
    scene: SceneInfo


@dataclass(frozen=True)
class GroundTruth:
    """meshes: object id -> watertight trimesh in the world frame at its current pose."""

    scene: SceneInfo
    meshes: dict[str, trimesh.Trimesh]
    camera: CameraInfo
    table: Plane


@dataclass
class _State:
    spec: ResetSpec
    scene: Scene
    removed: set[int] = field(default_factory=set)
    captures: int = 0
    executions: int = 0
    scene_seed: int = 0


_OUTCOMES = {
    Outcome.NO_PLAN: "no_plan",
    Outcome.COLLISION: "collision",
    Outcome.GRASP_FAILED: "grasp_failed",
    Outcome.SUCCESS: "success",
}


def _derive_seed(seed: int, k: int) -> int:
    return int(np.random.default_rng([seed, k]).integers(0, MAX_SEED))


class Executor:
    """The simulated world. ``warm_up()`` loads it (slow); every other call needs it loaded."""

    def __init__(
        self, config: ExecutorConfig | None = None, grasp_params: GraspParams | None = None
    ):
        self.config = config or ExecutorConfig()
        self.grasp_params = grasp_params or GraspParams(hold_time=self.config.hold_s)
        self._lock = threading.RLock()
        self._ready = False
        self._state: _State | None = None
        self._catalog = open_catalog(self.config.objects_dir, self.config.split)
        self.world: World | None = None
        self.camera: Camera | None = None
        self.panda: Panda | None = None
        self._builder: SceneBuilder | None = None

    # ------------------------------------------------------------------ lifecycle

    @property
    def ready(self) -> bool:
        return self._ready

    def warm_up(self) -> None:
        """Create the world, the robot and the camera (about a second)."""
        with self._lock:
            if self._ready:
                return
            self.world = World(cache_dir=self.config.collision_cache_dir)
            self.camera = Camera()
            self.panda = Panda(self.world.client)
            self.world.add_reset_hook(lambda _world: self.panda.reload())
            source = catalog_source(self._catalog)
            self._builder = SceneBuilder(self.world, self.camera, source=source)
            self._ready = True

    def close(self) -> None:
        with self._lock:
            if self.panda is not None:
                self.panda.close()
            if self.world is not None:
                self.world.close()
            self._ready = False

    def _require_ready(self) -> None:
        if not self._ready:
            raise Unavailable("executor: the world is still loading; retry shortly")

    def _require_scene(self) -> _State:
        self._require_ready()
        if self._state is None:
            raise FailedPrecondition("executor: no scene yet; call Reset first")
        return self._state

    # ------------------------------------------------------------------ objects

    def _model(self, req: ObjectRequest, field_name: str) -> SceneObjectRequest:
        if req.category not in CATEGORIES:
            raise InvalidArgument(f"{field_name}.category", f"unknown category {req.category!r}")
        if req.catalog_name is not None:
            try:
                return SceneObjectRequest(model=self._catalog.get(req.category, req.catalog_name))
            except (KeyError, ValueError) as e:
                raise NotFound(f"{field_name}.catalog_name: {e}") from e
        if req.inline is not None:
            return SceneObjectRequest(
                model=self._inline_model(req.category, req.inline, field_name)
            )
        return SceneObjectRequest(req.category, seed=req.seed, variant=req.variant)

    @staticmethod
    def _inline_model(category: str, d: dict, field_name: str) -> ObjectModel:
        mesh = trimesh.Trimesh(d["vertices"], d["faces"], process=True)
        if not mesh.is_watertight or mesh.volume <= 0:
            raise InvalidArgument(
                f"{field_name}.inline.mesh",
                "must be watertight with outward normals (positive volume)",
            )
        if mesh.extents.max() > 0.6 or mesh.extents.min() < 0.005:
            raise InvalidArgument(
                f"{field_name}.inline.mesh",
                f"size {mesh.extents.round(3).tolist()} m is not a tabletop object",
            )
        mesh.apply_translation(-mesh.center_mass)
        return ObjectModel(
            category=category,
            name=d["name"],
            label=d["label"],
            mesh=mesh,
            color_name=d["color_name"],
            rgba=tuple(float(c) for c in d["rgba"]),
            material="unknown",
            density=d["density"] or _DEFAULT_DENSITY[category],
            friction=d["friction"] or _DEFAULT_FRICTION[category],
            source="inline",
        )

    # ------------------------------------------------------------------ reset

    def reset(self, spec: ResetSpec) -> SceneInfo:
        """Build and settle a new scene; replaces the current one. When none can be built
        (FailedPrecondition), no scene is loaded afterwards: each attempt rebuilt the world."""
        if spec.layout not in LAYOUTS:
            raise InvalidArgument("layout", f"unknown layout {spec.layout!r}; known: {LAYOUTS}")
        if spec.clutter not in CLUTTER_LEVELS:
            raise InvalidArgument("clutter", f"unknown clutter {spec.clutter!r}")
        objects = tuple(self._model(o, f"objects[{i}]") for i, o in enumerate(spec.objects))
        if spec.layout == "random" and not objects:
            objects = self._random_objects(spec)
        target = None
        if objects and spec.target_index >= 0:
            target = spec.target_index
        with self._lock:
            self._require_ready()
            scene = None
            errors = []
            for k in range(SCENE_RETRIES):
                seed = spec.seed if k == 0 else _derive_seed(spec.seed, k)
                scene_spec = SceneSpec(
                    seed=seed,
                    layout=spec.layout,
                    clutter=spec.clutter,
                    objects=objects,
                    target=target,
                    depth_noise=spec.depth_noise,
                )
                try:
                    scene = self._builder.build(scene_spec)
                    break
                except SceneError as e:
                    errors.append(str(e))
                except Exception:
                    self._state = None  # the world was reset for the attempt: no scene now
                    raise
            if scene is None:
                # every attempt rebuilt the world: the previous scene is gone, not kept
                self._state = None
                raise FailedPrecondition(
                    f"clutter: cannot build a {spec.clutter} scene from "
                    f"these objects ({errors[-1]}); no scene is loaded now: Reset again"
                )
            self.panda.reset(self.panda.home_q, self.panda.params.finger_max)
            self._state = _State(spec, scene, scene_seed=seed)
            return self._scene_info()

    def _random_objects(self, spec: ResetSpec) -> tuple[SceneObjectRequest, ...]:
        """Target first (the requested category, or drawn), then distractors."""
        rng = np.random.default_rng([spec.seed, 17])
        target = spec.target_category or str(rng.choice(CATEGORIES))
        n = spec.num_objects or int(rng.integers(4, 7))
        n = max(n, {"easy": 1, "normal": 3, "hard": 4}[spec.clutter])
        others = [str(c) for c in rng.choice(CATEGORIES, size=n - 1)]
        return tuple(SceneObjectRequest(c) for c in [target, *others])

    # ------------------------------------------------------------------ reporting

    def _object_infos(self) -> list[ObjectInfo]:
        st = self._state
        out = []
        for o in st.scene.objects:
            removed = o.body in st.removed
            pose = o.pose if removed else self.world.object_pose(o.body)
            out.append(
                ObjectInfo(
                    id=f"obj{o.id}",
                    name=o.model.name,
                    category=o.category,
                    label=o.label,
                    color_name=o.color_name,
                    pose=pose,
                    mass=o.mass,
                    friction=o.friction,
                    visible_fraction=o.visible_fraction,
                    is_target=o.id == st.scene.target_id,
                    segmentation_id=o.body,
                    removed=removed,
                )
            )
        return out

    def _scene_info(self) -> SceneInfo:
        st = self._state
        physics = {
            k: float(v)
            for k, v in st.scene.physics.items()
            if isinstance(v, (int, float)) and not isinstance(v, bool)
        }
        physics.update(
            {
                f"robot.{k}": float(v)
                for k, v in self.panda.params.as_dict().items()
                if isinstance(v, (int, float)) and not isinstance(v, bool)
            }
        )
        physics.update(
            {
                f"grasp.{k}": float(v)
                for k, v in self.grasp_params.as_dict().items()
                if isinstance(v, (int, float)) and not isinstance(v, bool)
            }
        )
        settings = {
            "scene_seed": str(st.scene_seed),
            "renderer": "pybullet ER_TINY_RENDERER",
            "depth_noise": str(st.spec.depth_noise),
            "noise_model": repr(self.camera.noise_model),
            "objects": str(self.config.objects_dir or "procedural"),
            "split": self.config.split,
            "attempts": str(st.scene.attempts),
        }
        return SceneInfo(
            st.spec.seed,
            st.spec.layout,
            st.spec.clutter,
            self._object_infos(),
            f"obj{st.scene.target_id}",
            physics,
            settings,
        )

    def scene(self) -> SceneInfo:
        with self._lock:
            self._require_scene()
            return self._scene_info()

    # ------------------------------------------------------------------ capture

    def camera_info(self) -> CameraInfo:
        return CameraInfo(
            self.camera.intrinsics,
            self.camera.cam_to_world.copy(),
            "d435i",
        )

    def capture(self, depth_noise: bool | None = None) -> CaptureResult:
        with self._lock:
            st = self._require_scene()
            noise = st.spec.depth_noise if depth_noise is None else depth_noise
            rng = np.random.default_rng([st.scene_seed, 1000 + st.captures])
            st.captures += 1
            f = self.camera.render(self.world, noise=noise, rng=rng)
            seg = f.seg.copy()
            objs = {o.body for o in st.scene.objects} - st.removed
            seg[~np.isin(seg, list(objs))] = -1
            frame = RGBDFrame(
                f.rgb,
                f.depth.astype(np.float32),
                self.camera_info(),
                stamp_s=self.world.sim_time,
                frame_id=f"scene{st.spec.seed}-capture{st.captures - 1}",
            )
            return CaptureResult(frame, seg.astype(np.int32), self._object_infos())

    # ------------------------------------------------------------------ execute

    def _body_of(self, object_id: str) -> int:
        st = self._state
        for o in st.scene.objects:
            if f"obj{o.id}" == object_id:
                if o.body in st.removed:
                    raise FailedPrecondition(f"target_id: {object_id} was already removed")
                return o.body
        raise NotFound(
            f"target_id: no object {object_id!r}; known: {[f'obj{o.id}' for o in st.scene.objects]}"
        )

    def _object_at(self, pose: np.ndarray) -> int | None:
        """Body of the live object nearest the TCP of a (4, 4) grasp pose (within 5 cm)."""
        st = self._state
        tcp = pose[:3, 3][None]
        best, best_d = None, 0.05
        for o in st.scene.objects:
            if o.body in st.removed:
                continue
            local = transform_points(np.linalg.inv(self.world.object_pose(o.body)), tcp)
            d = float(abs(trimesh.proximity.signed_distance(o.model.mesh, local)[0]))
            if d < best_d:
                best, best_d = o.body, d
        return best

    def _id_of(self, body: int) -> str:
        return next(f"obj{o.id}" for o in self._state.scene.objects if o.body == body)

    def execute(
        self,
        candidates: list[Grasp],
        target_id: str | None = None,
        remove_on_success: bool = False,
        hold_s: float | None = None,
    ) -> ExecuteResult:
        """Try candidates in order until one plans; execute it; report every attempt.

        The grasped object is ``target_id`` when given, else, per candidate, the object nearest
        its TCP (a real arm does not know what it grasps either): only the fingers may touch it.
        """
        max_width = self.panda.gripper.max_width if self.panda else float("inf")
        for i, g in enumerate(candidates):
            if g.width > max_width + 1e-6:
                raise InvalidArgument(
                    f"candidates[{i}].width",
                    f"{g.width:.4f} m exceeds the gripper's {max_width} m",
                )
        with self._lock:
            st = self._require_scene()
            fixed = self._body_of(target_id) if target_id else None
            params = self.grasp_params
            if hold_s is not None:
                params = GraspParams(**{**params.as_dict(), "hold_time": hold_s})
            rng = np.random.default_rng([st.scene_seed, 2000 + st.executions])
            st.executions += 1
            attempts: list[AttemptInfo] = []
            executed = None
            target = None
            for i, g in enumerate(candidates):
                target = fixed if fixed is not None else self._object_at(g.pose)
                live = [o.body for o in st.scene.objects if o.body not in st.removed]
                if target is None:
                    attempts.append(
                        AttemptInfo(
                            i,
                            "no_plan",
                            "no object between the fingers at the grasp pose",
                            0,
                            0,
                            0,
                            0,
                            0,
                            None,
                        )
                    )
                    continue
                r = execute_grasp(
                    self.world.client,
                    self.panda,
                    g.pose,
                    g.width,
                    target,
                    [self.world.table_id, *(b for b in live if b != target)],
                    rng,
                    params,
                    step_fn=lambda: self.world.step(),
                )
                ok = r.outcome is Outcome.SUCCESS
                attempts.append(
                    AttemptInfo(
                        index=i,
                        outcome=_OUTCOMES[r.outcome],
                        detail=r.reason,
                        plan_s=r.plan_time_s,
                        execute_s=r.wall_time_s,
                        sim_s=r.exec_time_s,
                        lifted_m=r.lifted_height,
                        final_width=r.finger_gap,
                        held_object_id=self._id_of(target) if ok else None,
                    )
                )
                if r.outcome is not Outcome.NO_PLAN:
                    executed = r
                    break
            success = executed is not None and executed.outcome is Outcome.SUCCESS
            executed_index = len(attempts) - 1 if executed is not None else -1
            reason = "an earlier candidate was executed" if executed else "not reached"
            for j in range(len(attempts), len(candidates)):
                attempts.append(AttemptInfo(j, "skipped", reason, 0, 0, 0, 0, 0, None))
            if executed is not None:
                self._after_attempt(target, success and remove_on_success)
            return ExecuteResult(attempts, success, executed_index, self._scene_info())

    def _after_attempt(self, target: int, remove: bool) -> None:
        """Take the picked object away (clutter removal) or let go of it; send the arm home."""
        st = self._state
        if remove:
            self.world.remove_object(target)
            st.removed.add(target)
        self.panda.reset(self.panda.home_q, self.panda.params.finger_max)
        self.world.settle(1.0)

    # ------------------------------------------------------------------ ground truth

    def ground_truth(self) -> GroundTruth:
        with self._lock:
            st = self._require_scene()
            meshes = {}
            for o in st.scene.objects:
                if o.body in st.removed:
                    continue
                m = o.model.mesh.copy()
                m.apply_transform(self.world.object_pose(o.body))
                meshes[f"obj{o.id}"] = m
            return GroundTruth(self._scene_info(), meshes, self.camera_info(), Plane())
