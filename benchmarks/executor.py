"""bench executor: wall time of reset, capture, planning and whole trials through the real gRPC
server, simulated steps per second, and the oracle success rate (grasps computed from the true
object shape and pose) per category in easy clutter.

    python -m benchmarks executor [--trials-per-category 10] [--clutter easy] [--objects DIR]
"""

from __future__ import annotations

import argparse
import logging
import time
from collections import Counter

import grpc
import numpy as np
import trimesh

from benchmarks.common import md_table, percentiles, write_results
from scgrasp import convert
from scgrasp.api.v1 import executor_pb2 as pb
from scgrasp.api.v1 import executor_pb2_grpc
from scgrasp.objects import CATEGORIES
from scgrasp.server.runner import channel_options
from scgrasp.types import Grasp
from services.executor.config import ExecutorConfig
from services.executor.oracle import oracle_grasps
from services.executor.server import start

CLUTTER = {"easy": pb.CLUTTER_EASY, "normal": pb.CLUTTER_NORMAL, "hard": pb.CLUTTER_HARD}
OUTCOME = {v: k.removeprefix("OUTCOME_").lower() for k, v in pb.AttemptOutcome.items()}
BASE_SEED = 1_000_000  # the procedural test split: never used in training


def run_trial(stub, category: str, seed: int, clutter: str) -> dict:
    t0 = time.perf_counter()
    reset = stub.Reset(
        pb.ResetRequest(
            seed=seed,
            layout="random",
            clutter=CLUTTER[clutter],
            target_category=category,
            depth_noise=True,
        ),
        timeout=120,
    )
    t_reset = time.perf_counter() - t0
    t1 = time.perf_counter()
    stub.Capture(pb.CaptureRequest(), timeout=30)
    t_capture = time.perf_counter() - t1
    gt = stub.GetGroundTruth(pb.GroundTruthRequest(with_meshes=True), timeout=30)
    meshes = {m.id: convert.from_mesh(m.mesh, "mesh") for m in gt.meshes}
    target = reset.scene.target_id
    tm = meshes[target]
    others = [trimesh.Trimesh(m.vertices, m.faces) for k, m in meshes.items() if k != target]
    t2 = time.perf_counter()
    grasps = oracle_grasps(
        trimesh.Trimesh(tm.vertices, tm.faces),
        0.0,
        others,
        rng=np.random.default_rng(seed),
        max_grasps=5,
    )
    t_oracle = time.perf_counter() - t2
    row = {
        "category": category,
        "seed": seed,
        "reset_s": t_reset,
        "capture_ms": t_capture * 1e3,
        "oracle_s": t_oracle,
        "target_label": next(o.label for o in reset.scene.objects if o.id == target),
        "visible_fraction": next(o.visible_fraction for o in reset.scene.objects if o.id == target),
    }
    if not grasps:
        row.update(success=False, outcome="no_grasp", attempts=0, plan_ms=[], trial_s=0.0)
        return row
    t3 = time.perf_counter()
    resp = stub.Execute(
        pb.ExecuteRequest(
            candidates=[convert.to_grasp(Grasp(p, w, s)) for p, w, s in grasps], target_id=target
        ),
        timeout=300,
    )
    t_exec = time.perf_counter() - t3
    tried = [a for a in resp.attempts if a.outcome != pb.OUTCOME_SKIPPED]
    final = tried[-1]
    row.update(
        success=resp.success,
        outcome=OUTCOME[final.outcome],
        detail=final.detail,
        attempts=len(tried),
        plan_ms=[a.plan_s * 1e3 for a in tried],
        execute_s=t_exec,
        sim_s=final.sim_s,
        motion_wall_s=max(final.execute_s - final.plan_s, 1e-9),
        trial_s=time.perf_counter() - t0,
    )
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials-per-category", type=int, default=10)
    ap.add_argument("--clutter", choices=list(CLUTTER), default="easy")
    ap.add_argument("--objects", help="object folder in place of the procedural families")
    ap.add_argument("--seed", type=int, default=BASE_SEED)
    ap.add_argument("--name", default="executor", help="results file name")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    config = ExecutorConfig(objects_dir=args.objects)
    handle = start(config, block_until_ready=True)
    channel = grpc.insecure_channel(handle.address, options=channel_options(64 << 20))
    stub = executor_pb2_grpc.ExecutorServiceStub(channel)
    rows, skipped = [], []
    dt = 1 / 240
    try:
        total = len(CATEGORIES) * args.trials_per_category
        for ci, category in enumerate(CATEGORIES):
            # seeds args.seed + 1000 ci + k, k = 0, 1, ... until trials_per_category trials ran or
            # 3x as many seeds were tried; a seed without a placement at this clutter level
            # (FAILED_PRECONDITION from Reset, e.g. no normal-clutter view of the target) is
            # skipped and listed, as bench complete does
            done, k = 0, -1
            while done < args.trials_per_category and k < 3 * args.trials_per_category:
                k += 1
                seed = args.seed + 1000 * ci + k
                try:
                    row = run_trial(stub, category, seed, args.clutter)
                except grpc.RpcError as e:
                    if e.code() != grpc.StatusCode.FAILED_PRECONDITION:
                        raise
                    skipped.append({"category": category, "seed": seed, "reason": e.details()})
                    print(f"{category} seed {seed}: skipped ({e.details()})", flush=True)
                    continue
                done += 1
                rows.append(row)
                print(
                    f"[{len(rows)}/{total}] {category} seed {seed}: {row['outcome']} "
                    f"({row.get('attempts', 0)} tried, {row['trial_s']:.1f} s)",
                    flush=True,
                )
        physics = dict(stub.GetGroundTruth(pb.GroundTruthRequest()).scene.physics)
    finally:
        channel.close()
        handle.stop(0)

    ok = [r for r in rows if r["success"]]
    per_cat = {
        c: float(np.mean([r["success"] for r in rows if r["category"] == c])) for c in CATEGORIES
    }
    executed = [r for r in rows if r.get("sim_s")]
    steps_per_s = [r["sim_s"] / dt / r["motion_wall_s"] for r in executed]
    data = {
        "settings": {
            "trials_per_category": args.trials_per_category,
            "clutter": args.clutter,
            "objects": args.objects or "procedural (test split)",
            "base_seed": args.seed,
            "depth_noise": True,
            "oracle_max_grasps": 5,
            "transport": "gRPC loopback",
        },
        "oracle_success_rate": len(ok) / len(rows),
        "oracle_trials": len(rows),
        "oracle_success_per_category": per_cat,
        "outcomes": dict(Counter(r["outcome"] for r in rows)),
        "mean_candidates_tried": float(np.mean([r["attempts"] for r in rows])),
        "trial_wall_s_p50": percentiles([r["trial_s"] for r in rows])["p50"],
        "trial_wall_s": percentiles([r["trial_s"] for r in rows]),
        "reset_s": percentiles([r["reset_s"] for r in rows]),
        "capture_ms_p50": percentiles([r["capture_ms"] for r in rows])["p50"],
        "capture_ms": percentiles([r["capture_ms"] for r in rows]),
        "plan_ms_p50": percentiles([p for r in rows for p in r["plan_ms"]])["p50"],
        "plan_ms": percentiles([p for r in rows for p in r["plan_ms"]]),
        "oracle_s": percentiles([r["oracle_s"] for r in rows]),
        "sim_steps_per_s_p50": percentiles(steps_per_s)["p50"],
        "physics": physics,
        "skipped_scenes": skipped,
        "trials": rows,
    }
    table = md_table(
        [
            {"category": c, "success": per_cat[c], "trials": sum(r["category"] == c for r in rows)}
            for c in CATEGORIES
        ],
        ["category", "success", "trials"],
    )
    timing_rows = [
        {"timing": name, **{k: data[key][k] for k in ("p50", "p90", "p99")}}
        for name, key in [
            ("reset (s)", "reset_s"),
            ("capture (ms)", "capture_ms"),
            ("plan per attempt (ms)", "plan_ms"),
            ("oracle grasps (s)", "oracle_s"),
            ("whole trial (s)", "trial_wall_s"),
        ]
    ]
    timing_table = md_table(timing_rows, ["timing", "p50", "p90", "p99"])
    md = f"""Oracle grasps (true shape and pose) executed by the simulated Panda through the gRPC
server, {args.trials_per_category} trials per category, {args.clutter} clutter, depth noise on.

**oracle success rate {data["oracle_success_rate"]:.3f}** over {len(rows)} trials; outcomes
{data["outcomes"]}; {data["mean_candidates_tried"]:.2f} candidates tried per trial on average.

{table}

{timing_table}

Simulated steps per second during execution (p50): {data["sim_steps_per_s_p50"]:.0f}
(dt = 1/240 s, {physics.get("solver_iterations", "?"):.0f} solver iterations).

Command: `python -m benchmarks executor --trials-per-category {args.trials_per_category} \
--clutter {args.clutter}`
"""
    path = write_results(args.name, data, md)
    print(f"oracle success {data['oracle_success_rate']:.3f} over {len(rows)} trials -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
