"""The depth sensor's noise model, shared by the executor's camera (``services.executor.camera``)
and the completion's training views (``services.complete.data``, ``DataConfig.sensor``
"executor"), so that the views a checkpoint is trained on drop and perturb depth as the camera
it completes from does."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class DepthNoise:
    """D435-like depth noise. All draws come from the rng passed to ``apply``.

    Attributes:
        axial_coeff: axial sigma = axial_coeff * z^2 (1/m); 0.003 gives 1.5 mm at 0.7 m.
        axial_min: floor on the axial sigma in m.
        edge_jump: m; neighbouring depths differing by more than this (plus 2% of z) form an edge.
        edge_max_width: px; dropouts reach up to this distance from an edge, the width varying
            smoothly along the edge (a 1/16-resolution random field).
        edge_drop_prob: probability that a pixel within its local width is dropped.
        random_drop: fraction of pixels dropped independently anywhere.
        max_range: m; depths beyond it are missing.
    """

    axial_coeff: float = 0.003
    axial_min: float = 0.0003
    edge_jump: float = 0.01
    edge_max_width: float = 3.0
    edge_drop_prob: float = 0.7
    random_drop: float = 0.002
    max_range: float = 3.0

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of a (H, W) float32 metric depth image (NaN = missing stays missing)."""
        z = depth.astype(np.float64)
        h, w = z.shape
        valid = np.isfinite(z)
        zf = np.where(valid, z, 0.0)
        sigma = np.maximum(self.axial_coeff * zf**2, self.axial_min)
        noisy = zf + sigma * rng.standard_normal((h, w))
        # depth discontinuities (missing pixels next to valid ones count as edges too)
        big = np.where(valid, zf, 1e3)
        edge = np.zeros((h, w), bool)
        for axis in (0, 1):
            d = np.abs(np.diff(big, axis=axis))
            thr = self.edge_jump + 0.02 * np.minimum(
                np.take(big, range(big.shape[axis] - 1), axis=axis),
                np.take(big, range(1, big.shape[axis]), axis=axis),
            )
            jump = d > thr
            if axis == 0:
                edge[:-1] |= jump
                edge[1:] |= jump
            else:
                edge[:, :-1] |= jump
                edge[:, 1:] |= jump
        drop = rng.random((h, w)) < self.random_drop
        if edge.any():
            dist = ndimage.distance_transform_edt(~edge)
            coarse = rng.random((max(2, h // 16), max(2, w // 16)))
            width = ndimage.zoom(coarse, (h / coarse.shape[0], w / coarse.shape[1]), order=1)
            width = width[:h, :w] * self.edge_max_width
            near = dist <= width
            drop |= near & (rng.random((h, w)) < self.edge_drop_prob)
        out = noisy.astype(np.float32)
        out[~valid | drop | (noisy > self.max_range) | (noisy <= 0)] = np.nan
        return out
