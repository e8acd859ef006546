"""Grasp features and the success scorer (a calibrated logistic model, or a hand-weighted
fallback when no model file is given).

Features (``FEATURES``, one row per grasp; metres where lengths):
- ``align_min`` / ``align_max``: mean outward contact normal . pad direction (towards the
  pad) at the worse / better pad (1 = antipodal, <= 0 = the normal faces away);
- ``lever``: gravity's lever arm about the closing axis, |((c - tcp) x down) . x|, c the
  object's centroid (the torque the pads must resist by friction alone);
- ``com_dist``: distance from the centroid to the TCP;
- ``vertical``: approach . (0, 0, -1); ``axis_tilt``: |closing axis . z|;
- ``cover_min`` / ``cover_mean``: pad-grid coverage of the contacts;
- ``depth``: where along the pad the contacts sit (0 fingertip, 1 pad end);
- ``width``, ``margin`` (max_width - width);
- ``between``: fraction of the object's points between the pads;
- ``band_count``: points in the sparser contact band (local density);
- ``paired``: the proposal found an antipodal partner point;
- ``rel_height``: TCP height above the object's lowest point over the object's height;
- ``height``: the object's height; ``estimated``: normals were estimated (a raw cloud).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scgrasp.grippers import GripperSpec
from services.grasp.sampler import DOWN, Closed, ObjectPoints

log = logging.getLogger(__name__)

FEATURES: tuple[str, ...] = (
    "align_min",
    "align_max",
    "lever",
    "com_dist",
    "vertical",
    "axis_tilt",
    "cover_min",
    "cover_mean",
    "depth",
    "width",
    "margin",
    "between",
    "band_count",
    "paired",
    "rel_height",
    "height",
    "estimated",
)


def grasp_features(
    obj: ObjectPoints, closed: Closed, paired: np.ndarray, gripper: GripperSpec
) -> np.ndarray:
    """(M, len(FEATURES)) float64 features of the closed candidates (``paired``: (M,) bool)."""
    poses = closed.poses
    tcp, x, z = poses[:, :3, 3], poses[:, :3, 0], poses[:, :3, 2]
    rel = obj.centroid - tcp
    lever = np.abs(np.sum(np.cross(rel, DOWN) * x, axis=1))
    height = max(obj.height, 1e-3)
    cols = {
        "align_min": closed.align.min(axis=1),
        "align_max": closed.align.max(axis=1),
        "lever": lever,
        "com_dist": np.linalg.norm(rel, axis=1),
        "vertical": z @ DOWN,
        "axis_tilt": np.abs(x[:, 2]),
        "cover_min": closed.coverage.min(axis=1),
        "cover_mean": closed.coverage.mean(axis=1),
        "depth": closed.depth,
        "width": closed.widths,
        "margin": gripper.max_width - closed.widths,
        "between": closed.between,
        "band_count": closed.band_count,
        "paired": paired.astype(float),
        "rel_height": (tcp[:, 2] - obj.zmin) / height,
        "height": np.full(len(poses), height),
        "estimated": np.full(len(poses), float(obj.estimated)),
    }
    return np.stack([cols[f] for f in FEATURES], axis=1)


@dataclass(frozen=True)
class HeuristicScorer:
    """Hand weights in the spirit of the executor's oracle: antipodal quality, closeness of the
    centroid to the closing line, verticality, pad coverage. Scores in [0, 1], uncalibrated."""

    friction_cone_deg: float = 25.0
    lever_scale: float = 0.04
    weights: tuple[float, float, float, float] = (0.3, 0.3, 0.25, 0.15)
    name: str = "heuristic"

    def __call__(self, feats: np.ndarray) -> np.ndarray:
        f = dict(zip(FEATURES, feats.T, strict=True))
        c = np.cos(np.radians(self.friction_cone_deg))
        quality = np.clip((f["align_min"] - c) / (1 - c), 0.0, 1.0)
        vert = np.clip(1.0 - np.arccos(np.clip(f["vertical"], -1, 1)) / (np.pi / 2), 0.0, 1.0)
        wa, wc, wv, wp = self.weights
        return (
            wa * quality
            + wc * np.exp(-f["lever"] / self.lever_scale)
            + wv * vert
            + wp * f["cover_mean"]
        )


def expand(feats: np.ndarray) -> np.ndarray:
    """The logistic model's inputs: the features, a few products and squares, and the
    hand-weighted heuristic score (a prior the model can lean on when trials are few)."""
    f = dict(zip(FEATURES, feats.T, strict=True))
    extra = [
        HeuristicScorer()(feats),
        f["lever"] ** 2,
        f["align_min"] ** 2,
        f["vertical"] ** 2,
        f["lever"] * f["estimated"],
        f["align_min"] * f["estimated"],
        f["width"] * f["estimated"],
        f["rel_height"] ** 2,
        f["depth"] ** 2,
    ]
    return np.concatenate([feats, np.stack(extra, axis=1)], axis=1)


@dataclass(frozen=True)
class LogisticScorer:
    """p(success) = sigmoid(w . standardised(expand(features)) + b), then a monotone
    calibration map (isotonic knots) fitted on held-out trials.

    Attributes:
        mean / std: (D,) input standardisation.
        weights: (D,) coefficients; bias: intercept.
        calib_x / calib_y: increasing knots of the calibration map (empty: identity).
    """

    mean: np.ndarray
    std: np.ndarray
    weights: np.ndarray
    bias: float
    calib_x: np.ndarray
    calib_y: np.ndarray
    name: str = "logistic"

    def raw(self, feats: np.ndarray) -> np.ndarray:
        """(M,) uncalibrated probabilities."""
        z = (expand(feats) - self.mean) / self.std
        return 1.0 / (1.0 + np.exp(-(z @ self.weights + self.bias)))

    def __call__(self, feats: np.ndarray) -> np.ndarray:
        p = self.raw(feats)
        if len(self.calib_x):
            p = np.interp(p, self.calib_x, self.calib_y)
        return np.clip(p, 0.0, 1.0)

    def to_json(self) -> dict:
        return {
            "features": list(FEATURES),
            "mean": self.mean.tolist(),
            "std": self.std.tolist(),
            "weights": self.weights.tolist(),
            "bias": float(self.bias),
            "calib_x": self.calib_x.tolist(),
            "calib_y": self.calib_y.tolist(),
        }

    @classmethod
    def from_json(cls, data: dict) -> LogisticScorer:
        if tuple(data["features"]) != FEATURES:
            raise ValueError(f"scorer features {data['features']} differ from {FEATURES}")
        return cls(
            np.asarray(data["mean"]),
            np.asarray(data["std"]),
            np.asarray(data["weights"]),
            float(data["bias"]),
            np.asarray(data["calib_x"]),
            np.asarray(data["calib_y"]),
        )


def default_scorer_path() -> Path:
    """The committed scorer next to this module."""
    return Path(__file__).with_name("scorer.json")


def load_scorer(path: str | Path | None = None) -> LogisticScorer | HeuristicScorer:
    """The logistic scorer from ``path`` (default: the committed one); the heuristic when the
    default file is missing. A missing explicit path is an error."""
    p = Path(path) if path else default_scorer_path()
    if not p.exists():
        if path:
            raise FileNotFoundError(p)
        log.warning("no scorer file at %s: using the heuristic scorer", p)
        return HeuristicScorer()
    data = json.loads(p.read_text())
    scorer = LogisticScorer.from_json(data.get("model", data))
    log.info("loaded the logistic grasp scorer from %s", p)
    return scorer
