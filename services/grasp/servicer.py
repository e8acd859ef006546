"""Thin gRPC layer of the grasp service: messages <-> the core's dataclasses, nothing else."""

from __future__ import annotations

import time

from scgrasp import convert
from scgrasp.api.v1 import grasp_pb2 as pb
from scgrasp.api.v1 import grasp_pb2_grpc, types_pb2
from scgrasp.errors import InvalidArgument
from scgrasp.grippers import GRIPPERS
from scgrasp.server.interceptor import item_error
from services.grasp.core import GraspGenerator, GraspRequest

SERVICE_NAME = pb.DESCRIPTOR.services_by_name["GraspService"].full_name
#: Most items per request.
MAX_ITEMS = 16
#: Most object points per item (a 2048-point cloud is the usual size).
MAX_OBJECT_POINTS = 500_000
#: Most scene points per item (a whole 1280x720 depth frame is 921,600).
MAX_SCENE_POINTS = 1_000_000


def request_from_pb(item: pb.GenerateItem, field: str) -> GraspRequest:
    """Validate one GenerateItem into the core's GraspRequest (errors name the field)."""
    has_cloud = item.HasField("object") and not convert.is_empty(item.object.points)
    has_mesh = item.HasField("object_mesh") and not convert.is_empty(item.object_mesh.vertices)
    if not has_cloud and not has_mesh:
        raise InvalidArgument(f"{field}.object", "no object points and no object_mesh")
    cloud = mesh = scene = table = None
    if has_cloud:
        cloud = convert.from_cloud(
            item.object, f"{field}.object", min_points=1, max_points=MAX_OBJECT_POINTS
        )
        if cloud.frame != "world":
            raise InvalidArgument(f"{field}.object.frame", f"must be 'world', got {cloud.frame!r}")
    if has_mesh:
        mesh = convert.from_mesh(item.object_mesh, f"{field}.object_mesh")
    if item.HasField("scene") and not convert.is_empty(item.scene.points):
        scene = convert.from_cloud(
            item.scene, f"{field}.scene", min_points=0, max_points=MAX_SCENE_POINTS
        )
    observed = None
    if item.HasField("observed") and not convert.is_empty(item.observed.points):
        observed = convert.from_cloud(
            item.observed, f"{field}.observed", min_points=0, max_points=MAX_OBJECT_POINTS
        )
        if observed.frame != "world":
            raise InvalidArgument(
                f"{field}.observed.frame", f"must be 'world', got {observed.frame!r}"
            )
    if item.HasField("table"):
        table = convert.from_plane(item.table, f"{field}.table")
    if item.max_grasps < 0:
        raise InvalidArgument(f"{field}.max_grasps", f"must be >= 0, got {item.max_grasps}")
    return GraspRequest(
        cloud=cloud,
        mesh=mesh,
        scene=scene,
        observed=observed,
        table=table,
        gripper=item.gripper or "franka",
        max_grasps=item.max_grasps,
        seed=item.seed,
    )


def result_pb(grasps, timings: dict[str, float]) -> pb.GenerateResult:
    return pb.GenerateResult(
        grasps=[convert.to_grasp(g) for g in grasps],
        timings=types_pb2.Timings(seconds=timings),
    )


class GraspServicer(grasp_pb2_grpc.GraspServiceServicer):
    """Validates the whole request first (errors name the field), then generates per item."""

    def __init__(self, core: GraspGenerator):
        self.core = core

    def Generate(self, request: pb.GenerateRequest, context) -> pb.GenerateResponse:
        t0 = time.perf_counter()
        if not request.items:
            raise InvalidArgument("items", "at least one item is needed")
        if len(request.items) > MAX_ITEMS:
            raise InvalidArgument("items", f"{len(request.items)} items exceed {MAX_ITEMS}")
        work = []
        for i, item in enumerate(request.items):
            req = request_from_pb(item, f"items[{i}]")
            self.core.validate(req, f"items[{i}].")
            work.append(req)
        decode_s = (time.perf_counter() - t0) / len(work)
        resp = pb.GenerateResponse()
        for i, req in enumerate(work):
            if context is not None and not context.is_active():
                break  # the client went away: stop working
            try:
                out = self.core.generate(req)
            except Exception as e:  # this item only: the others keep their results
                resp.results.append(pb.GenerateResult(error=item_error(e, f"items[{i}]")))
                continue
            res = result_pb(out.grasps, out.timings)
            res.timings.seconds["decode_request"] = decode_s
            resp.results.append(res)
        return resp

    def ListGrippers(self, request, context) -> pb.ListGrippersResponse:
        return pb.ListGrippersResponse(
            grippers=[
                pb.GripperInfo(name=g.name, max_width=g.max_width, tcp_offset=g.tcp_offset)
                for g in GRIPPERS.values()
            ]
        )


__all__ = ["MAX_ITEMS", "SERVICE_NAME", "GraspServicer", "request_from_pb"]
