"""Segment benchmark: prompted-target IoU, grounding and category accuracy per clutter level, and
latency per frame and per batch of 8, through a real segment server on a loopback port.

    python -m benchmarks segment [--scenes N] [--objects DIR] [--seed S] [--out DIR]
    python -m benchmarks.segment --train-classifier 1200  # refit category_model.pt (~20 min)
    python -m benchmarks.segment --train-labels 800       # fit label_model.pt (~16 min)

Scenes: executor scenes (``SceneBuilder``, depth noise on) cycling layout A (pringles can or
wooden block as the primary target), B (hammer, bowl, apple or bottle) and random; objects from
the procedural families' *test* split (``--objects DIR``: a mesh folder via ``open_catalog``). The
prompt is the target's label, with its colour word for generic labels ("pringles can", "wooden
block", "mallet", "navy blue water bottle", "green bowl"). Ground truth: the renderer's body ids.
Each scene is also asked for up to two objects it does not hold (``absent_prompts``): the right
answer is no instance, and ``absent_rejection`` is how often segment gives it.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np

from benchmarks.common import RESULTS, md_table, percentiles, write_results

LEVELS = ("easy", "normal", "hard")
TARGETS = {
    "issue": {
        "iou": {"easy": 0.90, "normal": 0.85, "hard": 0.80},
        "grounding": 0.95,
        "category": 0.95,
        "p50_ms": 150.0,
    }
}


def prompt_for(obj) -> str:
    """The prompt a person would type for a scene object (label, plus colour if generic)."""
    if obj.label in ("pringles can", "wooden block", "mallet"):
        return obj.label
    return f"{obj.color_name} {obj.label}"


#: Colour words of the absent-object prompts.
ABSENT_COLORS = (
    "red", "green", "blue", "yellow", "white", "black",
    "brown", "orange", "purple", "pink", "grey", "beige",
)  # fmt: skip


def absent_prompts(objects, rng: np.random.Generator) -> dict[str, str]:
    """Prompts for objects that are not in the scene, which segment should answer NOT_FOUND:
    ``other_category``: a colour an object has, with a category no object has ("red apple"
    beside a red can and no apple); ``other_colour``: a category that is there, with a colour
    word none of its objects' colours is named by nor near (Lab distance > 25 from each)."""
    from scgrasp.objects import CATEGORIES
    from services.segment.grounding import COLOR_ALIASES, COLOR_TABLE, srgb_to_lab

    out = {}
    cats = sorted({o.category for o in objects})
    missing = [c for c in CATEGORIES if c not in cats]
    if missing:
        o = objects[int(rng.integers(len(objects)))]
        out["other_category"] = f"{o.color_name} {missing[int(rng.integers(len(missing)))]}"
    cat = cats[int(rng.integers(len(cats)))]
    have = [o.color_name for o in objects if o.category == cat]
    lab = {w: srgb_to_lab(np.array(COLOR_TABLE[w])) for w in {*ABSENT_COLORS, *have}}
    far = [
        w
        for w in ABSENT_COLORS
        if not any(h in COLOR_ALIASES.get(w, (w,)) for h in have)
        and all(np.linalg.norm(lab[w] - lab[h]) > 25 for h in have)
    ]
    if far:
        out["other_colour"] = f"{far[int(rng.integers(len(far)))]} {cat}"
    return out


def _spec(i: int, level: str, seed0: int):
    from services.executor.scene import SceneSpec

    layout = ("A", "B", "random")[i % 3]
    target = {"A": (i // 3) % 2, "B": (i // 3) % 4, "random": None}[layout]
    return SceneSpec(seed0 + 1000 * LEVELS.index(level) + i, layout, level, target=target)


def _to_frame(f):
    from scgrasp.types import Camera, CameraIntrinsics, RGBDFrame

    k = f.intrinsics
    cam = Camera(CameraIntrinsics(k.width, k.height, k.fx, k.fy, k.cx, k.cy), f.cam_to_world)
    return RGBDFrame(f.rgb, f.depth.astype(np.float32), cam)


def _overlay(rgb: np.ndarray, pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    img = rgb.astype(np.float32).copy()
    img[pred] = 0.45 * img[pred] + 0.55 * np.array([40, 220, 60])
    edge = gt & ~ndimage.binary_erosion(gt, iterations=2)
    img[edge] = (255, 0, 255)
    return img.astype(np.uint8)


def run(
    n_scenes: int, objects: str | None, seed0: int, out_dir=RESULTS, kind_words: bool = True
) -> dict:
    import grpc

    from scgrasp import convert
    from scgrasp.api.v1 import segment_pb2 as pb
    from scgrasp.api.v1 import segment_pb2_grpc
    from scgrasp.objects import open_catalog
    from scgrasp.server import ServerConfig
    from scgrasp.server.runner import channel_options
    from services.executor.camera import Camera
    from services.executor.scene import SceneBuilder, SceneError, catalog_source, render_scene
    from services.executor.world import World
    from services.segment.server import SegmentConfig, start

    world, cam = World(), Camera()
    builder = SceneBuilder(world, cam, source=catalog_source(open_catalog(objects, "test")))
    config = SegmentConfig(server=ServerConfig(port=0), kind_words=kind_words)
    handle = start(config, block_until_ready=True)
    ch = grpc.insecure_channel(handle.address, options=channel_options(256 * 1024 * 1024))
    stub = segment_pb2_grpc.SegmentServiceStub(ch)
    per_level, samples, rows = {}, {}, []
    frame_ms: list[float] = []
    batch_ms: list[float] = []
    pending: list = []
    absent_recs: list[dict] = []
    skipped = 0
    for level in LEVELS:
        recs = []
        samples[level] = []
        for i in range(n_scenes):
            try:
                scene = builder.build(_spec(i, level, seed0))
            except SceneError:
                skipped += 1
                continue
            f = render_scene(cam, world, scene)
            tgt = scene.target
            prompt = prompt_for(tgt)
            item = pb.SegmentItem(frame=convert.to_frame(_to_frame(f)), prompts=[prompt])
            t = time.perf_counter()
            res = stub.Segment(pb.SegmentRequest(items=[item], with_point_cloud=True), timeout=60)
            frame_ms.append((time.perf_counter() - t) * 1e3)
            pending.append(item)
            if len(pending) == 8:
                t = time.perf_counter()
                stub.Segment(pb.SegmentRequest(items=pending, with_point_cloud=True), timeout=120)
                batch_ms.append((time.perf_counter() - t) * 1e3)
                pending = []
            # objects that are not there: no instance is the right answer (not timed)
            absent = absent_prompts(
                scene.objects, np.random.default_rng([seed0, LEVELS.index(level), i])
            )
            if absent:
                ares = stub.Segment(
                    pb.SegmentRequest(
                        items=[pb.SegmentItem(frame=item.frame, prompts=list(absent.values()))]
                    ),
                    timeout=60,
                )
                for kind, ap in zip(absent, ares.results[0].prompts, strict=True):
                    absent_recs.append(
                        {
                            "level": level,
                            "kind": kind,
                            "prompt": ap.prompt,
                            "rejected": not ap.instances,
                        }
                    )
            pr = res.results[0].prompts[0]
            gt = f.seg == tgt.body
            rec = {
                "layout": scene.spec.layout,
                "prompt": prompt,
                "category": tgt.category,
                "visible_fraction": tgt.visible_fraction,
                "iou": 0.0,
                "grounded": False,
                "category_ok": False,
                "shape_category_ok": False,
                "server_ms": res.results[0].timings.seconds["total"] * 1e3,
            }
            pred = np.zeros_like(gt)
            if pr.instances:
                inst = pr.instances[0]
                pred = convert.decode_mask(inst.mask)
                rec["iou"] = float((pred & gt).sum() / max((pred | gt).sum(), 1))
                ids, counts = np.unique(f.seg[pred], return_counts=True)
                rec["grounded"] = bool(len(ids) and ids[np.argmax(counts)] == tgt.body)
                rec["category_ok"] = inst.category == tgt.category
                shape = dict(inst.shape_category_scores)
                rec["shape_category_ok"] = bool(shape) and max(shape, key=shape.get) == tgt.category
            recs.append(rec)
            if len(samples[level]) < 4 and i % 7 == 0:
                samples[level].append((_overlay(f.rgb, pred, gt), f"{prompt} IoU {rec['iou']:.2f}"))
        iou = [r["iou"] for r in recs]
        per_level[level] = {
            "scenes": len(recs),
            "mean_iou": float(np.mean(iou)) if iou else float("nan"),
            "median_iou": float(np.median(iou)) if iou else float("nan"),
            "grounding_accuracy": float(np.mean([r["grounded"] for r in recs])) if recs else 0,
            "category_accuracy": float(np.mean([r["category_ok"] for r in recs])) if recs else 0,
            "shape_category_accuracy": float(np.mean([r["shape_category_ok"] for r in recs]))
            if recs
            else 0,
            "mean_visible_fraction": float(np.mean([r["visible_fraction"] for r in recs])),
            "by_category_iou": {
                c: float(np.mean([r["iou"] for r in recs if r["category"] == c]))
                for c in sorted({r["category"] for r in recs})
            },
            "failures": [r for r in recs if r["iou"] < 0.5][:10],
        }
        rows.append(
            {
                "level": level,
                **{k: v for k, v in per_level[level].items() if not isinstance(v, (dict, list))},
            }
        )
    handle.stop(0)
    ch.close()
    world.close()
    lat = {
        "frame_ms": percentiles(frame_ms),
        "batch8_ms": percentiles(batch_ms),
        "frames": len(frame_ms),
        "batches": len(batch_ms),
    }
    absent = absent_summary(absent_recs)
    data = {
        "settings": {
            "scenes_per_level": n_scenes,
            "objects": objects or "procedural:test",
            "seed": seed0,
            "depth_noise": True,
            "resolution": "640x480",
            "kind_words": kind_words,
        },
        **summary_keys(per_level, lat),
        "levels": per_level,
        "absent_rejection": absent,
        "absent_accepted_examples": [r for r in absent_recs if not r["rejected"]][:20],
        "latency": lat,
        "targets": TARGETS["issue"],
        "skipped_scenes": skipped,
    }
    md = [
        "Prompted-target segmentation per clutter level (IoU vs the renderer's ids).",
        "",
        md_table(
            rows,
            [
                "level",
                "scenes",
                "mean_iou",
                "median_iou",
                "grounding_accuracy",
                "category_accuracy",
                "shape_category_accuracy",
                "mean_visible_fraction",
            ],
        ),
        "",
        "category_accuracy: the category the service returns (shape classifier and the prompt's "
        "category words together); shape_category_accuracy: the shape classifier alone.",
        "",
        "Prompts for objects that are not in the scene, answered with no instance (NOT_FOUND)"
        " (rejection rate; other_category: a colour in the scene with a category that is not, "
        "other_colour: a category in the scene with a colour none of its objects has):",
        "",
        md_table(
            [{"level": lv, **v} for lv, v in absent.items()],
            ["level", "other_category", "other_colour", "all", "prompts"],
        ),
        "",
        "Latency through gRPC on loopback, 640x480, with point clouds (ms):",
        "",
        md_table(
            [{"what": "frame", **lat["frame_ms"]}, {"what": "batch of 8", **lat["batch8_ms"]}],
            ["what", "p50", "p90", "p95", "p99"],
        ),
        "",
        f"Issue targets: IoU >= {TARGETS['issue']['iou']}, grounding and category >= 0.95, "
        "frame p50 <= 150 ms.",
        "",
        "![samples](segment.png)",
    ]
    write_results("segment", data, "\n".join(md), out_dir)
    _save_png(samples, out_dir / "segment.png")
    return data


def _save_png(samples: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = max(1, max(len(v) for v in samples.values()))
    fig, axes = plt.subplots(
        len(samples), cols, figsize=(4 * cols, 3.2 * len(samples)), squeeze=False
    )
    for r, (level, items) in enumerate(samples.items()):
        for c in range(cols):
            ax = axes[r][c]
            ax.axis("off")
            if c < len(items):
                ax.imshow(items[c][0])
                ax.set_title(f"{level}: {items[c][1]}", fontsize=8)
    fig.suptitle("green: predicted mask of the prompt; magenta: ground-truth outline")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def training_regions(n_scenes: int, seed0: int = 500_000) -> tuple[np.ndarray, list, list]:
    """Render ``n_scenes`` executor scenes of *train*-split procedural objects, describe every
    object's ground-truth mask and every region the segmenter itself proposes (labelled with the
    object it mostly covers, kept when IoU >= 0.5: the masks the classifiers will see in
    clutter, cut by occluders): ((N, F) features, N categories, N labels)."""
    from scgrasp.objects import open_catalog
    from services.executor.camera import Camera
    from services.executor.scene import (
        SceneBuilder,
        SceneError,
        SceneSpec,
        catalog_source,
        render_scene,
    )
    from services.executor.world import World
    from services.segment.backends import GeometricBackend, _world_points, make_proposal
    from services.segment.grounding import srgb_to_lab

    world, cam = World(), Camera()
    builder = SceneBuilder(world, cam, source=catalog_source(open_catalog(None, "train")))
    backend = GeometricBackend()
    feats, cats, labels = [], [], []
    t0 = time.monotonic()
    for i in range(n_scenes):
        if i % 25 == 0:
            print(f"scene {i}/{n_scenes}: {len(feats)} regions, {time.monotonic() - t0:.0f} s")
        layout = ("random", "A", "B", "random")[i % 4]
        spec = SceneSpec(
            seed0 + i, layout, LEVELS[(i // 4) % 3], target=(i % 2 if layout == "A" else None)
        )
        try:
            scene = builder.build(spec)
        except SceneError:
            continue
        raw = render_scene(cam, world, scene)
        fr, seg = _to_frame(raw), raw.seg
        pts, _ = _world_points(fr)
        lab = srgb_to_lab(fr.rgb)
        for o in scene.objects:
            m = seg == o.body
            if m.sum() < 60:
                continue
            p = make_proposal(fr, m, pts, lab)
            if p is not None:
                feats.append(p.features)
                cats.append(o.category)
                labels.append(o.label)
        by_body = {o.body: o for o in scene.objects}
        for p in backend.propose(fr):
            ids, counts = np.unique(seg[p.mask], return_counts=True)
            body = int(ids[np.argmax(counts)])
            if body not in by_body:
                continue
            gt = seg == body
            if (p.mask & gt).sum() / max((p.mask | gt).sum(), 1) >= 0.5:
                feats.append(p.features)
                cats.append(by_body[body].category)
                labels.append(by_body[body].label)
    world.close()
    return np.array(feats), cats, labels


def train_classifier(n_scenes: int, seed0: int = 500_000) -> dict:
    """Refit the category MLP (``category_model.pt``) on ``training_regions``."""
    from scgrasp.objects import CATEGORIES
    from services.segment.category_model import train

    feats, cats, _ = training_regions(n_scenes, seed0)
    y = np.array([CATEGORIES.index(c) for c in cats])
    return train(feats, y, hidden=32, epochs=800, weight_decay=1e-3)


def train_labels(n_scenes: int, seed0: int = 500_000) -> dict:
    """Fit the kind-of-object MLP (``label_model.pt``: one output per family label, e.g.
    "hammer/claw hammer") on ``training_regions``; grounding renormalises it over the named
    category's labels (``LabelClassifier``)."""
    from services.segment.category_model import LABEL_MODEL_PATH, train

    feats, cats, labels = training_regions(n_scenes, seed0)
    names = [f"{c}/{lbl}" for c, lbl in zip(cats, labels, strict=True)]
    classes = tuple(sorted(set(names)))
    y = np.array([classes.index(n) for n in names])
    counts = {c: names.count(c) for c in classes}
    report = train(
        feats, y, LABEL_MODEL_PATH, hidden=48, epochs=1500, weight_decay=1e-3, classes=classes
    )
    return {**report, "regions": len(y), "per_label": counts}


def absent_summary(recs: list[dict]) -> dict:
    """Rejection rate of the absent-object prompts per level (and "all"), by kind and overall."""

    def rate(rs):
        return float(np.mean([r["rejected"] for r in rs])) if rs else float("nan")

    out = {}
    for level in (*LEVELS, "all"):
        sel = [r for r in recs if level in (r["level"], "all")]
        out[level] = {
            "other_category": rate([r for r in sel if r["kind"] == "other_category"]),
            "other_colour": rate([r for r in sel if r["kind"] == "other_colour"]),
            "all": rate(sel),
            "prompts": len(sel),
        }
    return out


def summary_keys(per_level: dict, lat: dict) -> dict:
    """The headline numbers: IoU per level, accuracies over every scene, frame latency p50."""
    n = sum(v["scenes"] for v in per_level.values())
    return {
        "iou": {k: v["mean_iou"] for k, v in per_level.items()},
        "grounding_accuracy": sum(v["grounding_accuracy"] * v["scenes"] for v in per_level.values())
        / max(n, 1),
        "category_accuracy": sum(v["category_accuracy"] * v["scenes"] for v in per_level.values())
        / max(n, 1),
        "shape_category_accuracy": sum(
            v["shape_category_accuracy"] * v["scenes"] for v in per_level.values()
        )
        / max(n, 1),
        "latency_ms_p50": lat["frame_ms"]["p50"],
        "batch8_ms_p50": lat["batch8_ms"]["p50"],
    }


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=100, help="scenes per clutter level")
    ap.add_argument("--objects", help="mesh folder <category>/<name>.* instead of the families")
    ap.add_argument("--seed", type=int, default=1_000_000, help="first scene seed")
    ap.add_argument("--out", default=str(RESULTS), help="results folder")
    ap.add_argument(
        "--no-kind-words",
        action="store_true",
        help="the segment service without its label model: kind words ('claw hammer') only "
        "imply their category (an A/B of the label model)",
    )
    ap.add_argument(
        "--train-classifier",
        type=int,
        metavar="N",
        help="refit the category model on N train-split scenes and exit",
    )
    ap.add_argument(
        "--train-labels",
        type=int,
        metavar="N",
        help="fit the kind-of-object model (label_model.pt) on N train-split scenes and exit",
    )
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    if args.train_classifier:
        print(train_classifier(args.train_classifier))
        return 0
    if args.train_labels:
        print(json.dumps(train_labels(args.train_labels), indent=1))
        return 0
    data = run(args.scenes, args.objects, args.seed, Path(args.out), not args.no_kind_words)
    for level, v in data["levels"].items():
        print(
            f"{level:6s} IoU {v['mean_iou']:.3f} grounding {v['grounding_accuracy']:.3f} "
            f"category {v['category_accuracy']:.3f} ({v['scenes']} scenes)"
        )
    print("frame ms", data["latency"]["frame_ms"], "batch8 ms", data["latency"]["batch8_ms"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
