"""Small value types shared by every service. Arrays are numpy; shapes and units in docstrings.

Frames: world z up; camera frames are OpenCV (x right, y down, z forward); poses are (4, 4)
homogeneous transforms child-to-parent (camera_to_world maps camera points to world points).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels, no distortion; pixel (u, v) has its centre at
    (u + 0.5, v + 0.5). The defaults are a RealSense D435i colour stream at 640x480
    (square pixels, 55.0 x 42.6 degrees field of view)."""

    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 320.0
    cy: float = 240.0

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def fov_deg(self) -> tuple[float, float]:
        """(horizontal, vertical) field of view in degrees."""
        return (
            math.degrees(2 * math.atan(self.width / (2 * self.fx))),
            math.degrees(2 * math.atan(self.height / (2 * self.fy))),
        )

    def scaled(self, factor: float) -> CameraIntrinsics:
        """The same camera at ``factor`` times the resolution (e.g. 0.25 for 160x120)."""
        return CameraIntrinsics(
            round(self.width * factor),
            round(self.height * factor),
            self.fx * factor,
            self.fy * factor,
            self.cx * factor,
            self.cy * factor,
        )


@dataclass(frozen=True)
class Camera:
    """Intrinsics plus the (4, 4) camera-to-world pose (OpenCV camera frame)."""

    intrinsics: CameraIntrinsics
    camera_to_world: np.ndarray
    name: str = "camera"


@dataclass(frozen=True)
class RGBDFrame:
    """rgb (H, W, 3) uint8; depth (H, W) float32 metric z-depth in metres, NaN = missing."""

    rgb: np.ndarray
    depth: np.ndarray
    camera: Camera
    stamp_s: float = 0.0
    frame_id: str = ""


@dataclass(frozen=True)
class PointCloud:
    """points (N, 3) float32 in ``frame``; normals (N, 3) float32 or None; colors (N, 3) uint8."""

    points: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    frame: str = "world"


@dataclass(frozen=True)
class TriMesh:
    """vertices (V, 3) float32, faces (F, 3) int32, in ``frame``."""

    vertices: np.ndarray
    faces: np.ndarray
    frame: str = "world"


@dataclass(frozen=True)
class Grasp:
    """A parallel-jaw grasp in the convention of scgrasp.grippers.

    pose: (4, 4) TCP frame in ``frame`` (+Z approach, +X closing); width: opening in metres;
    score: predicted success probability in [0, 1].
    """

    pose: np.ndarray
    width: float
    score: float = 0.0
    gripper: str = "franka"
    frame: str = "world"

    @property
    def approach(self) -> np.ndarray:
        """(3,) unit approach direction (+Z of the grasp frame)."""
        return self.pose[:3, 2]


@dataclass(frozen=True)
class Plane:
    """normal (3,) unit, pointing to the free side; points p on it satisfy normal . p == offset."""

    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    offset: float = 0.0
    frame: str = "world"
