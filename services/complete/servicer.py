"""Thin gRPC layer of the complete service: messages <-> the core's dataclasses, nothing else.

The whole request is validated first (errors name the field, INVALID_ARGUMENT); an unknown
category is NOT_FOUND listing the known ones. All items of one call go through the category's
model together (one diffusion batch for all their hypotheses). Whether the diffusion stage or the
stage-1 fallback produced the results is sent as trailing metadata ``scgrasp-complete-mode``
(and listed per category by ListCategories).
"""

from __future__ import annotations

import logging
import time

import grpc
import numpy as np

from scgrasp import convert
from scgrasp.api.v1 import complete_pb2 as pb
from scgrasp.api.v1 import complete_pb2_grpc, types_pb2
from scgrasp.errors import InvalidArgument
from scgrasp.server.interceptor import item_error
from scgrasp.types import Plane, PointCloud
from services.complete.inference import CompletionResult, Observation
from services.complete.registry import ModelRegistry

log = logging.getLogger(__name__)

SERVICE_NAME = pb.DESCRIPTOR.services_by_name["CompleteService"].full_name
#: Most items per request.
MAX_ITEMS = 32
#: Fewest / most observed points per item.
MIN_POINTS = 32
MAX_POINTS = 200_000
#: Observed and rim points nearer the camera than this are refused: no depth camera sees them,
#: and a point at the camera has no ray direction (its free-space probes would be NaN, and a NaN
#: query crashes torch's grid_sample backward in the refinement: the whole process).
MIN_RANGE_M = 0.01
#: Final marching-cubes resolution bounds (0 = the server's default).
MIN_RESOLUTION, MAX_RESOLUTION = 17, 257
_INTERNAL = grpc.StatusCode.INTERNAL.value[0]


def _check_range(points: np.ndarray, camera_to_world: np.ndarray, field: str) -> None:
    near = np.linalg.norm(points - camera_to_world[:3, 3], axis=1) < MIN_RANGE_M
    if near.any():
        raise InvalidArgument(
            field,
            f"{int(near.sum())} points (the first: #{int(np.argmax(near))}) lie within "
            f"{MIN_RANGE_M} m of the camera's position",
        )


def observation_from_pb(item: pb.CompleteItem, field: str, max_hypotheses: int) -> Observation:
    """Validate one CompleteItem into an ``Observation`` (errors name the field)."""
    pts = item.partial.points
    if not item.HasField("partial") or convert.is_empty(pts):
        raise InvalidArgument(f"{field}.partial", "required: the object's observed points")
    if len(pts.shape) >= 1 and pts.shape[0] > MAX_POINTS:  # before decoding a huge payload
        raise InvalidArgument(
            f"{field}.partial.points", f"{pts.shape[0]} points exceed the limit of {MAX_POINTS}"
        )
    cloud = convert.from_cloud(
        item.partial, f"{field}.partial", min_points=MIN_POINTS, max_points=MAX_POINTS
    )
    if cloud.frame not in ("", "world"):
        raise InvalidArgument(f"{field}.partial.frame", f"must be 'world', got {cloud.frame!r}")
    if not item.HasField("camera"):
        raise InvalidArgument(f"{field}.camera", "required (the canonical frame and free space)")
    camera = convert.from_camera(item.camera, f"{field}.camera")
    _check_range(cloud.points, camera.camera_to_world, f"{field}.partial.points")
    table = convert.from_plane(item.table, f"{field}.table") if item.HasField("table") else Plane()
    h = item.num_hypotheses
    if not 0 <= h <= max_hypotheses:
        raise InvalidArgument(f"{field}.num_hypotheses", f"must be in [0, {max_hypotheses}]")
    depth = None
    if not convert.is_empty(item.depth):
        depth = convert.from_tensor(
            item.depth, f"{field}.depth", dtype=("float32", "float64"), ndim=2
        ).astype(np.float32)
        k = camera.intrinsics
        hp, wp = depth.shape
        if not (1 <= hp <= k.height and 1 <= wp <= k.width):
            raise InvalidArgument(
                f"{field}.depth",
                f"size {wp}x{hp} must be between 1x1 and the camera's {k.width}x{k.height}",
            )
        if np.isinf(depth).any() or (np.nan_to_num(depth) < 0).any():
            raise InvalidArgument(f"{field}.depth", "values must be >= 0 metres or NaN (unknown)")
    rim = None
    if item.HasField("rim") and not convert.is_empty(item.rim.points):
        if len(item.rim.points.shape) >= 1 and item.rim.points.shape[0] > MAX_POINTS:
            raise InvalidArgument(
                f"{field}.rim.points",
                f"{item.rim.points.shape[0]} points exceed the limit of {MAX_POINTS}",
            )
        r = convert.from_cloud(item.rim, f"{field}.rim", min_points=0, max_points=MAX_POINTS)
        if r.frame not in ("", "world"):
            raise InvalidArgument(f"{field}.rim.frame", f"must be 'world', got {r.frame!r}")
        _check_range(r.points, camera.camera_to_world, f"{field}.rim.points")
        rim = r.points
    return Observation(
        cloud.points,
        camera.camera_to_world,
        table,
        h,
        int(item.seed),
        depth=depth,
        intrinsics=camera.intrinsics,
        rim=rim,
    )


def result_pb(r: CompletionResult) -> pb.CompleteResult:
    """One core result as a CompleteResult message."""
    msg = pb.CompleteResult(
        object_to_world=convert.to_pose(r.object_to_world),
        timings=types_pb2.Timings(seconds=r.timings),
    )
    msg.hypotheses.extend(
        pb.Hypothesis(
            score=h.score,
            surface_error_m=h.surface_error_m,
            free_space_violation=h.free_space_violation,
            chosen=h.chosen,
            seen_empty_fraction=h.seen_empty_fraction,
            score_is_bound=h.score_is_bound,
        )
        for h in r.hypotheses
    )
    if r.error:
        msg.error.CopyFrom(types_pb2.ItemError(code=_INTERNAL, message=r.error))
        return msg
    msg.mesh.CopyFrom(convert.to_mesh(r.vertices, r.faces))
    msg.surface.CopyFrom(convert.to_cloud(PointCloud(r.surface_points, r.surface_normals)))
    return msg


class CompleteServicer(complete_pb2_grpc.CompleteServiceServicer):
    """Validates, looks the category's model up (lazily loaded), completes all items at once."""

    def __init__(self, registry: ModelRegistry):
        self.registry = registry

    def Complete(self, request: pb.CompleteRequest, context) -> pb.CompleteResponse:
        t0 = time.perf_counter()
        if not request.category:
            raise InvalidArgument("category", f"required; known: {self.registry.categories()}")
        if not request.items:
            raise InvalidArgument("items", "at least one item is needed")
        if len(request.items) > MAX_ITEMS:
            raise InvalidArgument("items", f"{len(request.items)} items exceed {MAX_ITEMS}")
        r = request.resolution
        if r and not MIN_RESOLUTION <= r <= MAX_RESOLUTION:
            raise InvalidArgument(
                "resolution", f"must be 0 or in [{MIN_RESOLUTION}, {MAX_RESOLUTION}], got {r}"
            )
        hmax = self.registry.config.max_hypotheses
        obs = [
            observation_from_pb(item, f"items[{i}]", hmax) for i, item in enumerate(request.items)
        ]
        completer = self.registry.get(request.category)  # NotFound lists the known ones
        t1 = time.perf_counter()
        try:
            results = completer.complete(obs, resolution=r)
        except Exception:  # one poisoned item must not fail the others: each on its own
            log.warning("a batch of %d %s items failed: item by item", len(obs), request.category)
            results = []
            for i, o in enumerate(obs):
                try:
                    results.append(completer.complete([o], resolution=r)[0])
                except Exception as e:
                    results.append(item_error(e, f"items[{i}]"))
        t2 = time.perf_counter()
        resp = pb.CompleteResponse()
        for res in results:
            if isinstance(res, types_pb2.ItemError):
                resp.results.append(pb.CompleteResult(error=res))
                continue
            msg = result_pb(res)
            msg.timings.seconds["decode_request"] = (t1 - t0) / len(obs)
            resp.results.append(msg)
        for msg in resp.results:
            msg.timings.seconds["encode_response"] = (time.perf_counter() - t2) / len(obs)
        if context is not None:
            context.set_trailing_metadata((("scgrasp-complete-mode", completer.mode),))
        return resp

    def ListCategories(self, request: pb.ListCategoriesRequest, context):
        resp = pb.ListCategoriesResponse()
        for info in self.registry.info():
            resp.categories.append(
                pb.CategoryInfo(
                    category=info.category,
                    checkpoint=str(info.path),
                    loaded=info.loaded,
                    metadata=info.metadata,
                )
            )
        return resp
