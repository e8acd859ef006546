"""Per-stage, per-category Prometheus metrics in the spirit of Triton's: requests by outcome,
queue and compute time, batch sizes, pending requests."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram

from orchestrator.batching import BatchObserver

_TIME = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
_SIZES = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 64)


class PipelineMetrics:
    def __init__(self, registry: CollectorRegistry):
        labels = ["stage", "category"]
        self.requests = Counter(
            "scgrasp_stage_requests_total",
            "Items through a stage, by outcome.",
            [*labels, "outcome"],
            registry=registry,
        )
        self.queue = Histogram(
            "scgrasp_stage_queue_seconds",
            "Time items wait in the queue.",
            labels,
            buckets=_TIME,
            registry=registry,
        )
        self.compute = Histogram(
            "scgrasp_stage_compute_seconds",
            "Time of one batch's downstream call.",
            labels,
            buckets=_TIME,
            registry=registry,
        )
        self.batch_size = Histogram(
            "scgrasp_stage_batch_size",
            "Items per batch.",
            labels,
            buckets=_SIZES,
            registry=registry,
        )
        self.pending = Gauge(
            "scgrasp_stage_pending_requests",
            "Items waiting in the queue.",
            labels,
            registry=registry,
        )
        self.dropped = Counter(
            "scgrasp_stage_dropped_total",
            "Items dropped before compute, by reason.",
            [*labels, "reason"],
            registry=registry,
        )
        self.pipeline = Histogram(
            "scgrasp_request_seconds",
            "Whole PlanGrasps/Pick time.",
            ["rpc", "completion"],
            buckets=_TIME,
            registry=registry,
        )

    def observer(self, stage: str, category: str) -> BatchObserver:
        return _Observer(self, stage, category)


class _Observer(BatchObserver):
    def __init__(self, m: PipelineMetrics, stage: str, category: str):
        self._m, self._l = m, (stage, category)

    def queued(self, n_pending: int) -> None:
        self._m.pending.labels(*self._l).set(n_pending)

    def batch(self, size, queue_s, compute_s) -> None:
        self._m.batch_size.labels(*self._l).observe(size)
        self._m.compute.labels(*self._l).observe(compute_s)
        for q in queue_s:
            self._m.queue.labels(*self._l).observe(q)

    def dropped(self, reason: str) -> None:
        self._m.dropped.labels(*self._l, reason).inc()

    def result(self, outcome: str) -> None:
        self._m.requests.labels(*self._l, outcome).inc()
