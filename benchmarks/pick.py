"""bench pick: the paper's Table 2 in simulation. Pick through the orchestrator on executor
scenes (normal and hard clutter, and the paper's layouts A and B), with and without completion,
on the same scenes: success per category and on average.

    python -m benchmarks pick [--trials-per-category 10] [--objects DIR] [--address ORCH
                               --executor EXEC] [--categories C,...] [--checkpoints DIR]
                               [--completion-only] [--out DIR]

A trial succeeds when the executed grasp holds the PROMPTED object for 5 s after the lift (or
another object the prompt describes as well: the same colour and label, e.g. two green apples).
A scene the executor cannot build at the trial's clutter level, or one whose prompted object is
hidden (under 5 % visible), is redrawn (seed + 500, + 1000).
Each scene is built twice from its seed, once per mode, so both modes see the same scene.
Each trial also records where its executed grasp sat on the prompted object, from the scene's
truth at Reset (``grasp_geometry``): the TCP's distance from the centre of mass, the approach's
tilt from straight down, the width, and the observed points between the pads.
"""

from __future__ import annotations

import argparse
import logging
import time
from collections import Counter
from pathlib import Path

import grpc
import numpy as np

from benchmarks.common import RESULTS, md_table, percentiles, write_results
from orchestrator.clients import make_channel
from scgrasp.api.v1 import executor_pb2 as epb
from scgrasp.api.v1 import executor_pb2_grpc, orchestrator_pb2_grpc
from scgrasp.api.v1 import orchestrator_pb2 as opb
from scgrasp.convert import from_cloud, from_pose, is_empty
from scgrasp.grippers import GRIPPERS
from scgrasp.objects import CATEGORIES

CLUTTER = {"normal": epb.CLUTTER_NORMAL, "hard": epb.CLUTTER_HARD}
LAYOUT_OF = {"can": "A", "box": "A", "hammer": "B", "bowl": "B", "apple": "B", "bottle": "B"}
OUTCOME = {v: k.removeprefix("OUTCOME_").lower() for k, v in epb.AttemptOutcome.items()}
BASE_SEED = 1_300_000  # the procedural test split
REDRAWS, REDRAW_STRIDE = 2, 500  # an unbuildable scene: seed + 500, + 1000 (k < 500 per category)
MIN_VISIBLE = 0.05  # a prompted object less visible than this: the scene is redrawn


def settings_for(category: str, k: int) -> tuple[str, str]:
    """(layout, clutter) of a category's k-th trial: random normal, random hard, its layout."""
    return [("random", "normal"), ("random", "hard"), (LAYOUT_OF[category], "normal")][k % 3]


def reset_scene(ex, category: str, seed: int, layout: str, clutter: str):
    """Build a trial's scene in the executor: (scene, target, scene seed, why), scene None when
    no draw worked (why says the executor's last reason). A draw is redrawn (seed + 500,
    + 1000) when the executor cannot reach the clutter band with its objects, or when the
    prompted object is hidden (below ``MIN_VISIBLE`` of it visible: layout B's apple behind
    its cereal box, say; the clutter band holds for the layout's primary target only)."""
    why = ""
    for j in range(REDRAWS + 1):
        req = epb.ResetRequest(
            seed=seed + REDRAW_STRIDE * j,
            layout=layout,
            clutter=CLUTTER[clutter],
            depth_noise=True,
        )
        if layout == "random":
            req.target_category = category
        try:
            scene = ex.Reset(req, timeout=120).scene
        except grpc.RpcError as e:
            why = e.details()
            continue
        cands = [o for o in scene.objects if o.category == category]
        target = next((o for o in cands if o.is_target), cands[0] if cands else None)
        if target is not None and target.visible_fraction < MIN_VISIBLE:
            why = f"the {category} is {target.visible_fraction:.0%} visible"
            continue
        return scene, target, req.seed, ""
    return None, None, None, why


def run_trial(
    ex,
    orch,
    category: str,
    seed: int,
    layout: str,
    clutter: str,
    completion: bool,
    timeout_s: float,
    fallback: bool = True,
) -> dict:
    row = {
        "category": category,
        "seed": seed,
        "layout": layout,
        "clutter": clutter,
        "completion": completion,
    }
    scene, target, scene_seed, why = reset_scene(ex, category, seed, layout, clutter)
    if scene is None:
        return {**row, "success": False, "outcome": "scene_unbuildable", "detail": why}
    row["scene_seed"] = scene_seed
    if target is None:
        return {**row, "success": False, "outcome": "no_target_in_scene"}
    prompt = f"{target.color_name} {target.label}"
    row.update(prompt=prompt, target=target.id, visible_fraction=target.visible_fraction)
    t0 = time.perf_counter()
    mode = opb.COMPLETION_ON if completion else opb.COMPLETION_OFF
    try:
        r = orch.Pick(
            opb.PickRequest(
                prompt=prompt,
                category=category,
                options=opb.PlanOptions(completion=mode, seed=seed),
                no_fallback=not fallback,
            ),
            timeout=timeout_s,
        )
    except grpc.RpcError as e:
        return {
            **row,
            "success": False,
            "outcome": f"error:{e.code().name}",
            "detail": e.details(),
            "wall_s": time.perf_counter() - t0,
        }
    tried = [a for a in r.attempts if a.outcome != epb.OUTCOME_SKIPPED]
    tried_more = [a for a in r.more_attempts if a.outcome != epb.OUTCOME_SKIPPED]
    tried_fallback = [a for a in r.fallback_attempts if a.outcome != epb.OUTCOME_SKIPPED]
    chain = tried + tried_more + tried_fallback
    final = chain[-1] if chain else None
    # the grasp the final attempt executed: each attempt list indexes its own grasp list
    executed = None
    for attempts, grasps in (
        (tried_fallback, r.fallback_grasps),
        (tried_more, r.more_grasps),
        (tried, r.plan.grasps),
    ):
        if attempts and 0 <= attempts[-1].index < len(grasps):
            executed = grasps[attempts[-1].index]
            break
    held = final.held_object_id if final else ""
    # objects the prompt describes as well as the target (same colour and label): holding one
    # of them is what was asked
    matching = {
        o.id for o in scene.objects if (o.color_name, o.label) == (target.color_name, target.label)
    }
    ok = bool(r.success and held in matching)
    outcome = OUTCOME[final.outcome] if final else "no_grasp"
    if r.success and held not in matching:
        outcome = "wrong_object"
    return {
        **row,
        "success": ok,
        "outcome": outcome,
        "detail": final.detail if final else "",
        "held": held,
        "attempts": len(tried),
        # none of the top K planned: the next ranked grasps of the same shape
        "more_grasps": len(r.more_grasps),
        "more_attempts": len(tried_more),
        # completion on, nothing on the completed shape planned: grasps on the observed points
        "fallback_grasps": len(r.fallback_grasps),
        "fallback_attempts": len(tried_fallback),
        "wall_s": time.perf_counter() - t0,
        "plan_s": r.plan.timings.seconds.get("total", float("nan")),
        "segmented_category": r.plan.category,
        **grasp_geometry(executed, target, r.plan.partial),
    }


def grasp_geometry(grasp, target, partial) -> dict:
    """Where the executed grasp sat on the prompted object, from the scene's truth at Reset:
    the TCP's distance from the object's centre of mass (a grasp far from it lets a long
    object turn out of the fingers in the hold), the approach's angle from straight down, and
    how many of the observed points lie between the pads (none: the grasp closes on a part
    only the completion put there)."""
    if grasp is None:
        return {}
    pose = from_pose(grasp.pose, "grasp.pose")
    com = from_pose(target.pose, "target.pose")[:3, 3]
    approach = pose[:3, 2]  # +Z of the TCP frame
    row = {
        "grasp_com_mm": float(np.linalg.norm(pose[:3, 3] - com) * 1000.0),
        "grasp_tilt_deg": float(np.degrees(np.arccos(np.clip(-approach[2], -1.0, 1.0)))),
        "grasp_width_mm": float(grasp.width * 1000.0),
    }
    if not is_empty(partial.points):
        seen = from_cloud(partial, "plan.partial", min_points=0).points
        local = (seen - pose[:3, 3]) @ pose[:3, :3]  # the grasp frame
        g = GRIPPERS[grasp.gripper or "franka"]
        _, fy, fz = g.finger_size
        between = (
            (np.abs(local[:, 0]) <= grasp.width / 2.0)
            & (np.abs(local[:, 1]) <= fy / 2.0)
            & (local[:, 2] <= g.finger_tip_depth)
            & (local[:, 2] >= g.finger_tip_depth - fz)
        )
        row["grasp_observed_points"] = int(between.sum())
    return row


def main(argv: list[str] | None = None) -> int:
    from services.complete.inference import RIM_USES, InferenceConfig

    rim_default = ", ".join(InferenceConfig.rim_categories)

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials-per-category", type=int, default=10)
    ap.add_argument("--categories", default=",".join(CATEGORIES))
    ap.add_argument("--objects", help="object folder in place of the procedural families")
    ap.add_argument("--address", help="a running orchestrator (default: embedded stack)")
    ap.add_argument("--executor", help="its executor")
    ap.add_argument("--seed", type=int, default=BASE_SEED)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--name", default="pick")
    ap.add_argument("--out", default=str(RESULTS))
    ap.add_argument("--checkpoints", help="the embedded complete service's checkpoint folder")
    ap.add_argument(
        "--cuboid-categories",
        help="the embedded complete service's cuboid prior categories (default: the service's, "
        "box; '': none)",
    )
    ap.add_argument(
        "--rim-categories",
        help="the embedded complete service's categories that take the segmented rim points "
        f"(default: the service's, {rim_default}; '': none)",
    )
    ap.add_argument(
        "--rim-use",
        choices=RIM_USES,
        help="the embedded complete service's use of the rim (default: the service's)",
    )
    ap.add_argument(
        "--completion-only",
        action="store_true",
        help="only the trials with completion (an A/B of checkpoints: the others do not use them)",
    )
    ap.add_argument(
        "--no-fallback",
        action="store_true",
        help="the top K grasps only (the paper's protocol): no next-ranked grasps when none "
        "of them plans, nor, with completion, grasps on the observed points",
    )
    ap.add_argument(
        "--merge",
        nargs="+",
        metavar="JSON",
        help="no trials: merge the trials of earlier runs (e.g. one per category group) into one; "
        "a later file's (category, completion) groups replace an earlier file's",
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    categories = [c for c in args.categories.split(",") if c]
    if args.merge:
        return merge(args.merge, args.name)

    stack = None
    address, executor = args.address, args.executor
    if not address:
        from orchestrator.stack import start_stack

        complete = {
            key: [c.strip() for c in value.split(",") if c.strip()]
            for key in ("cuboid_categories", "rim_categories")
            if (value := getattr(args, key)) is not None
        }
        if args.rim_use:
            complete["rim_use"] = args.rim_use
        complete = complete or None
        stack = start_stack(
            args.objects,
            checkpoints=Path(args.checkpoints) if args.checkpoints else None,
            complete=complete,
        )
        address, executor = stack.address, stack.handles["executor"].address
    ex = executor_pb2_grpc.ExecutorServiceStub(make_channel(executor))
    orch = orchestrator_pb2_grpc.OrchestratorServiceStub(make_channel(address))
    rows = []
    try:
        modes = (True,) if args.completion_only else (True, False)
        total = len(categories) * args.trials_per_category * len(modes)
        for cat in categories:
            for k in range(args.trials_per_category):
                # the category's place in CATEGORIES: a run of some categories sees the same
                # scenes as a run of all of them
                seed = args.seed + 1000 * CATEGORIES.index(cat) + k
                layout, clutter = settings_for(cat, k)
                for completion in modes:
                    row = run_trial(
                        ex,
                        orch,
                        cat,
                        seed,
                        layout,
                        clutter,
                        completion,
                        args.timeout,
                        not args.no_fallback,
                    )
                    rows.append(row)
                    print(
                        f"[{len(rows)}/{total}] {cat} {layout}/{clutter} seed {seed} "
                        f"completion={'on' if completion else 'off'}: {row['outcome']}",
                        flush=True,
                    )
    finally:
        if stack is not None:
            stack.stop()

    settings = {
        "trials_per_category": args.trials_per_category,
        "base_seed": args.seed,
        "objects": args.objects or "procedural (test split)",
        "trial_settings": "k % 3: random/normal, random/hard, paper layout/normal",
        "success": "the prompted object (or one the prompt describes as well: same colour and "
        "label) held 5 s after the lift",
        "unbuildable_scenes": f"redrawn up to {REDRAWS} times (seed + {REDRAW_STRIDE} j)",
        "stack": "embedded" if stack else address,
        "checkpoints": args.checkpoints or "committed",
        "cuboid_categories": args.cuboid_categories
        if args.cuboid_categories is not None
        else "service default (box)",
        "rim_categories": args.rim_categories
        if args.rim_categories is not None
        else f"service default ({rim_default})",
        "rim_use": args.rim_use or "service default",
        "completion_only": args.completion_only,
        "categories": categories,
        "more": "off (--no-fallback)"
        if args.no_fallback
        else "the next ranked grasps of the same shape (the orchestrator's pick_more, 5 by "
        "default)",
        "fallback": "off (--no-fallback)"
        if args.no_fallback
        else "with completion, when no grasp on the completed shape plans: the ranked grasps "
        "on the observed points (the robot has not moved anything yet)",
    }
    data, md = summarise(rows, settings)
    path = write_results(args.name, data, md, Path(args.out))
    success = data["success_rate"]
    print(
        f"success completion {success['completion']:.3f} / no completion "
        f"{success['no_completion']:.3f} -> {path}"
    )
    return 0


def merge(paths: list[str], name: str) -> int:
    """One result from the trials of several runs: the trials of each (category, completion)
    group from the last run that has that group."""
    import json

    runs = [json.loads(Path(p).read_text()) for p in paths]
    # a later run's trials replace an earlier run's of the same (category, completion) group
    # (e.g. one category re-run with a new checkpoint)
    groups: dict[tuple[str, bool], list[dict]] = {}
    for run in runs:
        mine: dict[tuple[str, bool], list[dict]] = {}
        for r in run["trials"]:
            mine.setdefault((r["category"], bool(r["completion"])), []).append(r)
        groups.update(mine)
    rows = [r for group in groups.values() for r in group]
    settings = dict(runs[0]["settings"])
    settings["categories"] = [c for c in CATEGORIES if any(r["category"] == c for r in rows)]
    settings["merged_from"] = [
        {"file": p, "commit": run["commit"], "date": run["date"]}
        for p, run in zip(paths, runs, strict=True)
    ]
    data, md = summarise(rows, settings)
    md += (
        "\nMerged from: "
        + ", ".join(f"{p} ({r['commit'][:12]})" for p, r in zip(paths, runs, strict=True))
        + "\n"
    )
    path = write_results(name, data, md)
    print(f"success {data['success_rate']} -> {path}")
    return 0


def summarise(rows: list[dict], settings: dict) -> tuple[dict, str]:
    """(the JSON record, its Markdown) of a list of trials."""
    categories = settings["categories"]
    trials_per_category = settings["trials_per_category"]

    def rate(rs):
        rs = [r for r in rs if r["outcome"] != "scene_unbuildable"]
        return float(np.mean([r["success"] for r in rs])) if rs else float("nan")

    per_cat = {
        c: {
            "completion": rate([r for r in rows if r["category"] == c and r["completion"]]),
            "no_completion": rate([r for r in rows if r["category"] == c and not r["completion"]]),
        }
        for c in categories
    }
    success = {
        m: float(np.mean([per_cat[c][m] for c in categories]))
        for m in ("completion", "no_completion")
    }
    by_setting = {}
    for layout, clutter in {(r["layout"], r["clutter"]) for r in rows}:
        sel = [r for r in rows if (r["layout"], r["clutter"]) == (layout, clutter)]
        by_setting[f"{layout}/{clutter}"] = {
            "completion": rate([r for r in sel if r["completion"]]),
            "no_completion": rate([r for r in sel if not r["completion"]]),
        }
    data = {
        "settings": settings,
        "success_rate": success,
        "per_category": per_cat,
        "per_setting": by_setting,
        "trials_per_category": trials_per_category,
        "outcomes": {
            m: dict(Counter(r["outcome"] for r in rows if r["completion"] == (m == "on")))
            for m in ("on", "off")
        },
        "plan_s": {
            m: percentiles(
                [
                    r.get("plan_s", np.nan)
                    for r in rows
                    if r["completion"] == (m == "on") and "plan_s" in r
                ]
            )
            for m in ("on", "off")
        },
        "more_used": {
            m: {
                "trials": sum(
                    1 for r in rows if r.get("more_grasps") and r["completion"] == (m == "on")
                ),
                "successes": sum(
                    1
                    for r in rows
                    if r.get("more_attempts")
                    and r["success"]
                    and not r.get("fallback_attempts")
                    and r["completion"] == (m == "on")
                ),
            }
            for m in ("on", "off")
        },
        "fallback_used": {
            "trials": sum(1 for r in rows if r.get("fallback_grasps")),
            "successes": sum(1 for r in rows if r.get("fallback_attempts") and r["success"]),
        },
        # where the executed grasps sat on the object, by outcome (median, mm; rows that
        # executed a grasp and record it)
        "grasp_com_mm_by_outcome": {
            o: float(np.median([r["grasp_com_mm"] for r in rs]))
            for o in sorted({r["outcome"] for r in rows})
            if (rs := [r for r in rows if r["outcome"] == o and "grasp_com_mm" in r])
        },
        "trials": rows,
    }
    fb, mu = data["fallback_used"], data["more_used"]
    flags = " --no-fallback" if str(settings.get("fallback", "")).startswith("off") else ""
    if settings.get("checkpoints", "committed") != "committed":
        flags += f" --checkpoints {settings['checkpoints']}"
    if settings.get("completion_only"):
        flags += " --completion-only"
    if settings.get("categories") and list(settings["categories"]) != list(CATEGORIES):
        flags += f" --categories {','.join(settings['categories'])}"
    table = md_table(
        [{"category": c, **per_cat[c]} for c in categories] + [{"category": "**mean**", **success}],
        ["category", "completion", "no_completion"],
    )
    md = f"""Pick through the orchestrator (segment -> complete -> grasp -> rank -> execute) on
simulated scenes, {trials_per_category} trials per category and mode, same scenes for both
modes. Success: the prompted object (or one the prompt describes as well) held 5 s after the
lift. Paper (real robot): 80.0% with completion, 56.7% without.

{table}

By setting: {by_setting}

Outcomes: {data["outcomes"]}

The executed grasp's distance from the object's centre of mass, median by outcome (mm):
{ {o: round(v, 1) for o, v in data["grasp_com_mm_by_outcome"].items()} }

Next-ranked grasps (none of the top K planned; {settings.get("more", "not recorded")}):
tried in {mu["on"]["trials"]} trials with completion ({mu["on"]["successes"]} succeeded with
one), {mu["off"]["trials"]} without ({mu["off"]["successes"]} succeeded).

Fallback ({settings.get("fallback", "on")}): grasps on the observed points tried in
{fb["trials"]} trials with completion, {fb["successes"]} of them succeeded.

Command: `python -m benchmarks pick --trials-per-category {trials_per_category}{flags}`
"""
    return data, md


if __name__ == "__main__":
    raise SystemExit(main())
