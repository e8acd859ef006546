"""Thin gRPC layer of the segment service: messages <-> the core's dataclasses, nothing else."""

from __future__ import annotations

import time

import grpc

from scgrasp import convert
from scgrasp.api.v1 import segment_pb2 as pb
from scgrasp.api.v1 import segment_pb2_grpc, types_pb2
from scgrasp.errors import InvalidArgument
from scgrasp.server.interceptor import item_error
from scgrasp.types import PointCloud
from services.segment.core import (
    MAX_INSTANCES,
    FrameOutcome,
    Instance,
    Segmenter,
    validate_prompts,
)

SERVICE_NAME = pb.DESCRIPTOR.services_by_name["SegmentService"].full_name
#: Most frames per request.
MAX_ITEMS = 16
_NOT_FOUND = grpc.StatusCode.NOT_FOUND.value[0]


def instance_pb(inst: Instance, with_cloud: bool) -> pb.Instance:
    x0, y0, x1, y1 = inst.box
    msg = pb.Instance(
        mask=convert.encode_mask(inst.mask),
        box=types_pb2.Box2D(x0=x0, y0=y0, x1=x1, y1=y1),
        score=inst.score,
        matched_phrase=inst.matched_phrase,
        category=inst.category,
        category_confidence=inst.category_confidence,
        category_scores=inst.category_scores,
        shape_category_scores=inst.shape_category_scores,
    )
    if with_cloud:
        msg.cloud.CopyFrom(convert.to_cloud(PointCloud(inst.points, None, inst.colors, "world")))
        msg.rim.CopyFrom(convert.to_cloud(PointCloud(inst.rim, None, None, "world")))
    return msg


def result_pb(out: FrameOutcome, with_cloud: bool) -> pb.SegmentResult:
    res = pb.SegmentResult(timings=types_pb2.Timings(seconds=out.timings))
    for p in out.prompts:
        pr = pb.PromptResult(prompt=p.prompt)
        pr.instances.extend(instance_pb(i, with_cloud) for i in p.instances)
        if p.error:
            pr.error.CopyFrom(types_pb2.ItemError(code=_NOT_FOUND, message=p.error))
        res.prompts.append(pr)
    return res


class SegmentServicer(segment_pb2_grpc.SegmentServiceServicer):
    """Validates the whole request first (errors name the field), then segments each item."""

    def __init__(self, core: Segmenter):
        self.core = core

    def Segment(self, request: pb.SegmentRequest, context) -> pb.SegmentResponse:
        t0 = time.perf_counter()
        if not request.items:
            raise InvalidArgument("items", "at least one item is needed")
        if len(request.items) > MAX_ITEMS:
            raise InvalidArgument("items", f"{len(request.items)} items exceed {MAX_ITEMS}")
        k = request.max_instances or 1
        if not 1 <= k <= MAX_INSTANCES:
            raise InvalidArgument("max_instances", f"must be in [0, {MAX_INSTANCES}], got {k}")
        work = []
        for i, item in enumerate(request.items):
            frame = convert.from_frame(item.frame, f"items[{i}].frame")
            prompts = validate_prompts(list(item.prompts), f"items[{i}].prompts")
            work.append((frame, prompts))
        decode_s = time.perf_counter() - t0
        resp = pb.SegmentResponse()
        for i, (frame, prompts) in enumerate(work):
            if context is not None and not context.is_active():
                break  # the client went away: stop working
            try:
                out = self.core.segment(frame, prompts, k, request.with_point_cloud)
            except Exception as e:  # this item only: the others keep their results
                resp.results.append(pb.SegmentResult(error=item_error(e, f"items[{i}]")))
                continue
            res = result_pb(out, request.with_point_cloud)
            res.timings.seconds["decode_request"] = decode_s / len(work)
            resp.results.append(res)
        return resp
