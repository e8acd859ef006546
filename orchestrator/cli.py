"""scgrasp command line.

    scgrasp pick  [--prompt "red bowl"] [--layout B] [--clutter normal] [--seed 7] [--no-completion]
    scgrasp pick  --address HOST:PORT [--executor HOST:PORT]    # against a running stack
    scgrasp plan  [same flags]                                   # PlanGrasps only, no execution
    scgrasp oracle-pick ...                                      # the executor with oracle grasps

`pick` runs the paper's pipeline: with no --address it starts the embedded stack (every service
a real gRPC server on a loopback port in this process); it resets the executor's scene (when it
knows the executor), sends Pick to the orchestrator, prints every stage and attempt, and writes
a picture: the frame with the target mask, the completed shape, the ranked grasps, the scene
after the pick. `plan` captures the executor's frame and sends PlanGrasps with it (nothing is
executed): the same print-out and picture (`plan.png`) without the pick.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path

import grpc
import numpy as np
import trimesh

from orchestrator.client import Client
from orchestrator.clients import make_channel
from orchestrator.picture import pick_figure
from scgrasp import convert
from scgrasp.api.v1 import executor_pb2 as pb
from scgrasp.api.v1 import executor_pb2_grpc
from scgrasp.types import Grasp

CLUTTER = {"easy": pb.CLUTTER_EASY, "normal": pb.CLUTTER_NORMAL, "hard": pb.CLUTTER_HARD}
OUTCOME = {v: k.removeprefix("OUTCOME_").lower() for k, v in pb.AttemptOutcome.items()}
#: PlanGrasps' stages in pipeline order (others follow in the server's order, "total" last)
STAGE_ORDER = ("segment", "complete", "scene_cloud", "grasp", "rank")


def _stages(timings: dict[str, float]) -> str:
    """The stage timings as "segment 205 ms, complete 1633 ms, ..., total 2130 ms"."""
    keys = [k for k in STAGE_ORDER if k in timings]
    keys += [k for k in timings if k not in keys and k != "total"]
    keys += ["total"] if "total" in timings else []
    return ", ".join(f"{k} {timings[k] * 1e3:.0f} ms" for k in keys)


def _describe(o) -> str:
    return f"{o.color_name} {o.label}"


def _default_prompt(scene) -> str:
    target = next(o for o in scene.objects if o.is_target)
    return _describe(target)


def pick(args: argparse.Namespace) -> int:
    stack = None
    address, executor = args.address, args.executor
    if not address:
        from orchestrator.stack import start_stack

        t = time.perf_counter()
        stack = start_stack(args.objects)
        address, executor = stack.address, stack.handles["executor"].address
        print(
            f"embedded stack up in {time.perf_counter() - t:.1f} s: "
            + ", ".join(f"{k} {h.address}" for k, h in stack.handles.items())
        )
    try:
        ex = executor_pb2_grpc.ExecutorServiceStub(make_channel(executor)) if executor else None
        scene = None
        if ex is not None:
            scene = ex.Reset(
                pb.ResetRequest(
                    seed=args.seed,
                    layout=args.layout,
                    clutter=CLUTTER[args.clutter],
                    depth_noise=True,
                ),
                timeout=120,
            ).scene
            print(
                f"scene seed {args.seed}, layout {args.layout}, {args.clutter} clutter: "
                + ", ".join(_describe(o) for o in scene.objects)
            )
        prompt = args.prompt or (_default_prompt(scene) if scene else None)
        if not prompt:
            raise SystemExit("--prompt is needed when the executor is not known")
        before = ex.Capture(pb.CaptureRequest(), timeout=30) if ex else None
        if args.command == "plan":
            if before is None:
                raise SystemExit("plan needs the executor (--executor) to capture a frame")
            return _plan(args, address, prompt, before)
        with Client(address) as client:
            result = client.pick(
                prompt,
                completion=not args.no_completion,
                top_k=args.top_k,
                seed=args.seed,
                timeout_s=300,
            )
        plan = result.plan
        print(
            f"prompt {prompt!r} -> category {plan.category} "
            f"({plan.category_confidence:.2f}), {plan.mask.sum()} mask pixels, "
            f"{len(plan.partial.points)} points"
        )
        stages = _stages(plan.timings)
        print(f"PlanGrasps: {stages}")
        lines = [
            f"prompt {prompt!r} -> {plan.category}; completion "
            f"{'off' if args.no_completion else 'on'}",
            f"plan {plan.timings.get('total', 0):.2f} s ({stages})",
        ]
        tried = [("grasp", a) for a in result.attempts]
        if result.more_grasps:
            print(f"none of the top grasps planned: the next {len(result.more_grasps)} ranked")
        tried += [("grasp", replace(a, index=a.index + len(result.attempts)))
                  for a in result.more_attempts]  # fmt: skip
        if result.fallback_grasps:
            print(
                "no grasp on the completed shape planned: "
                f"{len(result.fallback_grasps)} grasps on the observed points next"
            )
        tried += [("observed-points grasp", a) for a in result.fallback_attempts]
        for kind, a in tried:
            if a.outcome == "skipped":
                continue
            line = f"{kind} {a.index + 1}: {a.outcome} ({a.detail})"
            if a.held_object_id:
                held = (
                    next(
                        (_describe(o) for o in scene.objects if o.id == a.held_object_id),
                        a.held_object_id,
                    )
                    if scene
                    else a.held_object_id
                )
                line += f", holding {held}"
            lines.append(line)
            print(line)
        lines.append("SUCCESS" if result.success else "FAILED")
        print("SUCCESS" if result.success else "FAILED")
        if before is not None:
            after = ex.Capture(pb.CaptureRequest(), timeout=30)
            executed = next(
                (a.index for a in result.attempts if a.outcome not in ("no_plan", "skipped")), -1
            )
            out = Path(args.out) / "pick.png"
            pick_figure(
                out,
                title=f"{prompt!r}: segment -> "
                f"{'complete -> ' if not args.no_completion else ''}grasp -> rank -> "
                f"execute ({args.clutter} clutter, layout {args.layout}, seed {args.seed})",
                rgb=convert.from_tensor(before.frame.rgb, "rgb"),
                depth=convert.from_tensor(before.frame.depth, "depth"),
                mask=plan.mask,
                camera=convert.from_camera(before.frame.camera, "camera"),
                grasps=plan.grasps,
                executed=executed,
                outcome_lines=lines,
                after_rgb=convert.from_tensor(after.frame.rgb, "rgb"),
                completed_vertices=None if plan.completed is None else plan.completed.vertices,
                partial_points=plan.partial.points,
            )
            print(f"picture: {out}")
        return 0 if result.success else 1
    finally:
        if stack is not None:
            stack.stop()


def _plan(args: argparse.Namespace, address: str, prompt: str, capture) -> int:
    with Client(address) as client:
        plan = client.plan(
            convert.from_frame(capture.frame, "frame"),
            prompt,
            completion=not args.no_completion,
            top_k=args.top_k,
            seed=args.seed,
            timeout_s=120,
        )
    stages = _stages(plan.timings)
    print(
        f"prompt {prompt!r} -> category {plan.category} ({plan.category_confidence:.2f}), "
        f"{plan.mask.sum()} mask pixels, {len(plan.partial.points)} points"
    )
    print(f"PlanGrasps: {stages}")
    lines = [f"prompt {prompt!r} -> {plan.category}", f"plan ({stages})"]
    for i, g in enumerate(plan.grasps):
        z = g.pose[:3, 2]
        line = (
            f"grasp {i + 1}: score {g.score:.2f}, width {g.width * 1e3:.0f} mm, approach "
            f"({z[0]:+.2f}, {z[1]:+.2f}, {z[2]:+.2f}) at {np.round(g.pose[:3, 3], 3).tolist()}"
        )
        lines.append(line)
        print(line)
    out = Path(args.out) / "plan.png"
    pick_figure(
        out,
        title=f"{prompt!r}: PlanGrasps (completion {'off' if args.no_completion else 'on'})",
        rgb=convert.from_tensor(capture.frame.rgb, "rgb"),
        depth=convert.from_tensor(capture.frame.depth, "depth"),
        mask=plan.mask,
        camera=convert.from_camera(capture.frame.camera, "camera"),
        grasps=plan.grasps,
        executed=-1,
        outcome_lines=lines,
        completed_vertices=None if plan.completed is None else plan.completed.vertices,
        partial_points=plan.partial.points,
    )
    print(f"picture: {out}")
    return 0 if plan.grasps else 1


def oracle_pick(args: argparse.Namespace) -> int:
    """The executor alone with oracle grasps from the true shape (a check of the world)."""
    from services.executor.config import ExecutorConfig
    from services.executor.oracle import oracle_grasps
    from services.executor.server import start

    handle = start(ExecutorConfig(objects_dir=args.objects), block_until_ready=True)
    channel = grpc.insecure_channel(handle.address)
    stub = executor_pb2_grpc.ExecutorServiceStub(channel)
    try:
        scene = stub.Reset(
            pb.ResetRequest(seed=args.seed, layout=args.layout, clutter=CLUTTER[args.clutter]),
            timeout=120,
        ).scene
        target = next(o for o in scene.objects if o.is_target)
        gt = stub.GetGroundTruth(pb.GroundTruthRequest(with_meshes=True), timeout=30)
        meshes = {m.id: convert.from_mesh(m.mesh, "mesh") for m in gt.meshes}
        tm = meshes[target.id]
        others = [trimesh.Trimesh(m.vertices, m.faces) for k, m in meshes.items() if k != target.id]
        found = oracle_grasps(
            trimesh.Trimesh(tm.vertices, tm.faces),
            0.0,
            others,
            rng=np.random.default_rng(args.seed),
            max_grasps=args.top_k,
        )
        resp = stub.Execute(
            pb.ExecuteRequest(
                candidates=[convert.to_grasp(Grasp(p, w, s)) for p, w, s in found],
                target_id=target.id,
            ),
            timeout=600,
        )
        for a in resp.attempts:
            if a.outcome != pb.OUTCOME_SKIPPED:
                print(
                    f"{_describe(target)}: grasp {a.index + 1}: {OUTCOME[a.outcome]} ({a.detail})"
                )
        return 0 if resp.success else 1
    finally:
        channel.close()
        handle.stop(0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scgrasp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, helptext in [
        ("pick", "one pick through the pipeline, with a picture"),
        ("plan", "PlanGrasps on the executor's frame (no execution), with a picture"),
        ("oracle-pick", "one pick with oracle grasps (checks the world)"),
    ]:
        p = sub.add_parser(name, help=helptext)
        p.add_argument("--prompt", help='what to pick, e.g. "red bowl" (default: the target)')
        p.add_argument("--layout", default="B", choices=["random", "A", "B"])
        p.add_argument("--clutter", default="normal", choices=list(CLUTTER))
        p.add_argument("--seed", type=int, default=7)
        p.add_argument("--top-k", type=int, default=5)
        p.add_argument("--objects", help="object folder in place of the procedural families")
        if name in ("pick", "plan"):
            p.add_argument("--address", help="a running orchestrator (default: embedded stack)")
            p.add_argument("--executor", help="its executor, to reset the scene")
            p.add_argument(
                "--no-completion",
                action="store_true",
                help="grasp the partial cloud (the paper's baseline)",
            )
            p.add_argument("--out", default="out", help="folder for the picture")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    return oracle_pick(args) if args.command == "oracle-pick" else pick(args)


if __name__ == "__main__":
    sys.exit(main())
