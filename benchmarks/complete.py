"""Complete benchmark: shape completion quality against ground truth on executor scenes, baselines,
latency per request and per-object cost by batch size.

    python -m benchmarks complete [--per-category 10] [--levels easy,normal,hard]
        [--categories apple,bottle] [--checkpoints DIR] [--objects DIR] [--threads 1]

Scenes: ``services.executor.core.Executor`` in-process, ``ResetSpec(seed, clutter=level,
target_category=cat)`` with objects from the procedural families' *test* split (never used in
training; ``--objects DIR`` uses a mesh folder), depth noise on. The target's observed points
are its pixels in the renderer's true instance mask (no segmentation here) with valid depth,
back-projected to the world. Ground truth: the target's world mesh (``ground_truth()``).

Metrics, per category and clutter level (mean over scenes):

- **Chamfer** (mm): bidirectional, ``0.5 * (mean_a min_b |a - b| + mean_b min_a |a - b|)`` with
  L2 distances, 16,384 area-weighted surface points on each side (the partial baseline uses all
  its observed points), world frame, metres -> mm.
- **F-score @ 5 mm**: 2 P R / (P + R), P = fraction of predicted points within 5 mm of the ground
  truth, R = fraction of ground-truth points within 5 mm of the prediction (same samples).
- **success**: the completion returned a valid mesh (>= 4 faces, finite vertices).

Baselines, same scenes: ``partial`` (the observed cloud itself), ``template`` (the category's
mean shape: the mean SDF of 50 training-split shapes in their upright object frame on a 41^3
grid, meshed; posed to the observation by the best of 16 upright / lying poses, each refined
by point-to-plane ICP, see ``place_template``), and
``mirror_hull`` (the observed cloud mirrored about the vertical plane perpendicular to the view
through its silhouette depth, the 95th percentile of canonical x, then the convex hull of both).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from benchmarks.common import (
    RESULTS,
    cpu_jiffies,
    md_table,
    percent,
    percentiles,
    steal_fraction,
    write_results,
)
from scgrasp.geometry import RIM_FILL_PX, backproject_pixels, mask_rim_points, pool_depth
from services.complete.data import CUT_VIEW_FRACTION

log = logging.getLogger(__name__)

LEVELS = ("easy", "normal", "hard")
POINTS = 16384
FSCORE_M = 0.005
BASE_SEED = 1_000_000
TARGETS = {
    "issue": {
        "chamfer_mm_normal": 3.0,
        "fscore_5mm_normal": 0.90,
        "success_rate": 1.0,
        "latency_ms_p50": 300.0,
        "batch16_over_batch1_per_object_cost": 1.0,
    }
}


# --------------------------------------------------------------------------- metrics


def surface_samples(mesh: trimesh.Trimesh, n: int, seed: int) -> np.ndarray:
    """(n, 3) area-weighted surface points of ``mesh`` (deterministic by seed)."""
    from services.complete.data import sample_surface

    return sample_surface(mesh, n, np.random.default_rng(seed))[0]


def chamfer_fscore(pred: np.ndarray, gt: np.ndarray, tau: float = FSCORE_M) -> tuple[float, float]:
    """(Chamfer mm as in the module docstring, F-score at ``tau`` metres) of two point sets."""
    from scipy.spatial import cKDTree

    d_pg = cKDTree(gt).query(pred)[0]
    d_gp = cKDTree(pred).query(gt)[0]
    p, r = float((d_pg < tau).mean()), float((d_gp < tau).mean())
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return float(500.0 * (d_pg.mean() + d_gp.mean())), f


def valid_mesh(v: np.ndarray, f: np.ndarray) -> bool:
    return len(f) >= 4 and len(v) >= 4 and bool(np.all(np.isfinite(v)))


def observed_points(cap, target_sid: int) -> np.ndarray:
    """(N, 3) world points of the target's valid-depth pixels in the true instance mask."""
    cam, depth = cap.frame.camera, cap.frame.depth
    v, u = np.nonzero((cap.instance_mask == target_sid) & np.isfinite(depth) & (depth > 0))
    return backproject_pixels(depth, cam.intrinsics, cam.camera_to_world, v, u)


def observed_rim(cap, target_sid: int, fill_px: float = RIM_FILL_PX) -> np.ndarray:
    """(M, 3) world points of the target's rim that the camera dropped (its true mask's pixels
    without depth within ``fill_px`` of one with it, at the nearest such depth), as the segment
    service sends them (``Instance.rim``; ``scgrasp.geometry.mask_rim_points``; the service
    also drops rim points over 1 cm from its cloud, which the bench's true-mask cloud, with no
    outliers removed, does not need); 0: none."""
    cam = cap.frame.camera
    mask = cap.instance_mask == target_sid
    return mask_rim_points(
        cap.frame.depth, mask, cam.intrinsics, cam.camera_to_world, fill_px
    ).reshape(-1, 3)


# --------------------------------------------------------------------------- baselines


def mirror_hull(points_world: np.ndarray, camera_world: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of the cloud and its mirror image about the vertical plane perpendicular to
    the view through the 95th percentile of canonical x (the silhouette depth)."""
    from services.complete.data import canonical_from_observation
    from services.complete.inference import transform

    w_can = canonical_from_observation(points_world, camera_world)
    p = transform(np.linalg.inv(w_can), points_world)
    xc = float(np.percentile(p[:, 0], 95))
    q = p.copy()
    q[:, 0] = 2 * xc - q[:, 0]
    hull = trimesh.convex.convex_hull(np.concatenate([p, q]))
    hull.apply_transform(w_can)
    return hull


@dataclass
class Template:
    """A category's mean shape in the object frame (origin at the centre of mass, upright).

    mesh: the meshed mean SDF; points / normals: (4096, 3) surface samples of it, outward;
    kind: "mean_sdf", or "medoid" when the mean SDF has no surface (thin walls of different
    sizes, e.g. bowls, average to all-positive).
    """

    mesh: trimesh.Trimesh
    points: np.ndarray
    normals: np.ndarray
    kind: str


def model_cube(completer, category: str):
    """The normalisation cube the category's model was trained with (its checkpoint's), else the
    category's default."""
    from services.complete.data import Cube

    if completer is None:
        return Cube.for_category(category)
    cfg = completer.model.cfg
    return Cube(half=float(cfg.cube_half), center=tuple(float(v) for v in cfg.cube_center))


def outside_cube(
    gt_pts: np.ndarray, obs_pts: np.ndarray, camera_position, cube, yaw: str = "camera"
) -> float:
    """Fraction of the ground-truth surface samples outside ``cube`` in the canonical frame the
    model builds from this observation (``yaw``: its ``canonical_yaw``): what no completion by
    that model can reach."""
    from services.complete.data import canonical_from_observation
    from services.complete.inference import transform

    w_c = canonical_from_observation(obs_pts, camera_position, yaw)
    return cube.outside_fraction(transform(np.linalg.inv(w_c), gt_pts))


def category_template(category: str, cube, shapes: int = 50, grid: int = 41) -> Template:
    """Mean SDF of ``shapes`` train-split shapes (``data.shape_source(category, None, "train")``,
    the training data's source) in their object frame on a ``grid``^3 lattice over
    [-h, h]^3 (h: the category's cube half-size), meshed at 0."""
    import open3d as o3d

    from services.complete.data import _o3d_scene, sample_surface, shape_source
    from services.complete.model import extract_surface

    src = shape_source(category, None, "train")
    meshes = [src(i, np.random.default_rng([0, i, 0])).mesh for i in range(shapes)]
    h = cube.half
    lin = np.linspace(-h, h, grid)
    q = np.stack(np.meshgrid(lin, lin, lin, indexing="ij"), -1).reshape(-1, 3)
    qt = o3d.core.Tensor(q.astype(np.float32))
    sdfs = np.stack(
        [_o3d_scene([m]).compute_signed_distance(qt, nsamples=3).numpy() for m in meshes]
    )
    mean = sdfs.mean(0)
    v, f = extract_surface(mean.reshape((grid,) * 3), np.full(3, -h), 2 * h / (grid - 1))
    kind = "mean_sdf"
    if len(f) == 0:
        medoid = int(np.argmin(np.abs(sdfs - mean).mean(1)))
        v, f, kind = np.asarray(meshes[medoid].vertices), np.asarray(meshes[medoid].faces), "medoid"
    mesh = trimesh.Trimesh(v, f)
    if mesh.volume < 0:
        mesh.invert()
    pts, nrm = sample_surface(mesh, 4096, np.random.default_rng(0))
    return Template(mesh, pts, nrm, kind)


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def place_template(
    template: Template, points_world: np.ndarray, camera_world: np.ndarray, seed: int
) -> trimesh.Trimesh:
    """The template posed to fit the observation (world frame): 16 candidate poses in the
    observation's canonical frame (upright at 8 yaws, lying at 8 yaws), each resting on the
    table with its front at the observed front and centred on the observed y, refined by
    point-to-plane ICP (Open3D, 3 cm correspondences); the one whose surface is closest to the
    observed points (mean distance, capped at 2 cm) wins."""
    from scipy.spatial import cKDTree

    from services.complete.data import canonical_from_observation
    from services.complete.inference import InferenceConfig, icp_correction, transform

    w_can = canonical_from_observation(points_world, camera_world)
    can_w = np.linalg.inv(w_can)
    p = transform(can_w, points_world)
    cam = transform(can_w, camera_world[None])[0]
    rng = np.random.default_rng(seed)
    p = p[rng.choice(len(p), min(len(p), 1024), replace=False)]
    loose = InferenceConfig(
        icp_max_distance_m=0.03, icp_max_translation_m=0.08, icp_max_rotation_deg=45.0
    )
    best = (np.inf, None)
    for lying in (False, True):
        for yaw in np.arange(8) * (np.pi / (8 if lying else 4)):
            r = _rot(2, yaw) @ (_rot(1, np.pi / 2) if lying else np.eye(3))
            tp, tn = template.points @ r.T, template.normals @ r.T
            shift = np.array(
                [p[:, 0].min() - tp[:, 0].min(), p[:, 1].mean() - tp[:, 1].mean(), -tp[:, 2].min()]
            )
            tp = tp + shift
            corr, _ = icp_correction(p, tp, tn, cam, loose)
            tp2 = transform(corr, tp)
            err = float(np.minimum(cKDTree(tp2).query(p)[0], 0.02).mean())
            if err < best[0]:
                m = np.eye(4)
                m[:3, :3], m[:3, 3] = r, shift
                best = (err, corr @ m)
    mesh = template.mesh.copy()
    mesh.apply_transform(w_can @ best[1])
    return mesh


# --------------------------------------------------------------------------- the run


def _mean(xs: list[float]) -> float | None:
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else None


def _png(path: Path, examples: dict, levels: list[str], categories: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [(lv, kind) for lv in levels for kind in ("input", "completion", "ground truth")]
    fig = plt.figure(figsize=(2.2 * len(cols), 2.2 * len(categories)))
    for r, cat in enumerate(categories):
        for c, (lv, kind) in enumerate(cols):
            ax = fig.add_subplot(len(categories), len(cols), r * len(cols) + c + 1, projection="3d")
            ex = examples.get((lv, cat))
            ax.set_axis_off()
            if r == 0:
                ax.set_title(f"{lv}: {kind}", fontsize=8)
            if ex is None:
                continue
            pts = ex[kind]
            if pts is None or len(pts) == 0:
                ax.text2D(0.3, 0.5, "none", transform=ax.transAxes, fontsize=7)
                continue
            ref = ex["ground truth"]
            ctr, ext = ref.mean(0), float(np.ptp(ref, 0).max()) * 0.6 + 1e-3
            pts = pts[:: max(1, len(pts) // 3000)]
            ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=0.3, c=pts[:, 2], cmap="viridis")
            for set_lim, i in ((ax.set_xlim, 0), (ax.set_ylim, 1), (ax.set_zlim, 2)):
                set_lim(ctr[i] - ext, ctr[i] + ext)
            ax.view_init(elev=25, azim=ex["azim"])
            if c % 3 == 0:
                ax.text2D(0.0, 0.9, cat, transform=ax.transAxes, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def parse_category_values(text: str) -> tuple[tuple[str, float], ...]:
    """'box=0.1,hammer=0.1' -> (("box", 0.1), ("hammer", 0.1)); '' -> ()."""
    out = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        name, sep, value = part.partition("=")
        if not sep:
            raise SystemExit(f"--refine-lr-categories: {part!r} is not category=value")
        out.append((name.strip(), float(value)))
    return tuple(out)


def bench_scenes(
    ex, level: str, category: str, count: int, order=None, skipped: list | None = None
):
    """Build the bench's scenes of one level and category in ``ex`` one after another, yielding
    each scene's seed once it is built: seed = BASE_SEED + 10,000 x the level's place in LEVELS +
    1,000 x the category's place in ``order`` (default: ``CATEGORIES``) + k, for k = 0, 1, ...
    until ``count`` scenes are built or 3 x ``count`` seeds are tried; a seed without such a
    placement is skipped (logged, and appended to ``skipped`` as {level, category, seed})."""
    from scgrasp.errors import ScgraspError
    from scgrasp.objects import CATEGORIES
    from services.executor.core import ResetSpec

    li, ci = LEVELS.index(level), list(order or CATEGORIES).index(category)
    done, k = 0, -1
    while done < count and k < 3 * count:
        k += 1
        seed = BASE_SEED + 10_000 * li + 1_000 * ci + k
        try:
            ex.reset(ResetSpec(seed, clutter=level, target_category=category))
        except ScgraspError as e:  # no such placement for this seed: the next one
            log.info("%s %s %d: skipped (%s)", level, category, seed, e)
            if skipped is not None:
                skipped.append({"level": level, "category": category, "seed": seed})
            continue
        done += 1
        yield seed


def bench_target(ex, seed: int):
    """The bench's view of the scene ``ex`` holds (built from ``seed``): (the capture, the
    target's ``ObjectInfo``, ``POINTS`` samples of its true surface, its observed points), all
    in the world frame (its dropped rim: ``observed_rim``)."""
    cap = ex.capture()
    target = next(o for o in cap.objects if o.is_target)
    gt_pts = surface_samples(ex.ground_truth().meshes[target.id], POINTS, seed)
    return cap, target, gt_pts, observed_points(cap, target.segmentation_id)


def completion_points(vertices: np.ndarray, faces: np.ndarray, seed: int) -> np.ndarray:
    """The bench's ``POINTS`` surface samples of a completed mesh (world frame)."""
    return surface_samples(trimesh.Trimesh(vertices, faces, process=False), POINTS, seed + 3)


def bench_observation(
    cap, points: np.ndarray, seed: int, hypotheses: int = 4, pool: int = 4, rim=None
):
    """The ``Observation`` the bench completes from a capture: the observed points, the camera,
    ``hypotheses`` hypotheses from ``seed``, the scene depth pooled ``pool`` x ``pool`` as the
    orchestrator sends it (0: no depth, so no free-space carving), and the dropped ``rim``
    (``observed_rim``; None: none)."""
    from services.complete.inference import Observation

    return Observation(
        points,
        cap.frame.camera.camera_to_world,
        num_hypotheses=hypotheses,
        seed=seed,
        depth=pool_depth(cap.frame.depth, pool) if pool else None,
        intrinsics=cap.frame.camera.intrinsics,
        rim=rim,
    )


def batch_cost(completer, observations: list, sizes=(1, 4, 16), rounds: int = 4) -> dict:
    """Per-object wall seconds of ``completer.complete`` at each batch size (best of ``rounds``),
    every size over the same ``max(sizes)`` observations (in batches of that size): objects
    differ in cost (a bowl's thin-wall level, an easy view's denser band), so batch 1 measured
    on other objects than batch 16 compared the objects as much as the batching. The sizes are
    interleaved, each round in the reverse order of the one before (1, 4, 16, then 16, 4, 1), so
    a host whose speed drifts during the measurement favours no size.

    Returns {"seconds_per_object": {size: best}, "rounds": [{size: seconds} per round],
    "ratio_by_round": [largest / smallest size per round]}: the rounds show how far this host
    moved while it measured."""
    n = max(sizes)
    pool = [observations[i % len(observations)] for i in range(n)]
    per_round = []
    for r in range(rounds):
        got = {}
        for b in sizes if r % 2 == 0 else sizes[::-1]:
            t0 = time.perf_counter()
            for i in range(0, n, b):
                completer.complete(pool[i : i + b])
            got[str(b)] = (time.perf_counter() - t0) / n
        per_round.append({str(b): got[str(b)] for b in sizes})
    lo, hi = str(min(sizes)), str(max(sizes))
    return {
        "seconds_per_object": {str(b): min(x[str(b)] for x in per_round) for b in sizes},
        "rounds": per_round,
        "ratio_by_round": [x[hi] / x[lo] for x in per_round],
    }


def main(argv: list[str] | None = None) -> int:
    from scgrasp.objects import CATEGORIES
    from services.complete.data import Cube
    from services.complete.inference import RIM_USES, InferenceConfig
    from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry
    from services.executor.config import ExecutorConfig
    from services.executor.core import Executor

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--per-category", type=int, default=10)
    ap.add_argument("--levels", default=",".join(LEVELS))
    ap.add_argument("--categories", default=",".join(CATEGORIES))
    ap.add_argument("--checkpoints", default=str(DEFAULT_CHECKPOINTS))
    ap.add_argument("--objects", default=None, help="a <category>/<name>.* mesh folder")
    ap.add_argument("--hypotheses", type=int, default=4)
    ap.add_argument("--ddim-steps", type=int, default=InferenceConfig().ddim_steps)
    d = InferenceConfig()
    ap.add_argument("--refine-steps", type=int, default=d.refine_steps, help="test-time refinement")
    ap.add_argument("--refine-space", default=d.refine_space, choices=["latent", "planes"])
    ap.add_argument("--refine-lr", type=float, default=d.refine_lr)
    ap.add_argument(
        "--refine-lr-categories",
        default=",".join(f"{c}={lr}" for c, lr in d.refine_lr_categories),
        help="category=lr,... : categories whose refinement lr is not --refine-lr ('' = none)",
    )
    ap.add_argument(
        "--sdf-precision",
        default=d.sdf_precision,
        choices=["auto", "float32", "bfloat16"],
        help="decoder precision for ranking and meshing (auto: bfloat16 on AMX/AVX512-BF16)",
    )
    ap.add_argument("--refine-queries", type=int, default=d.refine_queries)
    ap.add_argument(
        "--free-space-pool",
        type=int,
        default=4,
        help="send the scene depth pooled NxN (as the orchestrator) for free-space carving; 0: not",
    )
    ap.add_argument(
        "--rim-px",
        type=float,
        default=RIM_FILL_PX,
        help="each item's rim: the target mask's pixels without depth within this many px of one"
        " with it, as the segment service's rim_fill_px (0: none)",
    )
    ap.add_argument("--rim-use", default=d.rim_use, choices=RIM_USES)
    ap.add_argument("--rim-rays", type=int, default=d.rim_rays, help="rim rays in the ranking")
    ap.add_argument("--rim-ray-samples", type=int, default=d.rim_ray_samples)
    ap.add_argument(
        "--refine-rim-rays", type=int, default=d.refine_rim_rays, help="rim rays in the refinement"
    )
    ap.add_argument(
        "--rim-categories",
        default=",".join(d.rim_categories),
        help="categories whose observation takes the rim points, baselines too ('': none)",
    )
    ap.add_argument("--no-carve", action="store_true", help="no carving at all (table included)")
    ap.add_argument("--carve-guard-px", type=int, default=d.carve_guard_px)
    ap.add_argument("--carve-margin", type=float, default=d.carve_margin_m, help="metres")
    ap.add_argument(
        "--refine-scene-free",
        type=int,
        default=d.refine_scene_free,
        help="seen-empty inside points added to the refinement's probes (0: none)",
    )
    ap.add_argument(
        "--resolution", type=int, default=d.resolution, help="final grid points per axis"
    )
    ap.add_argument(
        "--thin-ratio",
        type=float,
        default=d.thin_ratio,
        help="one more grid level for shapes no deeper inside than this many cells (0: never)",
    )
    ap.add_argument("--rank-grid", type=int, default=d.rank_grid, help="seen-empty ranking grid")
    ap.add_argument(
        "--band-cap-clamps",
        type=float,
        default=d.band_cap_clamps,
        help="finer grid levels only within this many decoder clamps of the surface (0: no cap)",
    )
    ap.add_argument(
        "--no-reuse-rank-grid",
        action="store_true",
        help="evaluate the final grid's first level again after the refinement",
    )
    ap.add_argument(
        "--no-rank-prune",
        action="store_true",
        help="evaluate every hypothesis' seen-empty grid (the same choice, slower)",
    )
    ap.add_argument(
        "--seen-empty-scale",
        type=float,
        default=d.seen_empty_scale,
        help="rank hypotheses by their seen-empty volume too (0: not)",
    )
    ap.add_argument(
        "--latency-baseline",
        metavar="JSON",
        help="InferenceConfig overrides, e.g. '{\"ddim_steps\": 10}': every request is also "
        "completed with them (same model, alternating order) for a paired latency ratio",
    )
    ap.add_argument(
        "--cuboid-categories",
        default=",".join(d.cuboid_categories),
        help="categories snapped to a fitted box where the observation agrees ('': none)",
    )
    ap.add_argument("--template-shapes", type=int, default=50)
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--no-batch", action="store_true", help="skip the batch-size measurement")
    ap.add_argument(
        "--skip-incomplete",
        action="store_true",
        help="leave out checkpoints without a diffusion stage (a run still in training)",
    )
    ap.add_argument("--out", default=str(RESULTS))
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    import torch

    torch.set_num_threads(a.threads)
    levels = [s for s in a.levels.split(",") if s]
    if unknown := [lv for lv in levels if lv not in LEVELS]:
        ap.error(f"--levels: unknown {unknown}; known: {list(LEVELS)}")
    cats = [s for s in a.categories.split(",") if s]
    registry = ModelRegistry(
        a.checkpoints,
        max_loaded=len(cats),
        config=InferenceConfig(
            hypotheses=a.hypotheses,
            ddim_steps=a.ddim_steps,
            refine_steps=a.refine_steps,
            refine_space=a.refine_space,
            refine_lr=a.refine_lr,
            refine_lr_categories=parse_category_values(a.refine_lr_categories),
            refine_queries=a.refine_queries,
            carve=not a.no_carve,
            carve_guard_px=a.carve_guard_px,
            carve_margin_m=a.carve_margin,
            refine_scene_free=a.refine_scene_free,
            resolution=a.resolution,
            thin_ratio=a.thin_ratio,
            rank_grid=a.rank_grid,
            band_cap_clamps=a.band_cap_clamps,
            reuse_rank_grid=not a.no_reuse_rank_grid,
            rank_prune=not a.no_rank_prune,
            seen_empty_scale=a.seen_empty_scale,
            sdf_precision=a.sdf_precision,
            cuboid_categories=tuple(c for c in a.cuboid_categories.split(",") if c),
            rim_categories=tuple(c for c in a.rim_categories.split(",") if c),
            rim_use=a.rim_use,
            rim_rays=a.rim_rays,
            rim_ray_samples=a.rim_ray_samples,
            refine_rim_rays=a.refine_rim_rays,
        ),
    )
    have = set(registry.categories()) & set(cats)
    # one model per category for the whole run (the trainer may rewrite files meanwhile)
    completers = {c: registry.get(c) for c in sorted(have)}
    incomplete = sorted(
        c
        for c, comp in completers.items()
        if comp.mode != "diffusion"
        and comp.metadata.get("train_config", {}).get("sdf_input") != "partial"
    )
    if a.skip_incomplete:
        for c in incomplete:
            log.info("%s: checkpoint without a diffusion stage (still training?): skipped", c)
            del completers[c]
        have -= set(incomplete)
    ckpt_info = {
        c: {
            "path": str(registry.scan()[c]),
            "mode": comp.mode,
            "stages_done": list(comp.metadata.get("stages_done", [])),
            "val_chamfer_mm": comp.metadata.get("chamfer_mm"),
            "seconds": comp.metadata.get("seconds"),
        }
        for c, comp in completers.items()
    }
    paired = {}
    if a.latency_baseline:
        from services.complete.inference import Completer

        overrides = json.loads(a.latency_baseline)
        paired = {
            c: Completer(comp.model, comp.metadata, dataclasses.replace(comp.config, **overrides))
            for c, comp in completers.items()
        }
    latency_base: list[float] = []
    ex = Executor(ExecutorConfig(objects_dir=a.objects, split="test"))
    ex.warm_up()
    t_start, jiffies_start = time.perf_counter(), cpu_jiffies()
    templates = {}
    for cat in cats:
        t0 = time.perf_counter()
        templates[cat] = category_template(cat, Cube.for_category(cat), a.template_shapes)
        log.info(
            "template %s (%s): %d faces, %.1fs",
            cat,
            templates[cat].kind,
            len(templates[cat].mesh.faces),
            time.perf_counter() - t0,
        )

    rows, examples, latency, batch_obs, skipped = [], {}, [], {}, []
    # scene seeds by the level's and category's place in the full lists, so that a run on a
    # subset (--levels normal, --categories can) gets the full run's scenes
    order = [*CATEGORIES, *(c for c in cats if c not in CATEGORIES)]
    for level in levels:
        for cat in cats:
            completer = completers.get(cat)
            for seed in bench_scenes(ex, level, cat, a.per_category, order, skipped):
                cap, target, gt_pts, obs_pts = bench_target(ex, seed)
                rim = observed_rim(cap, target.segmentation_id, a.rim_px)
                # what the model sees (its category takes the rim or not), the baselines too
                seen = obs_pts
                if cat in a.rim_categories.split(","):
                    seen = np.concatenate([obs_pts, rim])
                cam = cap.frame.camera.camera_to_world
                row = {
                    "level": level,
                    "category": cat,
                    "seed": seed,
                    "object": target.name,
                    "visible_fraction": target.visible_fraction,
                    "observed_points": len(obs_pts),
                    "rim_points": len(rim),
                }
                if len(obs_pts) < 32:
                    row["note"] = "fewer than 32 observed points"
                    row["success"] = False if completer else None
                    rows.append(row)
                    continue
                row["chamfer_partial_mm"], row["fscore_partial"] = chamfer_fscore(seen, gt_pts)
                row["gt_outside_cube"] = outside_cube(
                    gt_pts,
                    seen,
                    cam[:3, 3],
                    model_cube(completer, cat),
                    completer.model.cfg.canonical_yaw if completer else "camera",
                )
                tm = place_template(templates[cat], seen, cam[:3, 3], seed)
                tp = surface_samples(tm, POINTS, seed + 1)
                row["chamfer_template_mm"], row["fscore_template"] = chamfer_fscore(tp, gt_pts)
                mh = mirror_hull(seen, cam[:3, 3])
                mp = surface_samples(mh, POINTS, seed + 2)
                row["chamfer_mirror_mm"], row["fscore_mirror"] = chamfer_fscore(mp, gt_pts)
                pred_pts = None
                if completer is not None:
                    o = bench_observation(
                        cap, obs_pts, seed, a.hypotheses, a.free_space_pool, rim=rim
                    )
                    batch_obs.setdefault(cat, []).append(o)
                    if paired and len(latency) % 2 == 1:  # the baseline first every other time
                        t0 = time.perf_counter()
                        paired[cat].complete([o])
                        latency_base.append(time.perf_counter() - t0)
                    t0 = time.perf_counter()
                    res = completer.complete([o])[0]
                    latency.append(time.perf_counter() - t0)
                    if paired and len(latency) % 2 == 1:
                        t0 = time.perf_counter()
                        paired[cat].complete([o])
                        latency_base.append(time.perf_counter() - t0)
                    row["latency_ms"] = latency[-1] * 1e3
                    row["mode"] = completer.mode
                    row["success"] = valid_mesh(res.vertices, res.faces)
                    if row["success"]:
                        pred_pts = completion_points(res.vertices, res.faces, seed)
                        row["chamfer_mm"], row["fscore_5mm"] = chamfer_fscore(pred_pts, gt_pts)
                    row["chosen_surface_error_mm"] = 1e3 * next(
                        h.surface_error_m for h in res.hypotheses if h.chosen
                    )
                    if "cuboid" in res.metadata:
                        row["cuboid"] = res.metadata["cuboid"]
                if (level, cat) not in examples:
                    rel = cam[:3, 3] - gt_pts.mean(0)
                    examples[(level, cat)] = {
                        "input": seen,
                        "completion": pred_pts,
                        "ground truth": gt_pts,
                        "azim": float(np.degrees(np.arctan2(rel[1], rel[0]))),
                    }
                rows.append(row)
                log.info(
                    "%s %s %d: pts %d cd %s (partial %.1f template %.1f mirror %.1f) load %s",
                    level,
                    cat,
                    seed,
                    len(seen),
                    f"{row['chamfer_mm']:.1f}" if "chamfer_mm" in row else "-",
                    row["chamfer_partial_mm"],
                    row["chamfer_template_mm"],
                    row["chamfer_mirror_mm"],
                    tuple(round(x, 2) for x in os.getloadavg()),
                )
    bench_s, jiffies_end = time.perf_counter() - t_start, cpu_jiffies()

    def table(key: str) -> dict:
        return {
            lv: {
                c: _mean([r.get(key) for r in rows if r["level"] == lv and r["category"] == c])
                for c in cats
            }
            for lv in levels
        }

    succ = [r["success"] for r in rows if r.get("success") is not None]
    batch = {}
    ratio = None
    if not a.no_batch and batch_obs:
        cat = max(batch_obs, key=lambda c: len(batch_obs[c]))
        batch = {
            "category": cat,
            **batch_cost(completers[cat], batch_obs[cat]),
            "loadavg": os.getloadavg(),
        }
        s = batch["seconds_per_object"]
        ratio = s["16"] / s["1"]
    modes = {c: comp.mode for c, comp in completers.items()}
    lat = percentiles([x * 1e3 for x in latency], (50, 90, 99))
    data = {
        "points": POINTS,
        "chamfer_definition": (
            "bidirectional Chamfer: 0.5 * (mean over predicted points of the L2 distance to the "
            "nearest ground-truth point + mean over ground-truth points of the L2 distance to the "
            f"nearest predicted point), {POINTS} area-weighted surface samples on each side "
            "(the partial baseline: all observed points), world frame, mm"
        ),
        "fscore_definition": "2PR/(P+R), P/R = fraction of predicted/GT points within 5 mm",
        "settings": {
            "per_category": a.per_category,
            "levels": levels,
            "categories": cats,
            "hypotheses": a.hypotheses,
            "ddim_steps": a.ddim_steps,
            "refine_steps": a.refine_steps,
            "refine_space": a.refine_space,
            "refine_lr": a.refine_lr,
            "refine_lr_categories": a.refine_lr_categories,
            "refine_queries": a.refine_queries,
            "free_space_pool": a.free_space_pool,
            "rim_px": a.rim_px,
            "rim_categories": a.rim_categories,
            "rim_use": a.rim_use,
            "rim_rays": a.rim_rays,
            "rim_ray_samples": a.rim_ray_samples,
            "refine_rim_rays": a.refine_rim_rays,
            "carve": not a.no_carve,
            "carve_guard_px": a.carve_guard_px,
            "carve_margin_m": a.carve_margin,
            "refine_scene_free": a.refine_scene_free,
            "resolution": a.resolution,
            "thin_ratio": a.thin_ratio,
            "cuboid_categories": a.cuboid_categories,
            "rank_grid": a.rank_grid,
            "band_cap_clamps": a.band_cap_clamps,
            "reuse_rank_grid": not a.no_reuse_rank_grid,
            "rank_prune": not a.no_rank_prune,
            "seen_empty_scale": a.seen_empty_scale,
            "sdf_precision": a.sdf_precision,
            "sdf_dtype": str(next(iter(completers.values())).sdf_dtype) if completers else None,
            "threads": a.threads,
            "checkpoints": a.checkpoints,
            "objects": a.objects or "procedural test split",
            "base_seed": BASE_SEED,
        },
        "template_kind": {c: t.kind for c, t in templates.items()},
        "checkpoints_found": sorted(have),
        "checkpoints_missing": sorted(set(cats) - have - set(incomplete)),
        "checkpoints_incomplete": incomplete,
        "checkpoints_skipped_incomplete": incomplete if a.skip_incomplete else [],
        "checkpoint_info": ckpt_info,
        "modes": modes,
        "chamfer_mm": table("chamfer_mm"),
        "fscore_5mm": table("fscore_5mm"),
        "success_rate": float(np.mean(succ)) if succ else None,
        "success_rate_by_level": {
            lv: _mean([float(r["success"]) for r in rows if r["level"] == lv and "mode" in r])
            for lv in levels
        },
        "views_cut_by_cube": {
            lv: {
                c: _mean(
                    [
                        float(r["gt_outside_cube"] > CUT_VIEW_FRACTION)
                        for r in rows
                        if r["level"] == lv and r["category"] == c and "gt_outside_cube" in r
                    ]
                )
                for c in cats
            }
            for lv in levels
        },
        "views_cut_by_cube_definition": (
            f"fraction of scenes with more than {CUT_VIEW_FRACTION:.0%} of the ground-truth "
            "surface samples outside the model's normalisation cube, placed as the model places "
            "it from the observation (no completion can reach those)"
        ),
        "chamfer_mm_partial_baseline": table("chamfer_partial_mm"),
        "chamfer_mm_template_baseline": table("chamfer_template_mm"),
        "chamfer_mm_mirror_hull_baseline": table("chamfer_mirror_mm"),
        "fscore_5mm_partial_baseline": table("fscore_partial"),
        "fscore_5mm_template_baseline": table("fscore_template"),
        "fscore_5mm_mirror_hull_baseline": table("fscore_mirror"),
        "latency_ms_p50": lat["p50"],
        "latency_ms_p99": lat["p99"],
        "latency_note": "in-process Completer.complete of one item with its hypotheses",
        "latency_baseline": {
            "overrides": json.loads(a.latency_baseline),
            "latency_ms_p50": percentiles([x * 1e3 for x in latency_base], (50,))["p50"],
            "latency_ms_p50_these_settings": lat["p50"],
            "median_paired_ratio": float(np.median(np.array(latency) / np.array(latency_base))),
            "note": "each request also completed with the overrides (same model, same "
            "observation, alternating which runs first): ratio = these settings / overrides",
        }
        if paired
        else None,
        "batch_cost": batch,
        "batch16_over_batch1_per_object_cost": ratio,
        "loadavg_end": os.getloadavg(),
        # the part of the machine's CPU time the hypervisor took while the scenes ran (steal)
        "host_steal_fraction": steal_fraction(jiffies_start, jiffies_end),
        "bench_seconds": bench_s,
        "targets": TARGETS,
        "skipped_scenes": skipped,
        "rows": rows,
    }
    md = [
        "Shape completion on executor scenes (procedural test split, true target mask).",
        "",
        f"Chamfer: {data['chamfer_definition']}. F@5mm: {data['fscore_definition']}.",
        "",
        f"Checkpoints: used {data['checkpoints_found']}, missing {data['checkpoints_missing']},"
        f" without a diffusion stage yet {incomplete}"
        f"{' (skipped)' if a.skip_incomplete else ''}; modes {modes}.",
        "",
    ]
    trows = []
    for lv in levels:
        for c in cats:
            sel = [r for r in rows if r["level"] == lv and r["category"] == c]
            trows.append(
                {
                    "level": lv,
                    "category": c,
                    "n": len(sel),
                    "chamfer_mm": data["chamfer_mm"][lv][c],
                    "F@5mm": data["fscore_5mm"][lv][c],
                    "partial": data["chamfer_mm_partial_baseline"][lv][c],
                    "template": data["chamfer_mm_template_baseline"][lv][c],
                    "mirror_hull": data["chamfer_mm_mirror_hull_baseline"][lv][c],
                    "success": _mean([float(r["success"]) for r in sel if "mode" in r]),
                    "cut": sum(r.get("gt_outside_cube", 0.0) > CUT_VIEW_FRACTION for r in sel),
                }
            )
    md.append(
        md_table(
            trows,
            [
                "level",
                "category",
                "n",
                "chamfer_mm",
                "F@5mm",
                "partial",
                "template",
                "mirror_hull",
                "success",
                "cut",
            ],
        )
    )
    md += [
        "",
        "(partial / template / mirror_hull: Chamfer mm of the baselines; empty: no checkpoint; "
        f"cut: scenes with more than {CUT_VIEW_FRACTION:.0%} of the ground truth outside the "
        "model's cube)",
        "",
        f"Latency per request (1 item, {a.hypotheses} hypotheses, in-process, torch "
        f"{a.threads} thread): p50 {lat['p50']:.0f} ms, p99 {lat['p99']:.0f} ms. "
        f"Per-object cost by batch size: {batch.get('seconds_per_object')} s "
        f"(ratio 16/1: {ratio}; by round: "
        f"{[round(x, 2) for x in batch.get('ratio_by_round', [])]}). "
        f"Load average at the end: {data['loadavg_end']}; the "
        f"hypervisor took {percent(data['host_steal_fraction'])} of the machine's CPU time "
        "while the scenes ran (steal).",
    ]
    if paired:
        lb = data["latency_baseline"]
        md += [
            "",
            f"Paired latency against {lb['overrides']} (same requests, alternating order): "
            f"p50 {lb['latency_ms_p50_these_settings']:.0f} ms against "
            f"{lb['latency_ms_p50']:.0f} ms, median paired ratio {lb['median_paired_ratio']:.3f}.",
        ]
    out = Path(a.out)
    write_results("complete", data, "\n".join(md), out)
    _png(out / "complete.png", examples, levels, cats)
    log.info("wrote %s", out / "complete.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
