"""bench load: PlanGrasps under concurrent clients, batching on and off in the same run.

    python -m benchmarks load [--concurrency 1,2,4,8,16,32] [--seconds 20] [--stack processes]
    python -m benchmarks load --address orchestrator:50050 \
        --metrics-urls http://orchestrator:51050/metrics,http://segment:51052/metrics,...

The stack: ``processes`` (default; the deployment's shape: segment, grasp, complete-apple and the
orchestrator as local processes from deploy/topology.yaml, each with its own interpreter) or
``embedded`` (every service in this process). The clients run in a child process; the CPU seconds
counted are those of the service processes (or of this process, embedded), so CPU per request is
what the services spend. Per concurrency level (after a warm-up that is not counted): count, rps,
latency min/avg/max/p50/p90/p95/p99, status codes, and from the orchestrator's /metrics the mean
batch size and queue vs compute time per stage. The CPU limit is cores / (CPU seconds per request
at concurrency 1); efficiency = throughput / that limit. Batching on and off in the same run.

``--address``: a stack that is already running (compose, Kubernetes); only its own batching
setting is measured, and the CPU seconds are the sum of ``process_cpu_seconds_total`` over
``--metrics-urls`` (every service's /metrics; the first is the orchestrator's, for the stage
metrics); ``--cores`` is that stack's CPU count.

Then an overload phase against the batching stack: a burst of clients, all at once, far more
than the queues (``max_queue`` per stage) and the orchestrator (``max_concurrent_rpcs``) hold;
the rejected ones must be answered RESOURCE_EXHAUSTED fast (reported: how many, and their
latency p50/p99/max), the accepted ones still complete. It runs once per
``--overload-processes`` value (default 1, then 4): the same clients as threads of one
load-generator process, then of four (one GIL per 48 clients instead of per 192; the last is
the headline). A refused client backs off 1 s with jitter (``--overload-jitter``, 0.5: uniform
0.5-1.5 s), as real clients do; one more run without jitter (the clients refused together retry
together, a synchronised herd of 128) is recorded as ``overload_herd`` (``--no-herd``: not).
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing as mp
import os
import tempfile
import threading
import time
import urllib.request
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import grpc
import numpy as np
from prometheus_client.parser import text_string_to_metric_families

from benchmarks.common import cpu_jiffies, percent, percentiles, steal_fraction, write_results
from orchestrator.clients import make_channel
from scgrasp.api.v1 import executor_pb2 as epb
from scgrasp.api.v1 import executor_pb2_grpc, orchestrator_pb2_grpc
from scgrasp.api.v1 import orchestrator_pb2 as opb

PLAN_METHOD = f"/{opb.DESCRIPTOR.services_by_name['OrchestratorService'].full_name}/PlanGrasps"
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
    backoff_s: float = 0.0,
    per_client_channels: bool = True,
    backoff_jitter: float = 0.0,
) -> None:
    """Child process: `concurrency` threads send PlanGrasps for `seconds` after a warm-up; a
    thread whose request failed waits `backoff_s` before the next (overload), times a uniform
    draw from [1 - `backoff_jitter`, 1 + `backoff_jitter`] (0: exactly `backoff_s`, so clients
    refused together come back together). Each thread is one client with its own connection
    (``per_client_channels``; else all share one).
    The request goes out as the bytes it was serialized to once (as load generators such as ghz
    do), so the generator's own serialization of the frame on every call is not in the measured
    latency (it had put the overload's rejection p99 at 780 ms: orchestrator/README.md)."""

    def plan_stub(channel: grpc.Channel):
        return channel.unary_unary(
            PLAN_METHOD, request_serializer=None, response_deserializer=opb.PlanResponse.FromString
        )

    shared = plan_stub(make_channel(address))
    t_start = time.monotonic()
    t_measure = t_start + warmup_s
    t_end = t_measure + seconds
    results = []
    lock = threading.Lock()

    def loop(index: int):
        rng = np.random.default_rng([os.getpid(), index])
        plan = shared
        if per_client_channels:
            plan = plan_stub(make_channel(address, own_connection=True))
        while True:
            t0 = time.monotonic()
            if t0 >= t_end:
                return
            code, details = "OK", ""
            try:
                plan(request_bytes, timeout=timeout_s)
            except grpc.RpcError as e:
                code, details = e.code().name, e.details() or ""
            t1 = time.monotonic()
            if t0 >= t_measure:
                with lock:
                    results.append((t0, t1, code, details))
            if code != "OK" and backoff_s:
                time.sleep(backoff_s * rng.uniform(1 - backoff_jitter, 1 + backoff_jitter))

    threads = [threading.Thread(target=loop, args=(i,)) for i in range(concurrency)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    out.put(results)


@dataclass
class Target:
    """A running stack: where the orchestrator is, its /metrics, and the services' CPU seconds."""

    address: str
    metrics_url: str
    cpu_seconds: Callable[[], float]
    stop: Callable[[], None]
    kind: str


def _embedded(batching: bool) -> Target:
    from orchestrator.stack import start_stack

    stack = start_stack(with_executor=False, batching_enabled=batching, metrics=True)
    port = stack.handles["orchestrator"].metrics_port
    return Target(
        stack.address, f"http://127.0.0.1:{port}/metrics", time.process_time, stack.stop, "embedded"
    )


def _processes(batching: bool) -> Target:
    import dataclasses

    import psutil

    from orchestrator.launcher import Topology, free_base_port, launch

    topo = Topology.load()
    if not batching:
        orch = topo.services["orchestrator"]
        services = dict(topo.services)
        services["orchestrator"] = dataclasses.replace(orch, args=(*orch.args, "--no-batching"))
        topo = dataclasses.replace(topo, services=services)
    names = ["segment", "grasp", "complete-apple", "orchestrator"]
    run_dir = tempfile.mkdtemp(prefix="scgrasp-load-")
    up = launch(topo, free_base_port(topo), only=names, run_dir=run_dir)
    procs = [psutil.Process(p.pid) for p in up.processes.values()]

    def cpu() -> float:
        total = 0.0
        for p in procs:
            t = p.cpu_times()
            total += t.user + t.system + t.children_user + t.children_system
        return total

    return Target(
        up.address("orchestrator"), up.metrics_url("orchestrator"), cpu, up.stop, "processes"
    )


def _scrape_cpu(urls: list[str]) -> float:
    total = 0.0
    for url in urls:
        text = urllib.request.urlopen(url, timeout=5).read().decode()
        for fam in text_string_to_metric_families(text):
            if fam.name == "process_cpu_seconds":
                total += sum(s.value for s in fam.samples)
    return total


def _remote(address: str, metrics_urls: list[str]) -> Target:
    return Target(
        address, metrics_urls[0], lambda: _scrape_cpu(metrics_urls), lambda: None, "remote"
    )


def target_factory(kind: str, address: str = "", metrics_urls=()) -> Callable[[bool], Target]:
    """batching -> a started Target of this kind ("remote": the running stack at ``address``)."""
    if kind == "remote":
        return lambda _batching: _remote(address, list(metrics_urls))
    return _processes if kind == "processes" else _embedded


def _metrics(url: str) -> dict[tuple[str, str, str], float]:
    text = urllib.request.urlopen(url, timeout=5).read().decode()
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
    target: Target,
    request_bytes,
    concurrency,
    seconds,
    warmup_s,
    timeout_s,
    backoff_s=0.0,
    per_client_channels=True,
    processes=1,
    backoff_jitter=0.0,
) -> dict:
    """``concurrency`` clients for ``seconds`` after ``warmup_s``, as threads of ``processes``
    load-generator processes (the clients split evenly between them)."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = []
    for k in range(processes):
        n = concurrency // processes + (1 if k < concurrency % processes else 0)
        args = (
            target.address,
            request_bytes,
            n,
            seconds,
            warmup_s,
            timeout_s,
            q,
            backoff_s,
            per_client_channels,
            backoff_jitter,
        )
        procs.append(ctx.Process(target=_client_worker, args=args))
    for p in procs:
        p.start()
    time.sleep(warmup_s)
    before_m = _metrics(target.metrics_url)
    cpu0, wall0, jiffies0 = target.cpu_seconds(), time.monotonic(), cpu_jiffies()
    results = [r for _ in procs for r in q.get()]
    cpu1, wall1, jiffies1 = target.cpu_seconds(), time.monotonic(), cpu_jiffies()

    for p in procs:
        p.join()
    after_m = _metrics(target.metrics_url)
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
        # of the machine's CPU time while the level ran, the part the hypervisor took (steal)
        "host_steal_fraction": steal_fraction(jiffies0, jiffies1),
        "stages": _stage_summary(before_m, after_m),
        "results": results,
    }


def sweep(
    start: Callable[[bool], Target],
    batching: bool,
    levels,
    seconds,
    warmup_s,
    timeout_s,
    request_bytes,
    per_client_channels: bool = True,
) -> list[dict]:
    target = start(batching)
    try:
        warm = orchestrator_pb2_grpc.OrchestratorServiceStub(make_channel(target.address))
        warm.PlanGrasps(opb.PlanRequest.FromString(request_bytes), timeout=300)  # models loaded
        rows = []
        for c in levels:
            row = run_level(
                target, request_bytes, c, seconds, warmup_s, timeout_s, 0.0, per_client_channels
            )
            row["batching"] = batching
            row.pop("results")
            rows.append(row)
            print(
                f"batching {'on ' if batching else 'off'} c={c:2d}: {row['rps']:.2f} rps, "
                f"p50 {row['latency_ms']['p50']:.0f} ms, codes {row['status_codes']}, "
                f"cpu/req {row['cpu_s_per_request']:.2f} s",
                flush=True,
            )
        return rows
    finally:
        target.stop()


#: The overload clients' back-off after a rejection is 1 s times a uniform draw from
#: [1 - jitter, 1 + jitter], as real clients randomise theirs (gRPC's own connection back-off
#: jitters by 0.2, its retry policy draws the whole delay at random: gRFC A6). Without it
#: (jitter 0) the 128 clients refused together come back together each second, a herd whose
#: p99 is the time to refuse all 128 at once and whether a stall of the saturated 2-core
#: machine (~50-150 ms, in every process at once) happens to fall on one of its waves.
OVERLOAD_JITTER = 0.5


def overload(
    start: Callable[[bool], Target],
    clients: int,
    seconds: float,
    warmup_s: float,
    timeout_s: float,
    request_bytes,
    per_client_channels: bool = True,
    processes: int = 1,
    jitter: float = OVERLOAD_JITTER,
) -> dict:
    """More clients than the stack holds (the stage queues, ``max_queue`` each, and the
    orchestrator's ``max_concurrent_rpcs``), each sending again at once after an answer and
    1 s (times a uniform draw from [1 - ``jitter``, 1 + ``jitter``]) after a rejection: how fast
    RESOURCE_EXHAUSTED comes while the stack is full. The clients are threads of ``processes``
    load-generator processes."""
    target = start(True)
    try:
        row = run_level(
            target,
            request_bytes,
            clients,
            seconds,
            warmup_s,
            timeout_s,
            1.0,
            per_client_channels,
            processes,
            jitter,
        )
    finally:
        target.stop()
    row["generator_processes"] = processes
    row["backoff_jitter"] = jitter
    results = row.pop("results")
    rejected = [1e3 * (r[1] - r[0]) for r in results if r[2] == "RESOURCE_EXHAUSTED"]
    row["rejected_latency_ms"] = {
        **percentiles(rejected),
        "max": max(rejected, default=float("nan")),
    }
    row["rejection_messages"] = sorted(
        {r[3] for r in results if r[2] == "RESOURCE_EXHAUSTED"}, key=len
    )[:5]
    rl = row["rejected_latency_ms"]
    print(
        f"overload c={clients} ({processes} generator processes, jitter {jitter}): "
        f"codes {row['status_codes']}, "
        f"rejected p50 {rl['p50']:.1f} ms, "
        f"p99 {rl['p99']:.1f}, max {rl['max']:.1f}",
        flush=True,
    )
    return row


#: How the request's frame is sent: raw float32 metres (2.2 MB), raw uint16 millimetres (what a
#: RealSense z16 stream gives: 1.5 MB), or compressed: rgb PNG (lossless) or JPEG and depth a
#: 16-bit PNG (~0.23 MB for the load scene).
FRAME_ENCODINGS = ("png", "jpeg", "uint16", "float32")


def make_request(encoding: str = "float32", depth_noise: bool = False) -> bytes:
    """A PlanGrasps request for a fixed frame (captured once from the executor, with the
    simulated D435i depth noise if asked), its images as ``encoding`` says
    (``FRAME_ENCODINGS``)."""
    from scgrasp import convert
    from services.executor.config import ExecutorConfig
    from services.executor.server import start

    h = start(ExecutorConfig(), block_until_ready=True)
    try:
        ex = executor_pb2_grpc.ExecutorServiceStub(make_channel(h.address))
        ex.Reset(epb.ResetRequest(**SCENE, depth_noise=depth_noise), timeout=120)
        frame = ex.Capture(epb.CaptureRequest(), timeout=30).frame
    finally:
        h.stop(0)
    if encoding != "float32":
        decoded = convert.from_frame(frame, "frame")
        if encoding == "uint16":
            frame = convert.to_frame(decoded, "uint16")
        else:
            frame = convert.to_frame(decoded, image_format=encoding)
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
    ap.add_argument("--stack", default="processes", choices=["processes", "embedded"])
    ap.add_argument("--address", help="a running orchestrator (then --metrics-urls)")
    ap.add_argument("--metrics-urls", default="", help="comma-separated /metrics of its services")
    ap.add_argument("--cores", type=int, default=os.cpu_count() or 1, help="the stack's CPUs")
    ap.add_argument("--overload", type=int, default=192, help="overload clients (0: skip)")
    ap.add_argument(
        "--overload-processes",
        default="1,4",
        help="the overload phase once per value: its clients as threads of this many "
        "load-generator processes (192 Python threads in one process share one GIL, which "
        "delays each client's own handling of its answer); the headline is the last",
    )
    ap.add_argument(
        "--overload-jitter",
        type=float,
        default=OVERLOAD_JITTER,
        help="the overload clients' back-off after a rejection: 1 s times uniform [1 - j, 1 + j]",
    )
    ap.add_argument(
        "--no-herd",
        action="store_true",
        help="skip the overload phase's extra run without jitter (the clients refused together "
        "retry together: a synchronised herd), with the last --overload-processes value",
    )
    ap.add_argument(
        "--frame-encoding",
        default="png",
        choices=FRAME_ENCODINGS,
        help="the request frame: png = rgb PNG + depth 16-bit PNG (lossless, 0.23 MB), jpeg = rgb "
        "JPEG + depth PNG, uint16 = raw millimetre depth (1.5 MB), float32 = raw metres (2.2 MB)",
    )
    ap.add_argument(
        "--depth-noise",
        action="store_true",
        help="capture the request frame with the simulated depth noise (a real camera's frame: "
        "its depth PNG is ~4x larger than the noise-free one's)",
    )
    ap.add_argument(
        "--channels",
        default="shared",
        choices=["per-client", "shared"],
        help="sweep: the client threads share one connection (as a load generator does), or each "
        "has its own; the overload phase always gives each client its own connection "
        "(independent clients: a rejection does not queue behind other clients' 2.2 MB frames "
        "on one connection: p50 13 ms vs 62 ms shared in an A/B here)",
    )
    ap.add_argument("--name", default="load")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    levels = [int(c) for c in args.concurrency.split(",")]
    modes = (True, False)
    start = target_factory(args.stack)
    if args.address:
        urls = [u for u in args.metrics_urls.split(",") if u]
        if not urls:
            ap.error("--address needs --metrics-urls (the orchestrator's first)")
        args.stack, modes = "remote", (True,)
        start = target_factory("remote", args.address, urls)
    request = make_request(args.frame_encoding, args.depth_noise)
    rows = []
    per_client = args.channels == "per-client"
    for batching in modes:
        rows += sweep(
            start, batching, levels, args.seconds, args.warmup, args.timeout, request, per_client
        )
    procs = [int(v) for v in args.overload_processes.split(",")] if args.overload else []
    runs = [(n, args.overload_jitter) for n in procs]
    if procs and not args.no_herd and args.overload_jitter != 0:
        runs.append((procs[-1], 0.0))  # the herd: the same clients without jitter
    done = [
        overload(start, args.overload, args.seconds, args.warmup, args.timeout, request, True, n, j)
        for n, j in runs
    ]
    bursts, herd = done[: len(procs)], (done[-1] if len(done) > len(procs) else None)
    burst = bursts[-1] if bursts else None

    def at(batching, c):
        return next((r for r in rows if r["batching"] == batching and r["concurrency"] == c), None)

    c1 = at(True, 1)
    steals = [r["host_steal_fraction"] for r in rows if r["host_steal_fraction"] is not None]
    cores = args.cores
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
            "stack": args.stack,
            "overload_clients": args.overload,
            "channels": args.channels,
            "overload_channels": "per-client",
            "overload_backoff_s": 1.0,
            "overload_backoff_jitter": args.overload_jitter,
            "frame_encoding": args.frame_encoding,
            "depth_noise": args.depth_noise,
            "request_bytes": len(request),
            "client_requests": "serialized once, sent as bytes (the generator does not serialize "
            "the 2.2 MB frame on every call)",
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
        "overload": burst,
        "overload_rejected_ms_p99": burst["rejected_latency_ms"]["p99"] if burst else None,
        "overload_by_generator_processes": {
            str(b["generator_processes"]): b["rejected_latency_ms"] for b in bursts
        },
        "overload_herd": herd,
        "overload_herd_rejected_ms_p99": herd["rejected_latency_ms"]["p99"] if herd else None,
        "host_steal_fraction": float(np.mean(steals)) if steals else None,
        "levels": rows,
    }
    lines = [
        "| batching | c | rps | p50 ms | p99 ms | codes | cpu s/req | mean batch | host steal |",
        "|---|---|---|---|---|---|---|---|---|",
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
            f"{r['cpu_s_per_request']:.2f} | {mb:.2f} | {percent(r['host_steal_fraction'])} |"
        )
    md = (
        f"PlanGrasps ({PROMPT!r}, completion on) against the {args.stack} stack; "
        f"{args.seconds:.0f} s per level after {args.warmup:.0f} s warm-up.\n\n"
        f"plan p50 at c=1: {data['plan_ms_p50']:.0f} ms; CPU {data['cpu_s_per_request']:.2f} "
        f"s/request -> limit {cpu_limit:.2f} rps on {cores} cores; c=16: "
        f"{data['throughput_c16_rps']:.2f} rps (efficiency {data['efficiency_c16']:.2f}), "
        f"batching on/off {data['batching_on_over_off']:.2f}, mean batch "
        f"{data['mean_batch_size_c16']:.2f}; the hypervisor took "
        f"{percent(data['host_steal_fraction'])} of the machine's CPU time (steal, mean of "
        "the levels)\n\n" + "\n".join(lines) + "\n"
    )
    for b in [*bursts, *([herd] if herd else [])]:
        rl = b["rejected_latency_ms"]
        j = b["backoff_jitter"]
        backoff = f"1 s x U[{1 - j:g}, {1 + j:g}]" if j else "exactly 1 s: a synchronised herd"
        md += (
            f"\nOverload: {b['concurrency']} clients (back-off after a rejection {backoff}) as "
            f"threads of {b['generator_processes']} load-generator process(es): "
            f"{b['status_codes']}, {b['rps']:.2f} rps served; RESOURCE_EXHAUSTED in "
            f"p50 {rl['p50']:.1f} ms, p99 {rl['p99']:.1f} ms, max {rl['max']:.1f} ms "
            f"({'; '.join(b['rejection_messages'])}).\n"
        )
    path = write_results(args.name, data, md)
    _plot(rows, cpu_limit, path.with_suffix(".png"))
    print(f"-> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
