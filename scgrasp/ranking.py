"""The paper's grasp ranking (pure functions).

Grasps whose approach (+Z of the grasp frame, world) lies within ``cone_deg`` of straight down,
i.e. approach . (0, 0, -1) >= cos(cone_deg), are preferred. Each group (inside / outside the
cone) is ordered by score, highest first (ties keep the input order); the top ``k`` are taken
from inside the cone, filled from outside it when the cone holds fewer than ``k``. The executor
tries them in that order until the motion planner succeeds.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from scgrasp.types import Grasp

CONE_DEG = 40.0
TOP_K = 5
DOWN = np.array([0.0, 0.0, -1.0])


def in_cone(approaches: np.ndarray, cone_deg: float = CONE_DEG) -> np.ndarray:
    """(M,) bool: the (M, 3) approach directions lie within ``cone_deg`` of straight down
    (a small tolerance keeps a grasp exactly on the boundary inside)."""
    a = np.asarray(approaches, dtype=float).reshape(-1, 3)
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    return a @ DOWN >= np.cos(np.radians(cone_deg)) - 1e-9


def rank_indices(
    approaches: np.ndarray, scores: np.ndarray, k: int = TOP_K, cone_deg: float = CONE_DEG
) -> np.ndarray:
    """Indices of the ranked top ``k`` of M grasps given (M, 3) approaches and (M,) scores."""
    scores = np.asarray(scores, dtype=float).reshape(-1)
    if len(scores) == 0 or k <= 0:
        return np.zeros(0, dtype=int)
    inside = in_cone(approaches, cone_deg)
    # lexsort: last key primary; stable, so equal scores keep their input order
    order = np.lexsort((-scores, ~inside))
    return order[:k]


def rank_grasps(grasps: Sequence[Grasp], k: int = TOP_K, cone_deg: float = CONE_DEG) -> list[Grasp]:
    """The ranked top ``k`` grasps: in-cone first by score, then the rest by score."""
    if not grasps:
        return []
    approaches = np.stack([g.pose[:3, 2] for g in grasps])
    scores = np.array([g.score for g in grasps])
    return [grasps[i] for i in rank_indices(approaches, scores, k, cone_deg)]
