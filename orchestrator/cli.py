"""scgrasp command line. `scgrasp pick` runs one pick and writes a picture.

Until the segment, complete and grasp services exist, `pick` runs the executor as a real gRPC
server on a loopback port (or talks to one at --executor), builds a cluttered scene, chooses the
prompted object from the scene's ground truth and executes ORACLE grasps computed from the true
object shape and pose. The picture says so.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import grpc
import numpy as np
import trimesh

from orchestrator.picture import pick_figure
from scgrasp import convert
from scgrasp.api.v1 import executor_pb2 as pb
from scgrasp.api.v1 import executor_pb2_grpc
from scgrasp.server.runner import channel_options
from scgrasp.types import Grasp

CLUTTER = {"easy": pb.CLUTTER_EASY, "normal": pb.CLUTTER_NORMAL, "hard": pb.CLUTTER_HARD}
OUTCOME = {v: k.removeprefix("OUTCOME_").lower() for k, v in pb.AttemptOutcome.items()}


def _match(prompt: str, objects) -> pb.ObjectState:
    """The object whose colour + label shares most words with the prompt (ground truth)."""
    words = set(prompt.lower().replace("-", " ").split())

    def score(o):
        names = set(f"{o.color_name} {o.label} {o.category}".lower().replace("-", " ").split())
        return (len(words & names), o.is_target)

    live = [o for o in objects if not o.removed]
    best = max(live, key=score)
    if score(best)[0] == 0:
        raise SystemExit(
            f"no object matches {prompt!r}; the scene has: "
            f"{', '.join(f'{o.color_name} {o.label}' for o in live)}"
        )
    return best


def pick(args: argparse.Namespace) -> int:
    from services.executor.oracle import oracle_grasps

    handle = None
    address = args.executor
    if not address:
        from services.executor.config import ExecutorConfig
        from services.executor.server import start

        handle = start(ExecutorConfig(objects_dir=args.objects), block_until_ready=True)
        address = handle.address
    channel = grpc.insecure_channel(address, options=channel_options(64 << 20))
    stub = executor_pb2_grpc.ExecutorServiceStub(channel)
    try:
        t0 = time.perf_counter()
        scene = stub.Reset(
            pb.ResetRequest(
                seed=args.seed, layout=args.layout, clutter=CLUTTER[args.clutter], depth_noise=True
            ),
            timeout=120,
        ).scene
        cap = stub.Capture(pb.CaptureRequest(with_ground_truth=True), timeout=30)
        target = (
            _match(args.prompt, scene.objects)
            if args.prompt
            else next(o for o in scene.objects if o.is_target)
        )
        prompt = args.prompt or f"{target.color_name} {target.label}"
        print(
            f"scene seed {args.seed}, layout {args.layout}, {args.clutter} clutter: "
            f"{', '.join(f'{o.color_name} {o.label}' for o in scene.objects)}"
        )
        print(
            f"prompt {prompt!r} -> {target.id} ({target.color_name} {target.label}), "
            f"visible fraction {target.visible_fraction:.2f}"
        )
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
        grasps = [Grasp(p, w, s) for p, w, s in found]
        print(f"{len(grasps)} oracle grasps (true shape and pose)")
        if not grasps:
            print("no grasp found")
            return 1
        resp = stub.Execute(
            pb.ExecuteRequest(
                candidates=[convert.to_grasp(g) for g in grasps],
                target_id=target.id,
            ),
            timeout=600,
        )
        lines = [f"prompt: {prompt!r} -> {target.color_name} {target.label}"]
        for a in resp.attempts:
            if a.outcome == pb.OUTCOME_SKIPPED:
                continue
            line = (
                f"grasp {a.index + 1}: {OUTCOME[a.outcome]} ({a.detail}; plan "
                f"{a.plan_s * 1e3:.0f} ms, lifted {a.lifted_m * 100:.1f} cm)"
            )
            lines.append(line)
            print(line)
        lines.append(
            f"{'SUCCESS' if resp.success else 'FAILED'} in {time.perf_counter() - t0:.1f} s wall"
        )
        after = stub.Capture(pb.CaptureRequest(), timeout=30)
        seg = convert.from_tensor(cap.instance_mask, "instance_mask")
        out = Path(args.out) / "pick.png"
        pick_figure(
            out,
            title=f"{prompt!r}: oracle grasps (true shape; segment/complete/grasp services not "
            f"yet in the loop), {args.clutter} clutter, seed {args.seed}",
            rgb=convert.from_tensor(cap.frame.rgb, "rgb"),
            depth=convert.from_tensor(cap.frame.depth, "depth"),
            mask=seg == target.segmentation_id,
            camera=convert.from_camera(cap.frame.camera, "camera"),
            grasps=grasps,
            executed=resp.executed_index,
            outcome_lines=lines,
            after_rgb=convert.from_tensor(after.frame.rgb, "rgb"),
        )
        print(f"{'SUCCESS' if resp.success else 'FAILED'}; picture: {out}")
        return 0 if resp.success else 1
    finally:
        channel.close()
        if handle is not None:
            handle.stop(0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scgrasp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("pick", help="one pick in a simulated cluttered scene, with a picture")
    p.add_argument("--prompt", help='what to pick, e.g. "red bowl" (default: the scene target)')
    p.add_argument("--layout", default="B", choices=["random", "A", "B"])
    p.add_argument("--clutter", default="normal", choices=list(CLUTTER))
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--top-k", type=int, default=5)
    p.add_argument("--objects", help="object folder in place of the procedural families")
    p.add_argument("--executor", help="address of a running executor (default: embedded)")
    p.add_argument("--out", default="out", help="folder for pick.png")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.command == "pick":
        return pick(args)
    return 2


if __name__ == "__main__":
    sys.exit(main())
