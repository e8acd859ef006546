"""bench grasp: grasp success of the grasp service on executor scenes from ground-truth target
clouds (no segmentation, no completion), with (a) the true complete surface (2048 points sampled
on the true mesh, with normals: the upper bound) and (b) the observed partial cloud only (the
target's pixels of the noisy depth frame back-projected: the paper's no-completion baseline).
Each trial: Generate over gRPC (the scene's other pixels and the table plane for collisions) ->
the paper's ranking (40 degree cone, K = 5) -> the executor tries them until one plans.
Also: Generate latency for a 2048-point cloud, a calibration table (success by score decile of
the executed grasps), and a picture of the top grasps on a few objects.

    python -m benchmarks grasp [--trials-per-category 10] [--clutter normal] [--objects DIR]
"""

from __future__ import annotations

import argparse
import logging
import time
from collections import Counter

import grpc
import numpy as np

from benchmarks.common import RESULTS, md_table, percentiles, write_results
from scgrasp import convert
from scgrasp.api.v1 import grasp_pb2 as gpb
from scgrasp.api.v1 import grasp_pb2_grpc
from scgrasp.errors import ScgraspError
from scgrasp.objects import CATEGORIES
from scgrasp.ranking import in_cone, rank_grasps
from scgrasp.server.runner import channel_options
from scgrasp.types import Plane, PointCloud
from services.executor.config import ExecutorConfig
from services.executor.core import Executor
from services.grasp.server import GraspConfig, start
from services.grasp.train_scorer import observe

BASE_SEED = 1_000_000  # the procedural test split: never used in training
#: mode -> (target cloud, collision scene): "full" = sampled on the true meshes with normals,
#: "observed" = back-projected pixels of the noisy depth frame.
MODES = {
    "full_surface": ("full", "full"),
    "partial": ("observed", "observed"),
    "full_surface_observed_scene": ("full", "observed"),
}
log = logging.getLogger(__name__)


def compact_scene(
    scene: PointCloud, centre: np.ndarray, radius: float = 0.30, voxel: float = 0.004
) -> PointCloud:
    """What a client sends as the rest of the scene: the other pixels' points within ``radius``
    m of the target, off the table (z > 3 mm), one per ``voxel`` m cell."""
    p = scene.points
    p = p[(np.linalg.norm(p - centre, axis=1) < radius) & (p[:, 2] > 0.003)]
    _, first = np.unique(np.floor(p / voxel).astype(np.int64), axis=0, return_index=True)
    return PointCloud(p[np.sort(first)].astype(np.float32))


def generate(stub, cloud: PointCloud, scene: PointCloud, seed: int, max_grasps: int = 20):
    """(grasps, server timings, client wall seconds) of one Generate call."""
    if len(scene.points):
        scene = compact_scene(scene, cloud.points.mean(0))
    item = gpb.GenerateItem(
        object=convert.to_cloud(cloud),
        scene=convert.to_cloud(scene),
        table=convert.to_plane(Plane()),
        gripper="franka",
        max_grasps=max_grasps,
        seed=seed,
    )
    t0 = time.perf_counter()
    resp = stub.Generate(gpb.GenerateRequest(items=[item]), timeout=30)
    wall = time.perf_counter() - t0
    res = resp.results[0]
    if res.error.code:
        raise RuntimeError(res.error.message)
    grasps = [convert.from_grasp(g, "grasp") for g in res.grasps]
    return grasps, dict(res.timings.seconds), wall


def run_trial(ex: Executor, stub, category: str, seed: int, clutter: str, mode: str) -> dict:
    obs = observe(ex, category, seed, clutter)  # a fresh reset for every mode (may raise)
    target, scene_kind = MODES[mode]
    cloud = obs.full if target == "full" else obs.partial
    scene = obs.scene_true if scene_kind == "full" else obs.scene
    row = {"category": category, "seed": seed, "mode": mode, **obs.info}
    if len(cloud.points) < 10:
        row.update(success=False, outcome="no_points", grasps=0, generate_ms=0.0)
        return row
    grasps, timings, wall = generate(stub, cloud, scene, seed)
    ranked = rank_grasps(grasps, k=5)
    row.update(
        grasps=len(grasps),
        generate_ms=wall * 1e3,
        server_ms=timings.get("total", 0.0) * 1e3,
        object_points=len(cloud.points),
        ranked_scores=[g.score for g in ranked],
        ranked_in_cone=[bool(c) for c in in_cone(np.stack([g.approach for g in ranked]))]
        if ranked
        else [],
    )
    if not ranked:
        row.update(success=False, outcome="no_grasp")
        return row
    result = ex.execute(ranked, target_id=obs.target_id)
    tried = [a for a in result.attempts if a.outcome != "skipped"]
    final = tried[-1]
    row.update(
        success=bool(result.success),
        outcome=final.outcome,
        detail=final.detail,
        attempts=len(tried),
        executed_index=result.executed_index,
        executed_score=ranked[result.executed_index].score if result.executed_index >= 0 else None,
        executed_width=ranked[result.executed_index].width if result.executed_index >= 0 else None,
    )
    return row


def latency(stub, ex: Executor, n: int, seed: int) -> dict:
    """Generate latency (client wall, ms) for 2048-point true-surface clouds with and without
    the scene, over a few scenes."""
    with_scene, alone = [], []
    for k in range(n):
        obs = observe(ex, CATEGORIES[k % len(CATEGORIES)], seed + 50_000 + k)
        generate(stub, obs.full, obs.scene, k)  # warm
        for _ in range(3):
            with_scene.append(generate(stub, obs.full, obs.scene, k)[2] * 1e3)
            alone.append(
                generate(stub, obs.full, PointCloud(np.zeros((0, 3), np.float32)), k)[2] * 1e3
            )
    return {"with_scene": percentiles(with_scene), "object_only": percentiles(alone)}


def calibration(rows: list[dict], bins: int = 10) -> list[dict]:
    """Success rate of the executed grasps by decile of their score."""
    ex = [r for r in rows if r.get("executed_score") is not None]
    if not ex:
        return []
    s = np.array([r["executed_score"] for r in ex])
    y = np.array([r["success"] for r in ex], dtype=float)
    out = []
    for part in np.array_split(np.argsort(s, kind="stable"), min(bins, len(s))):
        out.append(
            {
                "score_lo": float(s[part].min()),
                "score_hi": float(s[part].max()),
                "score_mean": float(s[part].mean()),
                "success_rate": float(y[part].mean()),
                "n": len(part),
            }
        )
    return out


def picture(stub, ex: Executor, seed: int, path) -> None:
    """A PNG of the top-5 ranked grasps on one object per category (true surface)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from scgrasp.grippers import FRANKA

    fig = plt.figure(figsize=(15, 9))
    for k, category in enumerate(CATEGORIES):
        obs = observe(ex, category, seed + 1000 * k + 1)
        grasps, _, _ = generate(stub, obs.full, obs.scene_true, seed)
        ranked = rank_grasps(grasps, k=5)
        ax = fig.add_subplot(2, 3, k + 1, projection="3d")
        p = obs.full.points
        c = p.mean(0)
        ax.scatter(*(p - c).T, s=1, c="0.6")
        near = obs.scene_true.points[np.linalg.norm(obs.scene_true.points - c, axis=1) < 0.15]
        near = near[near[:, 2] > 0.004]
        ax.scatter(*(near - c).T, s=0.3, c="tab:blue", alpha=0.3)
        for j, g in enumerate(ranked):
            _draw_gripper(ax, g, c, FRANKA, "tab:red" if j == 0 else "tab:orange")
        lim = 0.12
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_zlim(-lim, lim)
        scores = ", ".join(f"{g.score:.2f}" for g in ranked)
        ax.set_title(f"{category} ({obs.info['label']})\nscores {scores}", fontsize=9)
        ax.set_box_aspect((1, 1, 1))
    fig.suptitle("top-5 ranked grasps on the true surface (red: first); blue: other objects")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _draw_gripper(ax, g, centre, gripper, color) -> None:
    """A U-shaped gripper sketch: fingers at the grasp width, the palm, and the approach."""
    tip, length = gripper.finger_tip_depth, gripper.finger_size[2]
    w = g.width / 2 + 0.005
    local = np.array(
        [
            [w, 0, tip],
            [w, 0, tip - length],
            [-w, 0, tip - length],
            [-w, 0, tip],
            [np.nan] * 3,
            [0, 0, tip - length],
            [0, 0, tip - length - 0.05],
        ]
    )
    world = local @ g.pose[:3, :3].T + g.pose[:3, 3] - centre
    ax.plot(*world.T, color=color, lw=1.5)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials-per-category", type=int, default=10)
    ap.add_argument("--clutter", choices=["easy", "normal", "hard"], default="normal")
    ap.add_argument("--objects", help="object folder in place of the procedural families")
    ap.add_argument("--seed", type=int, default=BASE_SEED)
    ap.add_argument("--latency-scenes", type=int, default=12)
    ap.add_argument("--categories", default=",".join(CATEGORIES))
    ap.add_argument("--modes", default=",".join(MODES), help=f"any of {list(MODES)}")
    ap.add_argument("--name", default="grasp", help="results file name")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    categories = [c for c in args.categories.split(",") if c]
    modes = [m for m in args.modes.split(",") if m]

    ex = Executor(ExecutorConfig(objects_dir=args.objects))
    ex.warm_up()
    handle = start(GraspConfig(), block_until_ready=True)
    channel = grpc.insecure_channel(handle.address, options=channel_options(64 << 20))
    stub = grasp_pb2_grpc.GraspServiceStub(channel)
    rows = []
    try:
        total = len(categories) * args.trials_per_category * len(modes)
        for category in categories:
            ci = CATEGORIES.index(category)
            for k in range(args.trials_per_category):
                seed = args.seed + 1000 * ci + k
                for mode in modes:
                    for attempt in range(5):  # a scene seed that cannot be built: the next one
                        try:
                            row = run_trial(
                                ex, stub, category, seed + 100 * attempt, args.clutter, mode
                            )
                            break
                        except ScgraspError as e:
                            log.warning("seed %d: %s", seed + 100 * attempt, e)
                    rows.append(row)
                    print(
                        f"[{len(rows)}/{total}] {category} seed {seed} {mode}: {row['outcome']} "
                        f"({row.get('attempts', 0)} tried, {row['generate_ms']:.0f} ms)",
                        flush=True,
                    )
        lat = latency(stub, ex, args.latency_scenes, args.seed)
        png = RESULTS / f"{args.name}.png"
        RESULTS.mkdir(parents=True, exist_ok=True)
        picture(stub, ex, args.seed, png)
    finally:
        channel.close()
        handle.stop(0)

    def rate(mode, cat=None):
        sel = [r["success"] for r in rows if r["mode"] == mode and cat in (None, r["category"])]
        return float(np.mean(sel)) if sel else float("nan")

    per_cat = {c: {m: rate(m, c) for m in modes} for c in categories}
    success = {m: float(np.mean([per_cat[c][m] for c in categories])) for m in modes}
    calib = calibration(rows)
    data = {
        "settings": {
            "trials_per_category": args.trials_per_category,
            "clutter": args.clutter,
            "objects": args.objects or "procedural (test split)",
            "base_seed": args.seed,
            "depth_noise": True,
            "gripper": "franka",
            "ranking": "40 deg cone, K=5",
            "full_surface_points": 2048,
            "collision_scene": "back-projected non-target pixels + table plane z=0",
            "transport": "gRPC loopback (grasp service); executor in-process",
        },
        "success_rate": success,
        "per_category": per_cat,
        "trials_per_category": args.trials_per_category,
        "latency_ms_p50": lat["with_scene"]["p50"],
        "latency_ms_p99": lat["with_scene"]["p99"],
        "latency_ms": lat,
        "trial_generate_ms": {
            m: percentiles([r["generate_ms"] for r in rows if r["mode"] == m and r.get("grasps")])
            for m in modes
        },
        "outcomes": {m: dict(Counter(r["outcome"] for r in rows if r["mode"] == m)) for m in modes},
        "calibration": calib,
        "calibration_per_mode": {
            m: calibration([r for r in rows if r["mode"] == m], 5) for m in modes
        },
        "picture": png.name,
        "trials": rows,
    }
    table = md_table(
        [{"category": c, **per_cat[c], "trials": args.trials_per_category} for c in categories]
        + [
            {
                "category": "**mean**",
                **success,
                "trials": args.trials_per_category * len(categories),
            }
        ],
        ["category", *modes, "trials"],
    )
    outcomes = "; ".join(f"{m} {data['outcomes'][m]}" for m in modes)
    headline = ", ".join(f"{m} {success[m]:.3f}" for m in modes)
    cal = md_table(calib, ["score_lo", "score_hi", "score_mean", "success_rate", "n"])
    lw, lo = lat["with_scene"], lat["object_only"]
    md = f"""Grasp service on executor scenes ({args.clutter} clutter, depth noise on), ground-truth
target clouds, no segmentation or completion. Modes (target cloud / collision scene):
- **full_surface**: 2048 points sampled on the true target mesh with normals / points sampled on
  the other objects' true meshes (complete knowledge: the upper bound);
- **partial**: the target's pixels of the noisy depth frame back-projected (no completion, the
  paper's baseline) / the other pixels;
- **full_surface_observed_scene** (diagnostic): the true target surface / the other pixels.
The table plane (z = 0) is always given. Ranking: the paper's 40 degree cone, K = 5; the
executor tries them until one plans (Franka).

**success {headline}** (mean over categories, {args.trials_per_category} trials per category
and mode)

{table}

Outcomes: {outcomes}.

Generate latency (gRPC round trip, 2048-point cloud with normals, {args.latency_scenes} scenes x 3):
with the scene cloud p50 {lw["p50"]:.0f} ms, p99 {lw["p99"]:.0f} ms; object only p50
{lo["p50"]:.0f} ms, p99 {lo["p99"]:.0f} ms.

Calibration (executed grasps of all modes, by score decile):

{cal}

![top grasps]({png.name})

Command: `python -m benchmarks grasp --trials-per-category {args.trials_per_category} \
--clutter {args.clutter}`
"""
    path = write_results(args.name, data, md)
    print(f"success {headline}, latency p50 {lw['p50']:.0f} ms -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
