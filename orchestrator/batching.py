"""A small dynamic batcher (in the spirit of Triton's dynamic batcher and Ray Serve's
@serve.batch), for the orchestrator's thread-per-request gRPC handlers.

Requests wait in a bounded queue; a worker takes the oldest, gathers more until ``max_batch_size``
or until the oldest has waited ``max_delay_s``, drops those whose deadline passed or whose caller
cancelled, and calls ``fn`` once with the batch. ``fn`` returns one result per item, in order: a
value or an Exception, so one failing item fails only itself. If ``fn`` raises instead, each item
is retried alone, so the culprit still fails alone. A full queue is refused at once with
``ResourceExhausted`` naming the queue.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import grpc

from scgrasp.errors import DeadlineExceeded, ResourceExhausted, ScgraspError, Unavailable

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")


class Cancelled(ScgraspError):
    """The caller went away before its item was computed."""

    code = grpc.StatusCode.CANCELLED


#: how long after its deadline a caller still waits for a batch it rode in (whose downstream
#: call a more patient item's deadline bounds) before it gives up with DEADLINE_EXCEEDED
RESULT_GRACE_S = 5.0


@dataclass(frozen=True)
class BatchSettings:
    """max_batch_size: items per call of fn; max_delay_s: how long the oldest item may wait for
    company (0 = never wait); max_queue: pending items before new ones are refused; workers:
    batches that may run at once."""

    max_batch_size: int = 8
    max_delay_s: float = 0.005
    max_queue: int = 64
    workers: int = 1


class BatchObserver:
    """Hooks for metrics; the default does nothing."""

    def queued(self, n_pending: int) -> None: ...

    def batch(self, size: int, queue_s: Sequence[float], compute_s: float) -> None: ...

    def dropped(self, reason: str) -> None: ...

    def result(self, outcome: str) -> None: ...


@dataclass
class _Item(Generic[T]):
    value: T
    future: Future
    enqueued: float
    deadline: float | None
    is_cancelled: Callable[[], bool] | None
    info: dict[str, Any] = field(default_factory=dict)


class Batcher(Generic[T, R]):
    """Batches calls of ``fn(list[T]) -> list[R | Exception]``.

    Args:
        name: the queue's name, used in errors and metrics (e.g. ``"complete/bowl"``).
        fn: computes a batch; returns one result or Exception per item, in order.
        settings: sizes and delays.
        observer: metrics hooks.
        clock: monotonic seconds (injectable for tests).
    """

    def __init__(
        self,
        name: str,
        fn: Callable[[list[T]], Sequence[R | Exception]],
        settings: BatchSettings | None = None,
        observer: BatchObserver | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.name = name
        self._fn = fn
        self.settings = settings or BatchSettings()
        self._observer = observer or BatchObserver()
        self._clock = clock
        self._queue: deque[_Item[T]] = deque()
        self._cv = threading.Condition()
        self._closed = False
        self._threads = [
            threading.Thread(target=self._run, name=f"batch-{name}-{i}", daemon=True)
            for i in range(self.settings.workers)
        ]
        for t in self._threads:
            t.start()

    # ---------------------------------------------------------------- callers

    def submit(
        self,
        value: T,
        deadline: float | None = None,
        is_cancelled: Callable[[], bool] | None = None,
    ) -> Future:
        """Queue one item; the Future gets its result or exception.

        Args:
            deadline: clock time after which the item is dropped before compute.
            is_cancelled: polled before compute; True drops the item.

        Raises:
            ResourceExhausted: the queue is full.
            Unavailable: the batcher is closed.
        """
        fut: Future = Future()
        with self._cv:
            self._check_open_and_room()
            self._queue.append(_Item(value, fut, self._clock(), deadline, is_cancelled))
            self._observer.queued(len(self._queue))
            self._cv.notify()
        return fut

    def __call__(self, value: T, deadline: float | None = None, is_cancelled=None) -> R:
        """Submit and wait for the result (raising the item's exception)."""
        fut = self.submit(value, deadline, is_cancelled)
        timeout = None if deadline is None else max(deadline - self._clock(), 0.0) + RESULT_GRACE_S
        try:
            return fut.result(timeout=timeout)
        except FutureTimeout:
            # the batch this item rode in outlived the item's deadline (a more patient item
            # set the downstream call's): the caller's deadline, not an internal error
            raise DeadlineExceeded(
                f"queue {self.name}: no result {RESULT_GRACE_S} s after the request's deadline"
            ) from None

    def check_room(self) -> None:
        """Raise what ``submit`` would raise now (ResourceExhausted, Unavailable): lets a caller
        refuse a request at the door, before it spends time preparing the item."""
        with self._cv:
            self._check_open_and_room()

    def _check_open_and_room(self) -> None:  # holds self._cv
        if self._closed:
            raise Unavailable(f"queue {self.name} is shut down")
        if len(self._queue) >= self.settings.max_queue:
            self._observer.dropped("queue_full")
            raise ResourceExhausted(
                f"queue {self.name} is full ({self.settings.max_queue} pending); retry later"
            )

    @property
    def pending(self) -> int:
        with self._cv:
            return len(self._queue)

    def close(self) -> None:
        """Refuse new items, fail queued ones with UNAVAILABLE, stop the workers."""
        with self._cv:
            self._closed = True
            while self._queue:
                self._queue.popleft().future.set_exception(
                    Unavailable(f"queue {self.name} is shut down")
                )
            self._cv.notify_all()
        for t in self._threads:
            t.join(timeout=5)

    # ---------------------------------------------------------------- worker

    def _gather(self) -> list[_Item[T]] | None:
        s = self.settings
        with self._cv:
            while not self._queue and not self._closed:
                self._cv.wait()
            if self._closed:
                return None
            oldest = self._queue[0].enqueued
            while len(self._queue) < s.max_batch_size and not self._closed:
                remaining = oldest + s.max_delay_s - self._clock()
                if remaining <= 0:
                    break
                self._cv.wait(timeout=remaining)
            n = min(len(self._queue), s.max_batch_size)
            batch = [self._queue.popleft() for _ in range(n)]
            self._observer.queued(len(self._queue))
            return batch

    def _admit(self, batch: list[_Item[T]]) -> list[_Item[T]]:
        now = self._clock()
        live = []
        for it in batch:
            if it.deadline is not None and now >= it.deadline:
                self._observer.dropped("deadline")
                it.future.set_exception(
                    DeadlineExceeded(f"queue {self.name}: deadline passed while queued")
                )
            elif it.is_cancelled is not None and it.is_cancelled():
                self._observer.dropped("cancelled")
                it.future.set_exception(Cancelled(f"queue {self.name}: caller cancelled"))
            else:
                live.append(it)
        return live

    def _compute(self, items: list[_Item[T]]) -> list[R | Exception]:
        try:
            out = list(self._fn([it.value for it in items]))
            if len(out) != len(items):
                raise RuntimeError(f"{self.name}: {len(out)} results for {len(items)} items")
            return out
        except Exception as e:
            if len(items) == 1:
                return [e]
            log.warning(
                "%s: batch of %d failed (%s); retrying items alone", self.name, len(items), e
            )
            return [self._compute([it])[0] for it in items]

    def _run(self) -> None:
        while True:
            batch = self._gather()
            if batch is None:
                return
            items = self._admit(batch)
            if not items:
                continue
            start = self._clock()
            results = self._compute(items)
            compute_s = self._clock() - start
            self._observer.batch(len(items), [start - it.enqueued for it in items], compute_s)
            for it, r in zip(items, results, strict=True):
                if isinstance(r, Exception):
                    self._observer.result(type(r).__name__)
                    it.future.set_exception(r)
                else:
                    self._observer.result("ok")
                    it.future.set_result(r)
