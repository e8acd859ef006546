"""Thin gRPC layer of the executor: messages <-> the core's dataclasses, nothing else."""

from __future__ import annotations

import math
import time

import numpy as np

from scgrasp import convert
from scgrasp.api.v1 import executor_pb2 as pb
from scgrasp.api.v1 import executor_pb2_grpc, types_pb2
from scgrasp.errors import InvalidArgument
from scgrasp.objects import CATEGORIES, VARIANTS
from services.executor.core import (
    LAYOUTS,
    MAX_SEED,
    Executor,
    ObjectInfo,
    ObjectRequest,
    ResetSpec,
    SceneInfo,
)

SERVICE_NAME = pb.DESCRIPTOR.services_by_name["ExecutorService"].full_name

_CLUTTER_FROM_PB = {
    pb.CLUTTER_UNSPECIFIED: "normal",
    pb.CLUTTER_EASY: "easy",
    pb.CLUTTER_NORMAL: "normal",
    pb.CLUTTER_HARD: "hard",
}
_CLUTTER_TO_PB = {"easy": pb.CLUTTER_EASY, "normal": pb.CLUTTER_NORMAL, "hard": pb.CLUTTER_HARD}
_OUTCOME_TO_PB = {
    "no_plan": pb.OUTCOME_NO_PLAN,
    "collision": pb.OUTCOME_COLLISION,
    "grasp_failed": pb.OUTCOME_GRASP_FAILED,
    "success": pb.OUTCOME_SUCCESS,
    "skipped": pb.OUTCOME_SKIPPED,
}
MAX_CANDIDATES = 100


def _object_request(spec: pb.ObjectSpec, field: str) -> ObjectRequest:
    if spec.category not in CATEGORIES:
        raise InvalidArgument(
            f"{field}.category", f"unknown category {spec.category!r}; known: {list(CATEGORIES)}"
        )
    if spec.variant and spec.variant not in VARIANTS[spec.category]:
        raise InvalidArgument(
            f"{field}.variant",
            f"unknown {spec.category} variant {spec.variant!r}; "
            f"known: {list(VARIANTS[spec.category])}",
        )
    source = spec.WhichOneof("source")
    if source is None:
        return ObjectRequest(spec.category, seed=None, variant=spec.variant or None)
    if source == "procedural_seed":
        seed = spec.procedural_seed
        if seed > MAX_SEED:
            raise InvalidArgument(f"{field}.procedural_seed", f"must be <= {MAX_SEED}, got {seed}")
        return ObjectRequest(spec.category, seed=seed, variant=spec.variant or None)
    if source == "catalog_name":
        if not spec.catalog_name:
            raise InvalidArgument(f"{field}.catalog_name", "must not be empty")
        return ObjectRequest(spec.category, catalog_name=spec.catalog_name)
    inline = spec.inline
    mesh = convert.from_mesh(inline.mesh, f"{field}.inline.mesh")
    if len(inline.rgba) not in (0, 4) or not all(0.0 <= c <= 1.0 for c in inline.rgba):
        raise InvalidArgument(
            f"{field}.inline.rgba", f"must be empty or 4 values in [0, 1], got {list(inline.rgba)}"
        )
    rgba = tuple(inline.rgba) if len(inline.rgba) == 4 else (0.6, 0.6, 0.6, 1.0)
    limits = (("density", inline.density, 20_000.0), ("friction", inline.friction, 10.0))
    for name, value, hi in limits:
        if not (math.isfinite(value) and 0.0 <= value <= hi):  # 0 = the category's default
            raise InvalidArgument(f"{field}.inline.{name}", f"must be in [0, {hi:g}], got {value}")
    return ObjectRequest(
        spec.category,
        inline=dict(
            vertices=mesh.vertices,
            faces=mesh.faces,
            name=inline.name or "inline",
            label=inline.label or spec.category,
            color_name=inline.color_name or "grey",
            rgba=rgba,
            density=inline.density or None,
            friction=inline.friction or None,
        ),
    )


def reset_spec_from_pb(req: pb.ResetRequest, max_objects: int) -> ResetSpec:
    """Validate a ResetRequest into the core's ResetSpec (errors name the field)."""
    layout = req.layout or "random"
    if layout not in LAYOUTS:
        raise InvalidArgument("layout", f"unknown layout {req.layout!r}; known: {list(LAYOUTS)}")
    if req.seed > MAX_SEED:
        raise InvalidArgument("seed", f"must be <= {MAX_SEED}, got {req.seed}")
    if req.clutter not in _CLUTTER_FROM_PB:
        raise InvalidArgument("clutter", f"unknown clutter level {req.clutter}")
    if len(req.objects) > max_objects:
        raise InvalidArgument("objects", f"{len(req.objects)} objects, at most {max_objects}")
    if req.num_objects < 0 or req.num_objects > max_objects:
        raise InvalidArgument("num_objects", f"must be in 0..{max_objects}, got {req.num_objects}")
    objects = [_object_request(o, f"objects[{i}]") for i, o in enumerate(req.objects)]
    if objects and not (-1 <= req.target_index < len(objects)):
        raise InvalidArgument(
            "target_index", f"{req.target_index} is out of range of {len(objects)} objects"
        )
    if req.target_category and req.target_category not in CATEGORIES:
        raise InvalidArgument(
            "target_category",
            f"unknown category {req.target_category!r}; known: {list(CATEGORIES)}",
        )
    return ResetSpec(
        seed=int(req.seed),
        layout=layout,
        clutter=_CLUTTER_FROM_PB[req.clutter],
        objects=tuple(objects),
        target_index=req.target_index if objects else -1,
        target_category=req.target_category or None,
        depth_noise=req.depth_noise,
        num_objects=req.num_objects or None,
    )


def object_state_pb(o: ObjectInfo) -> pb.ObjectState:
    return pb.ObjectState(
        id=o.id,
        name=o.name,
        category=o.category,
        label=o.label,
        color_name=o.color_name,
        pose=convert.to_pose(o.pose),
        mass_kg=o.mass,
        friction=o.friction,
        visible_fraction=o.visible_fraction,
        is_target=o.is_target,
        segmentation_id=o.segmentation_id,
        removed=o.removed,
    )


def scene_pb(s: SceneInfo) -> pb.SceneDescription:
    return pb.SceneDescription(
        seed=s.seed,
        layout=s.layout,
        clutter=_CLUTTER_TO_PB[s.clutter],
        objects=[object_state_pb(o) for o in s.objects],
        target_id=s.target_id,
        physics={k: float(v) for k, v in s.physics.items()},
        settings={k: str(v) for k, v in s.settings.items()},
    )


def _timings(**seconds: float) -> types_pb2.Timings:
    return types_pb2.Timings(seconds=seconds)


class ExecutorServicer(executor_pb2_grpc.ExecutorServiceServicer):
    """Serves one Executor core; the core serialises access to its world."""

    def __init__(self, core: Executor):
        self._core = core

    def Reset(self, request, context):
        t0 = time.perf_counter()
        spec = reset_spec_from_pb(request, self._core.config.max_objects)
        scene = self._core.reset(spec)
        return pb.ResetResponse(
            scene=scene_pb(scene), timings=_timings(reset=time.perf_counter() - t0)
        )

    def Capture(self, request, context):
        t0 = time.perf_counter()
        noise = request.depth_noise if request.HasField("depth_noise") else None
        cap = self._core.capture(depth_noise=noise)
        resp = pb.CaptureResponse(
            frame=convert.to_frame(cap.frame), timings=_timings(capture=time.perf_counter() - t0)
        )
        if request.with_ground_truth:
            resp.instance_mask.CopyFrom(convert.to_tensor(cap.instance_mask.astype(np.int32)))
            resp.objects.extend(object_state_pb(o) for o in cap.objects)
        return resp

    def Execute(self, request, context):
        t0 = time.perf_counter()
        if not request.candidates:
            raise InvalidArgument("candidates", "empty: at least one grasp is needed")
        if len(request.candidates) > MAX_CANDIDATES:
            raise InvalidArgument("candidates", f"{len(request.candidates)} > {MAX_CANDIDATES}")
        grasps = convert.from_grasps(request.candidates, "candidates")
        for i, g in enumerate(grasps):
            if g.frame != "world":
                raise InvalidArgument(
                    f"candidates[{i}].pose.frame", f"must be 'world', got {g.frame!r}"
                )
            if g.gripper != "franka":  # the arm here carries the Panda hand
                raise InvalidArgument(
                    f"candidates[{i}].gripper",
                    f"the executor's arm carries the Franka Panda hand: 'franka' (or empty), "
                    f"not {g.gripper!r}",
                )
        if request.hold_s < 0 or request.hold_s > 60 or not np.isfinite(request.hold_s):
            raise InvalidArgument("hold_s", f"must be in [0, 60], got {request.hold_s}")
        result = self._core.execute(
            grasps,
            target_id=request.target_id or None,
            remove_on_success=not request.keep_object,
            hold_s=request.hold_s or None,
        )
        return pb.ExecuteResponse(
            attempts=[
                pb.Attempt(
                    index=a.index,
                    outcome=_OUTCOME_TO_PB[a.outcome],
                    detail=a.detail,
                    plan_s=a.plan_s,
                    execute_s=a.execute_s,
                    sim_s=a.sim_s,
                    lifted_m=a.lifted_m,
                    final_width=a.final_width,
                    held_object_id=a.held_object_id or "",
                )
                for a in result.attempts
            ],
            success=result.success,
            executed_index=result.executed_index,
            scene=scene_pb(result.scene),
            timings=_timings(execute=time.perf_counter() - t0),
        )

    def GetGroundTruth(self, request, context):
        gt = self._core.ground_truth()
        resp = pb.GroundTruthResponse(
            scene=scene_pb(gt.scene),
            camera=convert.to_camera(gt.camera),
            table=convert.to_plane(gt.table),
        )
        if request.with_meshes:
            for oid, mesh in gt.meshes.items():
                resp.meshes.append(
                    pb.ObjectMesh(id=oid, mesh=convert.to_mesh(mesh.vertices, mesh.faces))
                )
        return resp


__all__ = ["SERVICE_NAME", "ExecutorServicer", "reset_spec_from_pb", "scene_pb"]
