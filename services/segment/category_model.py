"""The category classifier of ``GeometricBackend``: geometric + colour features of a region's
world-frame partial cloud -> P(apple | bottle | bowl | box | can | hammer).

- ``region_features``: a fixed-length descriptor (``FEATURE_NAMES``), metres and Lab units;
- ``CategoryClassifier``: a 2-hidden-layer MLP (~6k parameters) over standardised features;
  weights in ``category_model.pt`` next to this file, loaded with ``torch.load(weights_only=True)``;
- ``rule_category_scores``: hand-built rules, the fallback when no checkpoint is there;
- ``train``: fits the MLP on feature files made by ``benchmarks/segment.py --make-training``
  from rendered executor scenes of the procedural families' *train* seed split only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scgrasp.objects.model import CATEGORIES

FEATURE_NAMES: tuple[str, ...] = (
    "height",
    "median_z",
    "bottom_z",
    "major",
    "minor",
    "aspect",
    "top_frac",
    "width_q1",
    "width_q2",
    "width_q3",
    "width_q4",
    "depth_extent",
    "pca_l1",
    "pca_l2",
    "pca_l3",
    "zhist1",
    "zhist2",
    "zhist3",
    "zhist4",
    "zhist5",
    "log_points",
    "lightness",
    "chroma",
    "lab_a",
    "lab_b",
    "height_over_major",
    "center_low_frac",
)
#: Default checkpoint path.
DEFAULT_PATH = Path(__file__).with_name("category_model.pt")
#: The label (kind of object) checkpoint.
LABEL_MODEL_PATH = Path(__file__).with_name("label_model.pt")


def region_features(points: np.ndarray, lab: np.ndarray, camera_to_world: np.ndarray) -> np.ndarray:
    """Descriptor of one region.

    Args:
        points: (N, 3) world points (m), table top at z = 0, N >= 5.
        lab: (M, 3) Lab colours of the region's pixels.
        camera_to_world: (4, 4) camera pose (gives the viewing direction).

    Returns:
        (len(FEATURE_NAMES),) float32.
    """
    p = np.asarray(points, np.float64)
    z = p[:, 2]
    h = float(np.percentile(z, 98))
    hs = max(h, 0.01)
    zmed = float(np.median(z))
    z02 = float(np.percentile(z, 2))
    xy = p[:, :2] - p[:, :2].mean(0)
    cov = xy.T @ xy / len(xy)
    _, vecs = np.linalg.eigh(cov)
    proj = xy @ vecs
    lo, hi = np.percentile(proj, [3, 97], axis=0)
    ext = hi - lo
    major, minor = float(ext.max()), float(ext.min())
    top = float(np.mean(z > h - 0.01))
    fwd = np.asarray(camera_to_world)[:3, 2][:2]
    fwd = fwd / max(np.linalg.norm(fwd), 1e-9)
    right = np.array([-fwd[1], fwd[0]])
    across = p[:, :2] @ right
    along = p[:, :2] @ fwd
    widths = []
    for k in range(4):
        sel = (z >= hs * k / 4) & (z < hs * (k + 1) / 4 + 1e-6)
        if sel.sum() >= 5:
            a, b = np.percentile(across[sel], [5, 95])
            widths.append(float(b - a))
        else:
            widths.append(0.0)
    da, db = np.percentile(along, [5, 95])
    c3 = p - p.mean(0)
    ev = np.sort(np.linalg.eigvalsh(c3.T @ c3 / len(c3)))[::-1]
    ev = np.sqrt(np.maximum(ev, 0.0))
    hist = np.histogram(np.clip(z / hs, 0, 1), bins=5, range=(0, 1))[0] / len(z)
    centre = np.linalg.norm(xy, axis=1) < 0.3 * max(major, 1e-3)
    low_c = float(np.mean(z[centre] < 0.5 * hs)) if centre.sum() >= 5 else 0.0
    med = np.median(lab, axis=0) if len(lab) else np.zeros(3)
    chroma = float(np.hypot(med[1], med[2]))
    f = [
        h,
        zmed,
        z02,
        major,
        minor,
        major / max(minor, 1e-3),
        top,
        *widths,
        float(db - da),
        *ev.tolist(),
        *hist.tolist(),
        float(np.log(len(p))),
        float(med[0]) / 100,
        chroma / 100,
        float(med[1]) / 100,
        float(med[2]) / 100,
        h / max(major, 1e-3),
        low_c,
    ]
    return np.asarray(f, np.float32)


def rule_category_scores(f: np.ndarray) -> dict[str, float]:
    """Hand-built geometric rules (fallback without a checkpoint); {category: probability}."""
    d = dict(zip(FEATURE_NAMES, f.tolist(), strict=True))
    h, major, minor = d["height"], d["major"], d["minor"]
    logit = {c: 0.0 for c in CATEGORIES}
    logit["hammer"] = 3.0 * (d["aspect"] > 3.0) + 2.0 * (h < 0.07) + 2.0 * (major > 0.18)
    logit["bowl"] = 2.0 * (h < 0.10) + 2.0 * (major > 0.10) + 3.0 * d["center_low_frac"]
    logit["apple"] = 2.0 * (0.05 < h < 0.11) + 2.0 * (major < 0.10) + 1.0 * (d["aspect"] < 1.6)
    logit["bottle"] = 2.0 * (h > 0.15) + 2.0 * (d["width_q4"] < 0.7 * max(d["width_q2"], 1e-3))
    logit["can"] = 2.0 * (h > 0.08) + 1.5 * (d["top_frac"] > 0.1) + 1.0 * (minor < 0.09)
    logit["box"] = 1.5 * (d["pca_l3"] < 0.3 * d["pca_l1"]) + 1.0 * (major > 0.04)
    v = np.array([logit[c] for c in CATEGORIES])
    e = np.exp(v - v.max())
    e /= e.sum()
    return {c: float(x) for c, x in zip(CATEGORIES, e, strict=True)}


class CategoryClassifier:
    """MLP over standardised ``region_features``.

    Args:
        state: {"mean", "std", "w1", "b1", "w2", "b2", "w3", "b3"} tensors (a ``torch.save``d
            dict), or numpy arrays.
        classes: the names of the outputs, in order (default ``CATEGORIES``).
    """

    def __init__(self, state: dict, classes: tuple[str, ...] = CATEGORIES) -> None:
        self.p = {k: np.asarray(v, dtype=np.float32) for k, v in state.items()}
        self.classes = tuple(classes)
        if len(self.classes) != len(self.p["b3"]):
            raise ValueError(f"{len(self.classes)} class names for {len(self.p['b3'])} outputs")

    @classmethod
    def load(cls, path: str | Path = DEFAULT_PATH) -> CategoryClassifier:
        import torch

        state = torch.load(str(path), map_location="cpu", weights_only=True)
        classes = tuple(state.pop("classes", CATEGORIES))
        return cls({k: v.numpy() for k, v in state.items()}, classes)

    def logits(self, f: np.ndarray) -> np.ndarray:
        """(..., C) logits of (..., F) features (numpy forward pass: no torch at inference)."""
        p = self.p
        x = (np.asarray(f, np.float32) - p["mean"]) / p["std"]
        x = np.maximum(x @ p["w1"].T + p["b1"], 0)
        x = np.maximum(x @ p["w2"].T + p["b2"], 0)
        return x @ p["w3"].T + p["b3"]

    def predict(self, f: np.ndarray) -> dict[str, float]:
        """{class: probability} of one (F,) feature vector."""
        z = self.logits(f[None])[0]
        e = np.exp(z - z.max())
        e /= e.sum()
        return {c: float(x) for c, x in zip(self.classes, e, strict=True)}


class LabelClassifier:
    """Which kind of its category an object is: P(label | features, category) over the
    procedural families' labels ("claw hammer", "club hammer", "glass bottle", ...), an MLP as
    ``CategoryClassifier`` with one output per (category, label) pair, renormalised over the
    named category's labels. Weights in ``label_model.pt`` (``benchmarks/segment.py
    --train-labels``)."""

    def __init__(self, mlp: CategoryClassifier) -> None:
        self.mlp = mlp
        self.pairs = [tuple(c.split("/", 1)) for c in mlp.classes]  # "hammer/claw hammer"

    @classmethod
    def load(cls, path: str | Path = LABEL_MODEL_PATH) -> LabelClassifier:
        return cls(CategoryClassifier.load(path))

    def labels(self, category: str) -> tuple[str, ...]:
        """The labels the model knows for ``category``."""
        return tuple(lbl for c, lbl in self.pairs if c == category)

    def predict(self, f: np.ndarray, category: str) -> dict[str, float]:
        """{label: P(label | f, category)} ({} when the model knows no label of it)."""
        p = self.mlp.predict(np.asarray(f))
        out = {lbl: p[f"{c}/{lbl}"] for c, lbl in self.pairs if c == category}
        total = sum(out.values())
        return {k: v / total for k, v in out.items()} if total > 0 else {}


def load_default() -> CategoryClassifier | None:
    """The committed checkpoint, or None (rules) when it is missing."""
    return CategoryClassifier.load(DEFAULT_PATH) if DEFAULT_PATH.exists() else None


def load_labels() -> LabelClassifier | None:
    """The committed label checkpoint, or None (grounding ignores kind words) when missing."""
    return LabelClassifier.load(LABEL_MODEL_PATH) if LABEL_MODEL_PATH.exists() else None


def train(
    features: np.ndarray,
    labels: np.ndarray,
    out: str | Path = DEFAULT_PATH,
    hidden: int = 64,
    epochs: int = 400,
    seed: int = 0,
    weight_decay: float = 1e-4,
    classes: tuple[str, ...] = CATEGORIES,
) -> dict[str, float]:
    """Fit the MLP and save it.

    Args:
        features: (N, F) float ``region_features``.
        labels: (N,) int indices into ``classes``.
        out: checkpoint path.
        hidden: hidden width.
        epochs: full-batch Adam steps.
        seed: torch seed.
        weight_decay: L2.
        classes: the output names (saved with the weights unless they are ``CATEGORIES``).

    Returns:
        {"train_accuracy", "val_accuracy"} on a 15% hold-out of the given samples.
    """
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    x = np.asarray(features, np.float32)
    y = np.asarray(labels, np.int64)
    perm = rng.permutation(len(x))
    n_val = max(1, int(0.15 * len(x)))
    val, tr = perm[:n_val], perm[n_val:]
    mean = x[tr].mean(0)
    std = x[tr].std(0) + 1e-6
    xt = torch.tensor((x - mean) / std)
    yt = torch.tensor(y)
    model = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], hidden),
        torch.nn.ReLU(),
        torch.nn.Linear(hidden, hidden),
        torch.nn.ReLU(),
        torch.nn.Linear(hidden, len(classes)),
    )
    opt = torch.optim.Adam(model.parameters(), lr=3e-3, weight_decay=weight_decay)
    tri = torch.tensor(tr)
    for _ in range(epochs):
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(model(xt[tri]), yt[tri], label_smoothing=0.05)
        loss.backward()
        opt.step()
    with torch.no_grad():
        pred = model(xt).argmax(1).numpy()
    state = {
        "mean": torch.tensor(mean),
        "std": torch.tensor(std),
        "w1": model[0].weight.detach(),
        "b1": model[0].bias.detach(),
        "w2": model[2].weight.detach(),
        "b2": model[2].bias.detach(),
        "w3": model[4].weight.detach(),
        "b3": model[4].bias.detach(),
    }
    saved: dict = {k: v.contiguous().clone() for k, v in state.items()}
    if tuple(classes) != CATEGORIES:
        saved["classes"] = list(classes)
    torch.save(saved, str(out))
    return {
        "train_accuracy": float(np.mean(pred[tr] == y[tr])),
        "val_accuracy": float(np.mean(pred[val] == y[val])),
    }
