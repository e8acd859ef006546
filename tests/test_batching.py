"""The batching primitive on its own: batches form, bounds hold, one failure stays alone."""

import threading
import time

import pytest

from orchestrator.batching import Batcher, BatchObserver, BatchSettings, Cancelled
from scgrasp.errors import DeadlineExceeded, ResourceExhausted, Unavailable


class Recorder(BatchObserver):
    def __init__(self):
        self.sizes = []
        self.drops = []

    def batch(self, size, queue_s, compute_s):
        self.sizes.append(size)

    def dropped(self, reason):
        self.drops.append(reason)


def _square_slowly(delay=0.02):
    def fn(items):
        time.sleep(delay)
        return [x * x for x in items]

    return fn


def _concurrent(batcher, values, **kw):
    out = {}

    def call(v):
        try:
            out[v] = batcher(v, **kw)
        except Exception as e:
            out[v] = e

    threads = [threading.Thread(target=call, args=(v,)) for v in values]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return out


def test_concurrent_requests_form_batches_and_results_match_inputs():
    rec = Recorder()
    b = Batcher("sq", _square_slowly(), BatchSettings(max_batch_size=8, max_delay_s=0.05), rec)
    out = _concurrent(b, list(range(20)))
    b.close()
    assert out == {v: v * v for v in range(20)}
    assert max(rec.sizes) > 1 and all(s <= 8 for s in rec.sizes) and sum(rec.sizes) == 20


def test_zero_delay_single_request_is_not_held():
    b = Batcher("sq", _square_slowly(0.0), BatchSettings(max_batch_size=8, max_delay_s=0.0))
    t = time.perf_counter()
    assert b(3) == 9
    assert time.perf_counter() - t < 0.05
    b.close()


def test_max_delay_bounds_the_wait_of_a_lonely_request():
    b = Batcher("sq", _square_slowly(0.0), BatchSettings(max_batch_size=8, max_delay_s=0.1))
    t = time.perf_counter()
    assert b(4) == 16
    waited = time.perf_counter() - t
    b.close()
    assert 0.09 <= waited < 0.5


def test_one_failing_item_fails_only_itself():
    def fn(items):
        return [ValueError(f"bad {x}") if x == 3 else x + 1 for x in items]

    b = Batcher("f", fn, BatchSettings(max_batch_size=8, max_delay_s=0.05))
    out = _concurrent(b, [1, 2, 3, 4])
    b.close()
    assert out[1] == 2 and out[2] == 3 and out[4] == 5
    assert isinstance(out[3], ValueError)


def test_a_batch_that_raises_is_retried_item_by_item():
    def fn(items):
        if 3 in items:
            raise RuntimeError("poisoned batch")
        return [x + 1 for x in items]

    b = Batcher("r", fn, BatchSettings(max_batch_size=8, max_delay_s=0.05))
    out = _concurrent(b, [1, 2, 3, 4])
    b.close()
    assert out[1] == 2 and out[4] == 5 and isinstance(out[3], RuntimeError)


def test_full_queue_is_refused_at_once_naming_the_queue():
    gate = threading.Event()

    def fn(items):
        gate.wait(5)
        return items

    b = Batcher("complete/bowl", fn, BatchSettings(max_batch_size=1, max_delay_s=0, max_queue=2))
    futures = [b.submit(0)]
    time.sleep(0.05)  # the worker holds the first item
    futures += [b.submit(1), b.submit(2)]
    t = time.perf_counter()
    with pytest.raises(ResourceExhausted, match="complete/bowl"):
        b.submit(3)
    assert time.perf_counter() - t < 0.05
    with pytest.raises(ResourceExhausted, match="complete/bowl"):
        b.check_room()  # what a caller asks before preparing an item
    gate.set()
    assert [f.result(5) for f in futures] == [0, 1, 2]
    b.close()


def test_expired_and_cancelled_items_are_dropped_before_compute():
    seen = []
    gate = threading.Event()

    def fn(items):
        seen.extend(items)
        gate.wait(5)
        return items

    rec = Recorder()
    b = Batcher("d", fn, BatchSettings(max_batch_size=1, max_delay_s=0), rec)
    first = b.submit("first")
    time.sleep(0.05)
    late = b.submit("late", deadline=time.monotonic() + 0.01)
    gone = b.submit("gone", is_cancelled=lambda: True)
    ok = b.submit("ok")
    time.sleep(0.05)
    gate.set()
    assert first.result(5) == "first" and ok.result(5) == "ok"
    with pytest.raises(DeadlineExceeded):
        late.result(5)
    with pytest.raises(Cancelled):
        gone.result(5)
    b.close()
    assert seen == ["first", "ok"] and sorted(rec.drops) == ["cancelled", "deadline"]


def test_close_fails_pending_and_refuses_new():
    gate = threading.Event()
    b = Batcher("c", lambda items: (gate.wait(5), items)[1], BatchSettings(max_batch_size=1))
    b.submit(1)
    time.sleep(0.05)
    pending = b.submit(2)
    threading.Timer(0.1, gate.set).start()
    b.close()
    with pytest.raises(Unavailable):
        pending.result(5)
    with pytest.raises(Unavailable):
        b.submit(3)


def test_a_batch_that_outlives_the_deadline_is_deadline_exceeded(monkeypatch):
    """A caller whose batch (bounded by a more patient item's deadline) is still running
    after its own deadline and the grace gets DEADLINE_EXCEEDED, not an internal timeout."""
    import orchestrator.batching as batching

    monkeypatch.setattr(batching, "RESULT_GRACE_S", 0.05)
    gate = threading.Event()
    b = Batcher("slow", lambda items: (gate.wait(5), items)[1], BatchSettings(max_batch_size=1))
    t = time.perf_counter()
    with pytest.raises(DeadlineExceeded, match="queue slow"):
        b("x", deadline=time.monotonic() + 0.1)
    assert time.perf_counter() - t < 1.0
    gate.set()
    assert b("y") == "y"  # the worker survived the abandoned item
    b.close()
