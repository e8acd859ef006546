"""Python client SDK for the public API: PlanGrasps and Pick with numpy in and dataclasses out.

from orchestrator.client import Client
with Client("localhost:50050") as c:
    plan = c.plan(frame, "red bowl")            # frame: scgrasp.types.RGBDFrame
    result = c.pick("red bowl", completion=True)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from orchestrator.clients import make_channel
from scgrasp import convert
from scgrasp.api.v1 import executor_pb2, orchestrator_pb2_grpc
from scgrasp.api.v1 import orchestrator_pb2 as pb
from scgrasp.types import Grasp, PointCloud, RGBDFrame, TriMesh

OUTCOMES = {v: k.removeprefix("OUTCOME_").lower() for k, v in executor_pb2.AttemptOutcome.items()}


@dataclass(frozen=True)
class Plan:
    """mask (H, W) bool; partial: the observed cloud (world); completed: the mesh (world) or None
    when completion was off; grasps ranked, in the order to try; timings in seconds."""

    mask: np.ndarray
    category: str
    category_confidence: float
    partial: PointCloud
    completed: TriMesh | None
    grasps: list[Grasp]
    in_cone: list[bool]
    timings: dict[str, float]


@dataclass(frozen=True)
class Attempt:
    index: int
    outcome: str  # no_plan | collision | grasp_failed | success | skipped
    detail: str
    held_object_id: str


@dataclass(frozen=True)
class PickResult:
    plan: Plan
    success: bool
    attempts: list[Attempt] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    # completion on and no grasp of the plan planned: grasps on the observed points, tried next
    fallback_grasps: list[Grasp] = field(default_factory=list)
    fallback_attempts: list[Attempt] = field(default_factory=list)
    # none of the plan's top K planned: the next ranked grasps of the same shape, tried next
    more_grasps: list[Grasp] = field(default_factory=list)
    more_attempts: list[Attempt] = field(default_factory=list)


def plan_from_pb(r: pb.PlanResponse) -> Plan:
    completed = None
    if r.completed.faces.data:
        completed = convert.from_mesh(r.completed, "completed")
    return Plan(
        mask=convert.decode_mask(r.mask, "mask"),
        category=r.category,
        category_confidence=r.category_confidence,
        partial=convert.from_cloud(r.partial, "partial", min_points=0, max_points=10**8),
        completed=completed,
        grasps=convert.from_grasps(r.grasps, "grasps"),
        in_cone=list(r.in_cone),
        timings=dict(r.timings.seconds),
    )


def _options(completion: bool, top_k: int, gripper: str, seed: int) -> pb.PlanOptions:
    return pb.PlanOptions(
        completion=pb.COMPLETION_ON if completion else pb.COMPLETION_OFF,
        top_k=top_k,
        gripper=gripper,
        seed=seed,
    )


class Client:
    """A connection to an orchestrator. Every call takes a deadline (``timeout_s``)."""

    def __init__(self, address: str):
        self.address = address
        self._channel = make_channel(address)
        self._stub = orchestrator_pb2_grpc.OrchestratorServiceStub(self._channel)

    def plan(
        self,
        frame: RGBDFrame,
        prompt: str,
        *,
        category: str = "",
        completion: bool = True,
        top_k: int = 5,
        gripper: str = "franka",
        seed: int = 0,
        timeout_s: float = 30.0,
        depth_dtype: str = "float32",
        image_format: str | None = None,
    ) -> Plan:
        """``depth_dtype`` "uint16" sends the depth as millimetres (half the bytes);
        ``image_format`` "png" (lossless) or "jpeg" compresses the rgb image so and the depth as
        a 16-bit PNG (a simulated 640 x 480 frame: 0.23 MB instead of 2.2)."""
        req = pb.PlanRequest(
            frame=convert.to_frame(frame, depth_dtype, image_format),
            prompt=prompt,
            category=category,
            options=_options(completion, top_k, gripper, seed),
        )
        return plan_from_pb(self._stub.PlanGrasps(req, timeout=timeout_s))

    def pick(
        self,
        prompt: str,
        *,
        category: str = "",
        completion: bool = True,
        top_k: int = 5,
        gripper: str = "franka",
        seed: int = 0,
        keep_object: bool = False,
        timeout_s: float = 120.0,
    ) -> PickResult:
        req = pb.PickRequest(
            prompt=prompt,
            category=category,
            keep_object=keep_object,
            options=_options(completion, top_k, gripper, seed),
        )
        r = self._stub.Pick(req, timeout=timeout_s)

        def attempts(xs) -> list[Attempt]:
            return [Attempt(a.index, OUTCOMES[a.outcome], a.detail, a.held_object_id) for a in xs]

        return PickResult(
            plan=plan_from_pb(r.plan),
            success=r.success,
            attempts=attempts(r.attempts),
            timings=dict(r.timings.seconds),
            fallback_grasps=convert.from_grasps(r.fallback_grasps, "fallback_grasps"),
            fallback_attempts=attempts(r.fallback_attempts),
            more_grasps=convert.from_grasps(r.more_grasps, "more_grasps"),
            more_attempts=attempts(r.more_attempts),
        )

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
