"""bench load: PlanGrasps under concurrent clients, batching on and off in the same run.

    python -m benchmarks load [--concurrency 1,2,4,8,16,32] [--seconds 20] [--address ORCH]

The services run as the embedded stack in this process; the clients run in a child process, so
this process's CPU time is what the services spend. Per concurrency level (after a warm-up that
is not counted): count, rps, latency min/avg/max/p50/p90/p95/p99, status codes, and from the
orchestrator's /metrics the mean batch size and queue vs compute time per stage. The CPU limit
is cores / (CPU seconds per request at concurrency 1); efficiency = throughput / that limit.
Then an overload phase: more clients than the queues hold, to see RESOURCE_EXHAUSTED and how
fast it comes.
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing as mp
import os
import threading
import time
import urllib.request
from collections import Counter

import grpc
import numpy as np
from prometheus_client.parser import text_string_to_metric_families

from benchmarks.common import percentiles, write_results
from orchestrator.clients import make_channel
from scgrasp.api.v1 import executor_pb2 as epb
from scgrasp.api.v1 import executor_pb2_grpc, orchestrator_pb2_grpc
from scgrasp.api.v1 import orchestrator_pb2 as opb

PROMPT = "green apple"
SCENE = dict(seed=5, layout="B", clutter=epb.CLUTTER_NORMAL)


def _client_worker(
    address: str,
    request_bytes: bytes,
    concurrency: int,
    seconds: float,
    warmup_s: float,
    timeout_s: float,
    out,
) -> None:
    """Child process: `concurrency` threads send PlanGrasps for `seconds` after a warm-up."""
    req = opb.PlanRequest.FromString(request_bytes)
    stub = orchestrator_pb2_grpc.OrchestratorServiceStub(make_channel(address))
    t_start = time.monotonic()
    t_measure = t_start + warmup_s
    t_end = t_measure + seconds
    results = []
    lock = threading.Lock()

    def loop():
        while True:
            t0 = time.monotonic()
            if t0 >= t_end:
                return
            code = "OK"
            try:
                stub.PlanGrasps(req, timeout=timeout_s)
            except grpc.RpcError as e:
                code = e.code().name
            t1 = time.monotonic()
            if t0 >= t_measure:
                with lock:
                    results.append((t0, t1, code))

    threads = [threading.Thread(target=loop) for _ in range(concurrency)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    out.put(results)


def _metrics(port: int) -> dict[tuple[str, str, str], float]:
    text = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5).read().decode()
    values = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            if s.name.startswith("scgrasp_stage_"):
                values[(s.name, s.labels.get("stage", ""), s.labels.get("category", ""))] = s.value
    return values


def _stage_summary(before: dict, after: dict) -> dict:
    out = {}
    stages = {(k[1], k[2]) for k in after if k[1]}
    for stage, cat in sorted(stages):

        def d(name, stage=stage, cat=cat):
            return after.get((name, stage, cat), 0.0) - before.get((name, stage, cat), 0.0)

        batches = d("scgrasp_stage_batch_size_count")
        items = d("scgrasp_stage_batch_size_sum")
        key = f"{stage}/{cat}" if cat else stage
        out[key] = {
            "batches": batches,
            "mean_batch_size": items / batches if batches else float("nan"),
            "mean_queue_ms": 1e3
            * d("scgrasp_stage_queue_seconds_sum")
            / max(d("scgrasp_stage_queue_seconds_count"), 1),
            "mean_compute_ms_per_batch": 1e3
            * d("scgrasp_stage_compute_seconds_sum")
            / max(d("scgrasp_stage_compute_seconds_count"), 1),
        }
    return out


def run_level(
    address, metrics_port, request_bytes, concurrency, seconds, warmup_s, timeout_s
) -> dict:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(
        target=_client_worker,
        args=(address, request_bytes, concurrency, seconds, warmup_s, timeout_s, q),
    )
    p.start()
    time.sleep(warmup_s)
    before_m = _metrics(metrics_port)
    cpu0, wall0 = time.process_time(), time.monotonic()
    results = q.get()
    cpu1, wall1 = time.process_time(), time.monotonic()
    p.join()
    after_m = _metrics(metrics_port)
    ok = [r for r in results if r[2] == "OK"]
    lat = [1e3 * (r[1] - r[0]) for r in ok]
    span = (max(r[1] for r in results) - min(r[0] for r in results)) if results else seconds
    n = len(ok)
    return {
        "concurrency": concurrency,
        "count": len(results),
        "ok": n,
        "rps": n / span if span > 0 else 0.0,
        "latency_ms": {
            "min": min(lat, default=float("nan")),
            "avg": float(np.mean(lat)) if lat else float("nan"),
            "max": max(lat, default=float("nan")),
            **percentiles(lat),
        },
        "status_codes": dict(Counter(r[2] for r in results)),
        "cpu_s_per_request": (cpu1 - cpu0) / n if n else float("nan"),
        "cpu_utilisation": (cpu1 - cpu0) / max(wall1 - wall0, 1e-9),
        "stages": _stage_summary(before_m, after_m),
    }


def sweep(batching: bool, levels, seconds, warmup_s, timeout_s, request_bytes) -> list[dict]:
    from orchestrator.stack import start_stack

    stack = start_stack(with_executor=False, batching_enabled=batching, metrics=True)
    try:
        port = stack.handles["orchestrator"].metrics_port
        rows = []
        for c in levels:
            row = run_level(stack.address, port, request_bytes, c, seconds, warmup_s, timeout_s)
            row["batching"] = batching
            rows.append(row)
            print(
                f"batching {'on ' if batching else 'off'} c={c:2d}: {row['rps']:.2f} rps, "
                f"p50 {row['latency_ms']['p50']:.0f} ms, codes {row['status_codes']}, "
                f"cpu/req {row['cpu_s_per_request']:.2f} s",
                flush=True,
            )
        return rows
    finally:
        stack.stop()


def make_request() -> bytes:
    """A PlanGrasps request for a fixed frame (captured once from the executor)."""
    from services.executor.config import ExecutorConfig
    from services.executor.server import start

    h = start(ExecutorConfig(), block_until_ready=True)
    try:
        ex = executor_pb2_grpc.ExecutorServiceStub(make_channel(h.address))
        ex.Reset(epb.ResetRequest(**SCENE), timeout=120)
        frame = ex.Capture(epb.CaptureRequest(), timeout=30).frame
    finally:
        h.stop(0)
    return opb.PlanRequest(
        frame=frame, prompt=PROMPT, options=opb.PlanOptions(completion=opb.COMPLETION_ON)
    ).SerializeToString()


def _plot(rows: list[dict], cpu_limit: float, out) -> None:
    import matplotlib.pyplot as plt

    plt.switch_backend("Agg")
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for batching, style in ((True, "o-"), (False, "s--")):
        rs = [r for r in rows if r["batching"] == batching]
        c = [r["concurrency"] for r in rs]
        label = f"batching {'on' if batching else 'off'}"
        a.plot(c, [r["rps"] for r in rs], style, label=label)
        b.plot(c, [r["latency_ms"]["p50"] for r in rs], style, label=f"{label} p50")
        b.plot(c, [r["latency_ms"]["p99"] for r in rs], style, alpha=0.4, label=f"{label} p99")
    a.axhline(cpu_limit, color="grey", ls=":", label="CPU limit")
    for ax, yl in ((a, "PlanGrasps per second"), (b, "latency (ms)")):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("concurrent clients")
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--concurrency", default="1,2,4,8,16,32")
    ap.add_argument("--seconds", type=float, default=20.0, help="measured seconds per level")
    ap.add_argument("--warmup", type=float, default=5.0, help="uncounted seconds per level")
    ap.add_argument("--timeout", type=float, default=60.0, help="client deadline, s")
    ap.add_argument("--name", default="load")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    levels = [int(c) for c in args.concurrency.split(",")]
    request = make_request()
    rows = []
    for batching in (True, False):
        rows += sweep(batching, levels, args.seconds, args.warmup, args.timeout, request)

    def at(batching, c):
        return next((r for r in rows if r["batching"] == batching and r["concurrency"] == c), None)

    c1 = at(True, 1)
    cores = os.cpu_count() or 1
    cpu_limit = cores / c1["cpu_s_per_request"] if c1 and c1["ok"] else float("nan")
    c16_on, c16_off = at(True, 16), at(False, 16)
    data = {
        "settings": {
            "concurrency": levels,
            "seconds": args.seconds,
            "warmup_s": args.warmup,
            "client_timeout_s": args.timeout,
            "prompt": PROMPT,
            "scene": str(SCENE),
            "stack": "embedded (services in this process, clients in a child)",
        },
        "plan_ms_p50": c1["latency_ms"]["p50"] if c1 else float("nan"),
        "cpu_s_per_request": c1["cpu_s_per_request"] if c1 else float("nan"),
        "cpu_limit_rps": cpu_limit,
        "throughput_c16_rps": c16_on["rps"] if c16_on else float("nan"),
        "efficiency_c16": (c16_on["rps"] / cpu_limit) if c16_on else float("nan"),
        "batching_on_over_off": (c16_on["rps"] / c16_off["rps"])
        if c16_on and c16_off and c16_off["rps"]
        else float("nan"),
        "mean_batch_size_c16": float(
            np.nanmean([s["mean_batch_size"] for s in c16_on["stages"].values()])
        )
        if c16_on and c16_on["stages"]
        else float("nan"),
        "levels": rows,
    }
    lines = [
        "| batching | c | rps | p50 ms | p99 ms | codes | cpu s/req | mean batch |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        mb = (
            np.nanmean([s["mean_batch_size"] for s in r["stages"].values()])
            if r["stages"]
            else float("nan")
        )
        lines.append(
            f"| {'on' if r['batching'] else 'off'} | {r['concurrency']} | "
            f"{r['rps']:.2f} | {r['latency_ms']['p50']:.0f} | "
            f"{r['latency_ms']['p99']:.0f} | {r['status_codes']} | "
            f"{r['cpu_s_per_request']:.2f} | {mb:.2f} |"
        )
    md = (
        f"PlanGrasps ({PROMPT!r}, completion on) against the embedded stack; "
        f"{args.seconds:.0f} s per level after {args.warmup:.0f} s warm-up.\n\n"
        f"plan p50 at c=1: {data['plan_ms_p50']:.0f} ms; CPU {data['cpu_s_per_request']:.2f} "
        f"s/request -> limit {cpu_limit:.2f} rps on {cores} cores; c=16: "
        f"{data['throughput_c16_rps']:.2f} rps (efficiency {data['efficiency_c16']:.2f}), "
        f"batching on/off {data['batching_on_over_off']:.2f}, mean batch "
        f"{data['mean_batch_size_c16']:.2f}\n\n" + "\n".join(lines) + "\n"
    )
    path = write_results(args.name, data, md)
    _plot(rows, cpu_limit, path.with_suffix(".png"))
    print(f"-> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
