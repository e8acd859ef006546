"""Pose helpers shared by the services. Quaternions are (x, y, z, w), as in PyBullet."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def pose_matrix(position, quat_xyzw) -> np.ndarray:
    """(4, 4) homogeneous transform from a (3,) position and an (x, y, z, w) unit quaternion."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(np.asarray(quat_xyzw, dtype=float)).as_matrix()
    m[:3, 3] = np.asarray(position, dtype=float)
    return m


def matrix_to_pose(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), quaternion (4,) x, y, z, w) of a (4, 4) rigid transform."""
    return np.asarray(m[:3, 3], dtype=float).copy(), Rotation.from_matrix(m[:3, :3]).as_quat()


def transform_points(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) transform to (N, 3) points."""
    return points @ m[:3, :3].T + m[:3, 3]


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) camera-to-world pose in the OpenCV camera convention (x right, y down, z forward)."""
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, eye
    return m


def backproject(
    depth: np.ndarray, intrinsics, camera_to_world: np.ndarray, mask: np.ndarray | None = None
) -> np.ndarray:
    """(N, 3) world points of the valid pixels of an (H, W) metric z-depth image.

    Pixel centres are used: x = (u + 0.5 - cx) / fx * z (OpenCV camera frame); NaN or <= 0 depth
    is missing; ``mask`` (H, W) bool restricts the pixels.
    """
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= mask
    v, u = np.nonzero(valid)
    z = depth[v, u].astype(np.float64)
    k = intrinsics
    cam = np.stack([(u + 0.5 - k.cx) / k.fx * z, (v + 0.5 - k.cy) / k.fy * z, z], axis=1)
    return transform_points(camera_to_world, cam)
