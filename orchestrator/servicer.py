"""Thin gRPC layer of the orchestrator: deadlines and cancellation in, pipeline results out."""

from __future__ import annotations

import time

from orchestrator.pipeline import Pipeline
from scgrasp.api.v1 import orchestrator_pb2 as pb
from scgrasp.api.v1 import orchestrator_pb2_grpc

SERVICE_NAME = pb.DESCRIPTOR.services_by_name["OrchestratorService"].full_name


class OrchestratorServicer(orchestrator_pb2_grpc.OrchestratorServiceServicer):
    def __init__(self, pipeline: Pipeline):
        self._pipeline = pipeline

    def _deadline(self, context) -> float:
        remaining = context.time_remaining()
        if remaining is None or remaining > 1e6:
            remaining = self._pipeline.config.default_deadline_s
        return time.monotonic() + remaining

    def PlanGrasps(self, request, context):
        return self._pipeline.plan(
            request, self._deadline(context), lambda: not context.is_active()
        )

    def Pick(self, request, context):
        return self._pipeline.pick(
            request, self._deadline(context), lambda: not context.is_active()
        )
