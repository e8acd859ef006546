"""The paper's pipeline over the services: segment -> complete (per category) -> grasp -> rank
(-> execute, for Pick). Each arrow goes through a Batcher, so concurrent requests share
downstream calls; each downstream call carries the time its most patient item has left, minus a
margin. The pipeline forwards API messages; numpy appears only where it computes (the scene
cloud for collision checks, the ranking)."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import grpc
import numpy as np
from prometheus_client import CollectorRegistry

from orchestrator.batching import Batcher, BatchSettings
from orchestrator.clients import make_channel
from orchestrator.config import OrchestratorConfig, StageBatching
from orchestrator.metrics import PipelineMetrics
from scgrasp import convert
from scgrasp.api.v1 import (
    complete_pb2,
    complete_pb2_grpc,
    executor_pb2,
    executor_pb2_grpc,
    grasp_pb2,
    grasp_pb2_grpc,
    orchestrator_pb2,
    segment_pb2,
    segment_pb2_grpc,
    types_pb2,
)
from scgrasp.errors import (
    DeadlineExceeded,
    FailedPrecondition,
    InvalidArgument,
    NotFound,
    ScgraspError,
    Unavailable,
)
from scgrasp.geometry import backproject_pixels, pixel_heights, pool_depth
from scgrasp.grippers import GRIPPERS
from scgrasp.objects import CATEGORIES
from scgrasp.ranking import in_cone, rank_grasps
from scgrasp.types import Plane, PointCloud, RGBDFrame

log = logging.getLogger(__name__)


class DownstreamError(ScgraspError):
    """A downstream service answered with an error; its code passes through."""

    def __init__(self, code: grpc.StatusCode, message: str):
        super().__init__(message)
        self.code = code


def _downstream(service: str, address: str, e: grpc.RpcError) -> ScgraspError:
    code = e.code()
    text = f"{service} service at {address}: {code.name}: {e.details()}"
    if code == grpc.StatusCode.UNAVAILABLE:
        return Unavailable(text)
    if code == grpc.StatusCode.DEADLINE_EXCEEDED:
        return DeadlineExceeded(text)
    return DownstreamError(code, text)


def _item_error(service: str, err: types_pb2.ItemError) -> ScgraspError | None:
    if err.code == 0:
        return None
    code = grpc.StatusCode.UNKNOWN
    for c in grpc.StatusCode:
        if c.value[0] == err.code:
            code = c
    return DownstreamError(code, f"{service}: {err.message}")


@dataclass(frozen=True)
class _Work:
    """One queued item: the message for the downstream service and its absolute deadline."""

    message: object
    deadline: float


def _settings(s: StageBatching) -> BatchSettings:
    return BatchSettings(s.max_batch_size, s.max_delay_ms / 1000.0, s.max_queue, s.workers)


#: A category no one has heard of asks the completion services again (ListCategories) at most
#: this often, so a seventh category trained while the stack runs is found without a restart,
#: and a stream of unknown names costs no more than one small call per interval.
CATEGORY_REFRESH_S = 10.0
#: Time given to each completion service's ListCategories.
CATEGORY_LIST_TIMEOUT_S = 1.0
#: The scene cloud for the grasp service's collision checks: the points more than this far
#: above the table (the table itself is the grasp service's own plane).
SCENE_ABOVE_TABLE_M = 0.005


class Pipeline:
    """Plans and picks. Thread-safe: every gRPC handler thread calls plan()/pick()."""

    def __init__(self, config: OrchestratorConfig, registry: CollectorRegistry | None = None):
        self.config = config
        self.metrics = PipelineMetrics(registry or CollectorRegistry())
        self._channels: dict[str, grpc.Channel] = {}
        self._lock = threading.Lock()
        self._complete_queues: dict[str, Batcher] = {}
        # the paper's six, those configured by name, and (once asked) those the completion
        # services list: a bounded set, so clients cannot grow queues and metric labels at will
        self._categories = set(CATEGORIES) | {c for c in config.complete if c != "*"}
        self._categories_checked = -math.inf
        self.segment_queue = Batcher(
            "segment",
            self._segment_batch,
            _settings(config.stage("segment")),
            self.metrics.observer("segment", ""),
        )
        self.grasp_queue = Batcher(
            "grasp",
            self._grasp_batch,
            _settings(config.stage("grasp")),
            self.metrics.observer("grasp", ""),
        )
        self.table = Plane(np.array([0.0, 0.0, 1.0]), 0.0)

    def close(self) -> None:
        self.segment_queue.close()
        self.grasp_queue.close()
        for q in self._complete_queues.values():
            q.close()
        for ch in self._channels.values():
            ch.close()

    # ---------------------------------------------------------------- downstream

    def _channel(self, address: str) -> grpc.Channel:
        with self._lock:
            if address not in self._channels:
                self._channels[address] = make_channel(address)
            return self._channels[address]

    def _timeout(self, items: list[_Work]) -> float:
        remaining = max(w.deadline for w in items) - time.monotonic()
        timeout = remaining - self.config.deadline_margin_s
        if timeout <= 0:
            raise DeadlineExceeded("no time left for the downstream call")
        return timeout

    def _segment_batch(self, items: list[_Work]) -> list:
        address = self.config.segment
        stub = segment_pb2_grpc.SegmentServiceStub(self._channel(address))
        req = segment_pb2.SegmentRequest(
            items=[w.message for w in items], max_instances=1, with_point_cloud=True
        )
        try:
            resp = stub.Segment(req, timeout=self._timeout(items))
        except grpc.RpcError as e:
            raise _downstream("segment", address, e) from e
        out = []
        for r in resp.results:
            err = _item_error("segment", r.error)
            if err is None and r.prompts:
                err = _item_error("segment", r.prompts[0].error)
                if err is None and not r.prompts[0].instances:
                    err = NotFound(f"segment: nothing matches {r.prompts[0].prompt!r}")
            out.append(err if err is not None else r.prompts[0].instances[0])
        return out

    def _complete_queue(self, category: str) -> Batcher:
        with self._lock:
            q = self._complete_queues.get(category)
            if q is None:
                address = self.config.complete_address(category)
                if address is None:
                    raise NotFound(
                        f"category: no completion service for {category!r}; "
                        f"configured: {sorted(self.config.complete)}"
                    )

                def run(items, category=category, address=address):
                    return self._complete_batch(category, address, items)

                q = Batcher(
                    f"complete/{category}",
                    run,
                    _settings(self.config.stage("complete")),
                    self.metrics.observer("complete", category),
                )
                self._complete_queues[category] = q
            return q

    def check_category(self, category: str) -> None:
        """NOT_FOUND naming ``category`` unless a completion service serves it. Names beyond the
        paper's six and the configured ones are looked up in the services' ListCategories (at
        most every ``CATEGORY_REFRESH_S``); a service that does not answer is skipped."""
        if category in self._categories:
            return
        now = time.monotonic()
        with self._lock:
            stale = now - self._categories_checked >= CATEGORY_REFRESH_S
            if stale:
                self._categories_checked = now
        if stale:
            found: set[str] = set()
            for address in sorted(set(self.config.complete.values())):
                stub = complete_pb2_grpc.CompleteServiceStub(self._channel(address))
                try:
                    listed = stub.ListCategories(
                        complete_pb2.ListCategoriesRequest(), timeout=CATEGORY_LIST_TIMEOUT_S
                    )
                except grpc.RpcError as e:
                    log.warning("ListCategories at %s: %s", address, e.code().name)
                    continue
                found.update(c.category for c in listed.categories)
            with self._lock:
                self._categories = self._categories | found  # a new set: readers take no lock
        if category not in self._categories:
            raise NotFound(
                f"category: unknown category {category!r}; known: {sorted(self._categories)}"
            )

    def _complete_batch(self, category: str, address: str, items: list[_Work]) -> list:
        stub = complete_pb2_grpc.CompleteServiceStub(self._channel(address))
        req = complete_pb2.CompleteRequest(category=category, items=[w.message for w in items])
        try:
            resp = stub.Complete(req, timeout=self._timeout(items))
        except grpc.RpcError as e:
            raise _downstream(f"complete[{category}]", address, e) from e
        return [_item_error("complete", r.error) or r for r in resp.results]

    def _grasp_batch(self, items: list[_Work]) -> list:
        address = self.config.grasp
        stub = grasp_pb2_grpc.GraspServiceStub(self._channel(address))
        req = grasp_pb2.GenerateRequest(items=[w.message for w in items])
        try:
            resp = stub.Generate(req, timeout=self._timeout(items))
        except grpc.RpcError as e:
            raise _downstream("grasp", address, e) from e
        return [_item_error("grasp", r.error) or r for r in resp.results]

    def executor(self) -> executor_pb2_grpc.ExecutorServiceStub:
        if not self.config.executor:
            raise FailedPrecondition("Pick needs an executor; none is configured")
        return executor_pb2_grpc.ExecutorServiceStub(self._channel(self.config.executor))

    # ---------------------------------------------------------------- plan

    def _scene_cloud(self, f: RGBDFrame, mask: np.ndarray) -> types_pb2.PointCloud:
        """Everything above the table but the target, for the grasp service's collision checks."""
        k, c2w = f.camera.intrinsics, f.camera.camera_to_world
        height = pixel_heights(f.depth, k, c2w, self.table.normal, self.table.offset)
        v, u = np.nonzero(~mask & (height > SCENE_ABOVE_TABLE_M))  # NaN (no depth): False
        n = self.config.scene_points
        if len(v) > n:
            keep = np.random.default_rng(0).choice(len(v), n, replace=False)
            v, u = v[keep], u[keep]
        # only the points sent are back-projected (the whole frame cost ~35 ms of GIL)
        pts = backproject_pixels(f.depth, k, c2w, v, u)
        return convert.to_cloud(PointCloud(pts.astype(np.float32)))

    def plan(
        self,
        request: orchestrator_pb2.PlanRequest,
        deadline: float,
        is_cancelled: Callable[[], bool] | None = None,
    ) -> orchestrator_pb2.PlanResponse:
        """Segment, complete (unless off), generate and rank grasps. ``deadline``: monotonic s."""
        return self._plan(request, deadline, is_cancelled)[0]

    def _plan(
        self,
        request: orchestrator_pb2.PlanRequest,
        deadline: float,
        is_cancelled: Callable[[], bool] | None,
        more: int = 0,
    ) -> tuple[orchestrator_pb2.PlanResponse, RGBDFrame, np.ndarray, list[types_pb2.Grasp]]:
        """``plan``, the decoded frame and target mask it worked on, and the ``more`` grasps
        ranked after the plan's top K."""
        t0 = time.monotonic()
        timings: dict[str, float] = {}
        opts = request.options
        self.segment_queue.check_room()  # overloaded: refuse before any work
        self.check_options(opts)
        if not request.prompt.strip():
            raise InvalidArgument("prompt", "must not be empty")
        if request.category:
            self.check_category(request.category)
        frame = convert.from_frame(request.frame, "frame")  # validate before queueing
        completion = opts.completion != orchestrator_pb2.COMPLETION_OFF

        t = time.monotonic()
        item = segment_pb2.SegmentItem(frame=request.frame, prompts=[request.prompt])
        inst = self.segment_queue(_Work(item, deadline), deadline, is_cancelled)
        timings["segment"] = time.monotonic() - t
        category = request.category or inst.category
        mask = convert.decode_mask(inst.mask, "segment.mask")
        resp = orchestrator_pb2.PlanResponse(
            mask=inst.mask,
            category=category,
            category_confidence=inst.category_confidence,
            partial=inst.cloud,
        )
        table = convert.to_plane(self.table)
        surface = inst.cloud
        if completion:
            t = time.monotonic()
            citem = complete_pb2.CompleteItem(
                partial=inst.cloud,
                rim=inst.rim,
                camera=request.frame.camera,
                table=table,
                num_hypotheses=opts.num_hypotheses,
                seed=opts.seed,
            )
            if self.config.free_space_pool:
                citem.depth.CopyFrom(
                    convert.to_tensor(pool_depth(frame.depth, self.config.free_space_pool))
                )
            done = self._complete_queue(category)(_Work(citem, deadline), deadline, is_cancelled)
            timings["complete"] = time.monotonic() - t
            resp.completed.CopyFrom(done.mesh)
            surface = done.surface
        observed = inst.cloud if completion and self.config.grasp_observed else None
        grasps, inside, after = self._ranked_grasps(
            frame, mask, surface, table, opts, deadline, is_cancelled, timings, more, observed
        )
        resp.grasps.extend(grasps)
        resp.in_cone.extend(inside)
        timings["total"] = time.monotonic() - t0
        resp.timings.seconds.update(timings)
        self.metrics.pipeline.labels("PlanGrasps", "on" if completion else "off").observe(
            timings["total"]
        )
        return resp, frame, mask, after

    def _ranked_grasps(
        self,
        frame: RGBDFrame,
        mask: np.ndarray,
        surface: types_pb2.PointCloud,
        table: types_pb2.Plane,
        opts: orchestrator_pb2.PlanOptions,
        deadline: float,
        is_cancelled: Callable[[], bool] | None,
        timings: dict[str, float],
        more: int = 0,
        observed: types_pb2.PointCloud | None = None,
    ) -> tuple[list[types_pb2.Grasp], list[bool], list[types_pb2.Grasp]]:
        """Grasps on ``surface`` (the scene outside ``mask`` as obstacles; ``observed``: the
        target's own observed points, no finger may land on them), ranked: the top K, those in
        the cone around vertical first (``opts`` or the config); which are in the cone; and the
        ``more`` grasps ranked after them."""
        k = opts.top_k or self.config.top_k
        cone = opts.cone_deg or self.config.cone_deg
        t = time.monotonic()
        gitem = grasp_pb2.GenerateItem(
            object=surface,
            scene=self._scene_cloud(frame, mask),
            table=table,
            gripper=opts.gripper or "franka",
            max_grasps=self.config.num_grasps,
            seed=opts.seed,
        )
        if observed is not None:
            gitem.observed.CopyFrom(observed)
        timings["scene_cloud"] = time.monotonic() - t
        t = time.monotonic()
        generated = self.grasp_queue(_Work(gitem, deadline), deadline, is_cancelled)
        timings["grasp"] = time.monotonic() - t
        t = time.monotonic()
        grasps = convert.from_grasps(generated.grasps, "grasp.grasps")
        ranked = rank_grasps(grasps, k + more, cone)
        top, after = ranked[:k], ranked[k:]
        inside = in_cone(np.array([g.approach for g in top]).reshape(-1, 3), cone)
        timings["rank"] = time.monotonic() - t
        return (
            [convert.to_grasp(g) for g in top],
            [bool(x) for x in inside],
            [convert.to_grasp(g) for g in after],
        )

    # ---------------------------------------------------------------- pick

    def _execute(
        self,
        stub: executor_pb2_grpc.ExecutorServiceStub,
        grasps,
        request: orchestrator_pb2.PickRequest,
        deadline: float,
    ) -> executor_pb2.ExecuteResponse:
        try:
            return stub.Execute(
                executor_pb2.ExecuteRequest(candidates=grasps, keep_object=request.keep_object),
                timeout=max(deadline - time.monotonic(), 0.01),
            )
        except grpc.RpcError as e:
            raise _downstream("executor", self.config.executor, e) from e

    def check_options(self, opts: orchestrator_pb2.PlanOptions, pick: bool = False) -> None:
        """``InvalidArgument`` naming ``options.<field>`` for options no stage could honour,
        before anything is queued (0 / empty = the default, see the proto)."""
        if opts.completion not in orchestrator_pb2.CompletionMode.values():
            raise InvalidArgument(
                "options.completion",
                f"unknown mode {opts.completion}; known: "
                f"{dict(orchestrator_pb2.CompletionMode.items())}",
            )
        if not 0 <= opts.top_k <= 100:
            raise InvalidArgument("options.top_k", f"must be in [0, 100], got {opts.top_k}")
        if not (math.isfinite(opts.cone_deg) and 0.0 <= opts.cone_deg <= 180.0):
            raise InvalidArgument(
                "options.cone_deg", f"must be in [0, 180] degrees, got {opts.cone_deg}"
            )
        hmax = self.config.max_hypotheses
        if not 0 <= opts.num_hypotheses <= hmax:
            raise InvalidArgument(
                "options.num_hypotheses", f"must be in [0, {hmax}], got {opts.num_hypotheses}"
            )
        if opts.gripper and opts.gripper not in GRIPPERS:
            raise InvalidArgument(
                "options.gripper", f"unknown gripper {opts.gripper!r}; known: {sorted(GRIPPERS)}"
            )
        if pick and opts.gripper not in ("", "franka"):
            raise InvalidArgument(
                "options.gripper",
                f"Pick executes on the executor's Franka Panda hand: 'franka' (or empty), not "
                f"{opts.gripper!r}",
            )

    def pick(
        self,
        request: orchestrator_pb2.PickRequest,
        deadline: float,
        is_cancelled: Callable[[], bool] | None = None,
    ) -> orchestrator_pb2.PickResponse:
        """Capture from the executor, plan, execute the ranked grasps until one plans; if none
        does, the next ``pick_more`` ranked grasps of the same shape, then (with completion,
        ``pick_fallback``) the ranked grasps on the observed points. ``no_fallback``: the top K
        only (the paper's protocol)."""
        t0 = time.monotonic()
        self.check_options(request.options, pick=True)  # before the executor captures
        stub = self.executor()
        address = self.config.executor
        try:
            cap = stub.Capture(
                executor_pb2.CaptureRequest(), timeout=max(deadline - time.monotonic(), 0.01)
            )
        except grpc.RpcError as e:
            raise _downstream("executor", address, e) from e
        t_capture = time.monotonic() - t0
        more = 0 if request.no_fallback else self.config.pick_more
        plan, frame, mask, after = self._plan(
            orchestrator_pb2.PlanRequest(
                frame=cap.frame,
                prompt=request.prompt,
                category=request.category,
                options=request.options,
            ),
            deadline,
            is_cancelled,
            more,
        )
        out = orchestrator_pb2.PickResponse(plan=plan)
        t = time.monotonic()
        ex = self._execute(stub, plan.grasps, request, deadline) if plan.grasps else None
        if ex is not None:
            out.attempts.extend(ex.attempts)
            out.success = ex.success
        if after and ex is not None and ex.executed_index < 0:
            # none of the top K planned, nothing moved: the next ranked grasps of this shape
            out.more_grasps.extend(after)
            ex = self._execute(stub, after, request, deadline)
            out.more_attempts.extend(ex.attempts)
            out.success = ex.success
        completion = request.options.completion != orchestrator_pb2.COMPLETION_OFF
        if (
            completion
            and not request.no_fallback
            and self.config.pick_fallback
            and (ex is None or ex.executed_index < 0)
        ):
            # nothing on the completed shape planned, the scene is as captured: grasps on the
            # observed points, as with completion off
            grasps, _, _ = self._ranked_grasps(
                frame,
                mask,
                plan.partial,
                convert.to_plane(self.table),
                request.options,
                deadline,
                is_cancelled,
                {},
            )
            out.fallback_grasps.extend(grasps)
            if grasps:
                fb = self._execute(stub, grasps, request, deadline)
                out.fallback_attempts.extend(fb.attempts)
                out.success = fb.success
        out.timings.seconds.update(
            {"capture": t_capture, "execute": time.monotonic() - t, "total": time.monotonic() - t0}
        )
        self.metrics.pipeline.labels("Pick", "on" if completion else "off").observe(
            time.monotonic() - t0
        )
        return out
