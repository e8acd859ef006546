"""Train the grasp scorer on executor trials (labels from the physics), offline.

    python -m services.grasp.train_scorer collect --out data/grasp/trials.npz --minutes 20
    python -m services.grasp.train_scorer fit --data data/grasp/trials.npz \
        --out services/grasp/scorer.json

``collect`` builds procedural scenes of the *train* split (scene seeds < 900,000), observes the
target two ways (the true surface sampled with normals, and the noisy partial cloud of its
pixels), generates grasps with the current generator, executes one of them (the ranked best or,
half of the time, a random one, to cover the score range) and records the grasp's features and
whether the executor lifted and held the object. ``fit`` fits an L2-regularised logistic model
on the features (``scorer.expand``) and an isotonic calibration map on held-out folds.

This tool runs the executor in-process (it is not part of the service, which never imports it).

The committed ``scorer.json`` (its ``report`` has the held-out calibration by decile):

    collect --out data/grasp/trials_c.npz --seed 610000     # 102 trials (session 1)
    collect --out data/grasp/trials_d.npz --seed 620000     #  59 (session 1)
    collect --out data/grasp/trials_e.npz --seed 640000 --minutes 40 --categories hammer  # 681
    collect --out data/grasp/trials_f.npz --seed 650000 --minutes 40     # 544
    fit --data data/grasp/trials_{c,d,e,f}.npz

1,386 trials, out-of-fold AUC 0.908 (the previous model, fitted on c and d only, scored 0.874 /
0.866 on the trials of e / f it never saw). Hammers got their own run because the previous
model extrapolated wrongly where it had few trials: its score rose again past an 8 cm lever
arm about the closing axis, so grasps at a hammer's handle end, far from its centre of mass,
ranked first and dropped during the hold; the refit's score falls with the lever (synthetic
sweep over the hammer trials' features: 0.49 at 0, 0.44 at 6 cm, 0.35 at 14 cm).
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scgrasp.errors import ScgraspError
from scgrasp.types import Plane, PointCloud
from services.grasp.scorer import FEATURES, LogisticScorer, expand

log = logging.getLogger(__name__)

TRAIN_SEED_LIMIT = 900_000
CATEGORIES = ("apple", "bottle", "bowl", "box", "can", "hammer")


@dataclass(frozen=True)
class Observation:
    """One scene as the benchmark and the trainer see it (world frame, metres).

    Attributes:
        target_id: the executor's object id of the target.
        full: (2048, 3) points + normals sampled on the target's true mesh.
        partial: (P, 3) back-projected target pixels of the noisy depth frame.
        scene: (S, 3) back-projected other pixels (other objects and the table).
        scene_true: (T, 3) points sampled on the other objects' true meshes (about one per
            4 x 4 mm), the complete obstacles.
        info: category, label, visible fraction, mass of the target.
    """

    target_id: str
    full: PointCloud
    partial: PointCloud
    scene: PointCloud
    scene_true: PointCloud
    info: dict


def observe(executor, category: str, seed: int, clutter: str = "normal") -> Observation:
    """Reset the executor to a random scene with a ``category`` target and observe it."""
    import trimesh

    from scgrasp.geometry import backproject
    from services.executor.core import ResetSpec

    executor.reset(ResetSpec(seed=seed, layout="random", clutter=clutter, target_category=category))
    cap = executor.capture()
    gt = executor.ground_truth()
    target = next(o for o in cap.objects if o.is_target)
    cam = cap.frame.camera
    mask = cap.instance_mask == target.segmentation_id
    partial = backproject(cap.frame.depth, cam.intrinsics, cam.camera_to_world, mask)
    scene = backproject(cap.frame.depth, cam.intrinsics, cam.camera_to_world, ~mask)
    mesh = gt.meshes[target.id]
    pts, fidx = trimesh.sample.sample_surface(mesh, 2048, seed=seed)
    full = PointCloud(pts.astype(np.float32), mesh.face_normals[fidx].astype(np.float32))
    others = []
    for k, (oid, m) in enumerate(gt.meshes.items()):
        if oid != target.id:
            n = int(np.clip(m.area / 16e-6, 200, 8000))
            others.append(trimesh.sample.sample_surface(m, n, seed=seed + k)[0])
    scene_true = np.concatenate(others) if others else np.zeros((0, 3))
    info = {
        "category": category,
        "seed": seed,
        "label": target.label,
        "visible_fraction": float(target.visible_fraction),
        "mass": float(target.mass),
        "partial_points": len(partial),
    }
    return Observation(
        target.id,
        full,
        PointCloud(partial.astype(np.float32)),
        PointCloud(scene.astype(np.float32)),
        PointCloud(scene_true.astype(np.float32)),
        info,
    )


def collect(
    out: Path,
    minutes: float,
    base_seed: int,
    max_grasps: int = 40,
    categories: tuple[str, ...] = CATEGORIES,
) -> None:
    """Run trials until ``minutes`` pass, the target's category cycling through
    ``categories``; append rows to ``out`` (npz) as they come."""
    import torch

    from scgrasp.ranking import rank_indices
    from services.executor.config import ExecutorConfig
    from services.executor.core import Executor
    from services.grasp.core import GraspGenerator, GraspRequest

    torch.set_num_threads(1)
    ex = Executor(ExecutorConfig(split="train"))
    ex.warm_up()
    gen = GraspGenerator()
    rng = np.random.default_rng(base_seed)
    feats, labels, scores, meta = [], [], [], []
    t_end = time.time() + 60 * minutes
    k = 0
    while time.time() < t_end:
        category = categories[k % len(categories)]
        seed = base_seed + k
        if seed >= TRAIN_SEED_LIMIT:
            raise ValueError("training seeds must stay below 900,000")
        k += 1
        for mode in ("full", "partial"):
            try:
                obs = observe(ex, category, seed)
            except ScgraspError as e:  # a scene that cannot be built from this seed
                log.warning("seed %d: %s", seed, e)
                break
            cloud = obs.full if mode == "full" else obs.partial
            if len(cloud.points) < 10:
                continue
            res = gen.generate(
                GraspRequest(
                    cloud=cloud, scene=obs.scene, table=Plane(), max_grasps=max_grasps, seed=seed
                )
            )
            if not res.grasps:
                continue
            approaches = np.stack([g.approach for g in res.grasps])
            sc = np.array([g.score for g in res.grasps])
            if rng.random() < 0.5:
                order = rank_indices(approaches, sc, k=5)
            else:
                order = rng.permutation(len(res.grasps))[:5]
            result = ex.execute([res.grasps[i] for i in order], target_id=obs.target_id)
            if result.executed_index < 0:
                continue
            i = int(order[result.executed_index])
            feats.append(res.features[i])
            labels.append(bool(result.success))
            scores.append(float(sc[i]))
            meta.append(f"{category}:{seed}:{mode}")
            log.info(
                "%s seed %d %s: %s (score %.2f) - %d labels",
                category,
                seed,
                mode,
                result.success,
                sc[i],
                len(labels),
            )
        if k % 6 == 0:
            _save(out, feats, labels, scores, meta)
    _save(out, feats, labels, scores, meta)


def _save(out: Path, feats, labels, scores, meta) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        out,
        features=np.asarray(feats, dtype=float).reshape(-1, len(FEATURES)),
        labels=np.asarray(labels, dtype=bool),
        scores=np.asarray(scores, dtype=float),
        meta=np.asarray(meta),
        feature_names=np.asarray(FEATURES),
    )


def fit_logistic(
    x: np.ndarray, y: np.ndarray, l2: float = 1.0, iters: int = 50
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Newton's method on the L2-regularised log loss of standardised ``x`` (N, D), labels
    (N,) bool. Returns mean, std, weights (D,), bias."""
    mean, std = x.mean(0), x.std(0)
    std = np.where(std > 1e-9, std, 1.0)
    z = np.concatenate([(x - mean) / std, np.ones((len(x), 1))], axis=1)
    w = np.zeros(z.shape[1])
    reg = np.full(z.shape[1], l2)
    reg[-1] = 0.0
    t = y.astype(float)
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-(z @ w)))
        g = z.T @ (p - t) + reg * w
        h = (z * (p * (1 - p))[:, None]).T @ z + np.diag(reg) + 1e-9 * np.eye(len(w))
        step = np.linalg.solve(h, g)
        w -= step
        if np.abs(step).max() < 1e-8:
            break
    return mean, std, w[:-1], float(w[-1])


def isotonic(p: np.ndarray, y: np.ndarray, n_knots: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Increasing calibration knots (x, y) from predictions ``p`` and labels ``y`` (pool
    adjacent violators over quantile bins)."""
    order = np.argsort(p)
    bins = np.array_split(order, min(n_knots, max(1, len(p) // 10)))
    xs = [float(p[b].mean()) for b in bins]
    ys = [float(y[b].mean()) for b in bins]
    ws = [len(b) for b in bins]
    i = 0
    while i < len(ys) - 1:  # pool adjacent violators
        if ys[i] > ys[i + 1]:
            tot = ws[i] + ws[i + 1]
            ys[i] = (ys[i] * ws[i] + ys[i + 1] * ws[i + 1]) / tot
            xs[i] = (xs[i] * ws[i] + xs[i + 1] * ws[i + 1]) / tot
            ws[i] = tot
            del xs[i + 1], ys[i + 1], ws[i + 1]
            i = max(i - 1, 0)
        else:
            i += 1
    return np.asarray([0.0, *xs, 1.0]), np.asarray([ys[0], *ys, ys[-1]])


def fit(
    data: Path,
    out: Path,
    l2: float = 3.0,
    folds: int = 5,
    seed: int = 0,
    sources: list[Path] | None = None,
) -> dict:
    """Fit the scorer on collected trials, calibrate it on out-of-fold predictions, write JSON
    with the model and a report (success by decile of the held-out scores)."""
    d = np.load(data)
    x, y = expand(d["features"]), d["labels"].astype(bool)
    rng = np.random.default_rng(seed)
    fold = rng.integers(0, folds, len(y))
    oof = np.zeros(len(y))
    for f in range(folds):
        tr = fold != f
        mean, std, w, b = fit_logistic(x[tr], y[tr], l2)
        oof[~tr] = 1.0 / (1.0 + np.exp(-(((x[~tr] - mean) / std) @ w + b)))
    cx, cy = isotonic(oof, y)
    mean, std, w, b = fit_logistic(x, y, l2)
    model = LogisticScorer(mean, std, w, b, cx, cy)
    calibrated = np.interp(oof, cx, cy)
    deciles = []
    for part in np.array_split(np.argsort(calibrated), 10):
        if len(part):
            deciles.append(
                {
                    "score_mean": float(calibrated[part].mean()),
                    "success_rate": float(y[part].mean()),
                    "n": len(part),
                }
            )
    auc = _auc(oof, y)
    report = {
        "trials": len(y),
        "success_rate": float(y.mean()),
        "heldout_auc": auc,
        "heldout_brier": float(np.mean((calibrated - y) ** 2)),
        "heldout_deciles": deciles,
        "l2": l2,
        "data": [str(p) for p in sources or [data]],
    }
    out.write_text(json.dumps({"model": model.to_json(), "report": report}, indent=1) + "\n")
    log.info("scorer: %d trials, held-out AUC %.3f -> %s", len(y), auc, out)
    return report


def _auc(p: np.ndarray, y: np.ndarray) -> float:
    pos, neg = p[y], p[~y]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    ranks = np.argsort(np.argsort(np.concatenate([pos, neg]))) + 1
    return float((ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect", help="executor trials of the train split -> npz")
    c.add_argument("--out", type=Path, default=Path("data/grasp/trials.npz"))
    c.add_argument("--minutes", type=float, default=20.0)
    c.add_argument("--seed", type=int, default=500_000, help="first scene seed (< 900,000)")
    c.add_argument("--categories", default=",".join(CATEGORIES), help="target categories, cycled")
    f = sub.add_parser("fit", help="npz -> scorer JSON")
    f.add_argument("--data", type=Path, nargs="+", default=[Path("data/grasp/trials.npz")])
    f.add_argument("--out", type=Path, default=Path(__file__).with_name("scorer.json"))
    f.add_argument("--l2", type=float, default=3.0)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    if args.cmd == "collect":
        cats = tuple(c for c in args.categories.split(",") if c)
        unknown = sorted(set(cats) - set(CATEGORIES))
        if unknown or not cats:
            ap.error(f"--categories: unknown {unknown}; known: {list(CATEGORIES)}")
        collect(args.out, args.minutes, args.seed, categories=cats)
    else:
        data = args.data[0]
        if len(args.data) > 1:
            parts = [np.load(p) for p in args.data]
            data = Path("/tmp") / "grasp_trials_merged.npz"
            np.savez(
                data,
                **{k: np.concatenate([p[k] for p in parts]) for k in ("features", "labels")},
            )
        print(json.dumps(fit(data, args.out, args.l2, sources=args.data), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
