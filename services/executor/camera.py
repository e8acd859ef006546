"""A static RealSense D435i-like RGB-D camera rendered with PyBullet's TinyRenderer.

Conventions: pixel (u, v) = (column, row), origin at the top-left corner of the image; pixel
centres at (u + 0.5, v + 0.5). Camera frame is OpenCV's (x right, y down, z forward), and the
extrinsic ``cam_to_world`` is a (4, 4) camera-to-world transform (``scgrasp.geometry.look_at``).
Depth is metric z-depth in metres along the camera's +z (not the ray length).

Intrinsics choice: square pixels, fx = fy = 615 px at 640x480, cx = 320, cy = 240 (the D435i's
colour stream at 640x480 has fx ~ 615 and square pixels; its 69 deg HFOV applies to the 16:9
1920x1080 mode, and fitting HFOV = 69 deg at 4:3 would need non-square pixels). FOV:
55.0 deg horizontal x 42.6 deg vertical.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet

from scgrasp.geometry import look_at
from scgrasp.sensor import DepthNoise
from scgrasp.types import CameraIntrinsics

#: Default eye and look-at point (world, m): front-top view of the workspace from +x.
DEFAULT_EYE: tuple[float, float, float] = (1.15, 0.0, 0.55)
DEFAULT_TARGET: tuple[float, float, float] = (0.52, 0.0, 0.05)


def default_extrinsics() -> np.ndarray:
    """(4, 4) camera-to-world pose: eye ``DEFAULT_EYE`` looking at ``DEFAULT_TARGET``."""
    return look_at(DEFAULT_EYE, DEFAULT_TARGET)


@dataclass
class Frame:
    """One RGB-D frame.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32 metric z-depth in m; NaN = missing (no return, out of range or
            dropped by the noise model).
        seg: (H, W) int32 PyBullet body id seen at each pixel; -1 for background AND the table
            (other bodies, e.g. the robot, keep their ids).
        intrinsics: the camera intrinsics.
        cam_to_world: (4, 4) OpenCV camera-to-world pose.
        noise: whether ``depth`` carries the noise model.
    """

    rgb: np.ndarray
    depth: np.ndarray
    seg: np.ndarray
    intrinsics: CameraIntrinsics
    cam_to_world: np.ndarray
    noise: bool = False


@dataclass
class Camera:
    """A static camera.

    Attributes:
        intrinsics: pinhole intrinsics.
        cam_to_world: (4, 4) OpenCV camera-to-world pose (default ``default_extrinsics()``).
        near, far: clip planes in m for the renderer (depth beyond ``far`` is missing).
        noise_model: used when ``render(..., noise=True)``.
        light_direction: world direction towards the light for TinyRenderer shading.
    """

    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    cam_to_world: np.ndarray = field(default_factory=default_extrinsics)
    near: float = 0.05
    far: float = 3.0
    noise_model: DepthNoise = field(default_factory=DepthNoise)
    light_direction: tuple[float, float, float] = (0.6, 0.3, 1.0)

    def view_matrix(self) -> list[float]:
        """PyBullet view matrix (16 floats, column-major): world -> OpenGL camera frame."""
        gl = self.cam_to_world @ np.diag([1.0, -1.0, -1.0, 1.0])
        return np.linalg.inv(gl).flatten(order="F").tolist()

    def projection_matrix(self, intrinsics: CameraIntrinsics | None = None) -> list[float]:
        """PyBullet projection matrix (16 floats, column-major) matching the intrinsics,
        principal point included."""
        k = intrinsics or self.intrinsics
        n, f = self.near, self.far
        m = np.array(
            [
                [2 * k.fx / k.width, 0.0, 1.0 - 2 * k.cx / k.width, 0.0],
                [0.0, 2 * k.fy / k.height, 2 * k.cy / k.height - 1.0, 0.0],
                [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
                [0.0, 0.0, -1.0, 0.0],
            ]
        )
        return m.flatten(order="F").tolist()

    def render(
        self,
        world,
        noise: bool = False,
        rng: np.random.Generator | None = None,
        intrinsics: CameraIntrinsics | None = None,
    ) -> Frame:
        """Render a frame of ``world`` (a ``World``; its client and table id are used).

        Args:
            world: the world to render.
            noise: apply ``noise_model`` to the depth (then ``rng`` is required).
            rng: numpy Generator for the noise draws.
            intrinsics: render at other intrinsics (e.g. ``self.intrinsics.scaled(0.25)``).

        Returns:
            the ``Frame``; ~100 ms at 640x480 on these CPUs.
        """
        k = intrinsics or self.intrinsics
        if noise and rng is None:
            raise ValueError("noise=True needs an rng")
        _, _, img, dbuf, seg = world.client.getCameraImage(
            k.width,
            k.height,
            viewMatrix=self.view_matrix(),
            projectionMatrix=self.projection_matrix(k),
            renderer=pybullet.ER_TINY_RENDERER,
            shadow=0,
            lightDirection=list(self.light_direction),
        )
        img = np.asarray(img, dtype=np.uint8).reshape(k.height, k.width, 4)
        d = np.asarray(dbuf, dtype=np.float64).reshape(k.height, k.width)
        z = self.far * self.near / (self.far - (self.far - self.near) * d)
        depth = z.astype(np.float32)
        depth[d >= 1.0 - 1e-7] = np.nan
        seg = np.asarray(seg, dtype=np.int32).reshape(k.height, k.width)
        seg = np.where(seg == world.table_id, -1, seg).astype(np.int32)
        if noise:
            depth = self.noise_model.apply(depth, rng)
        return Frame(img[..., :3].copy(), depth, seg, k, self.cam_to_world.copy(), noise)


def pixel_rays(intrinsics: CameraIntrinsics, cam_to_world: np.ndarray) -> np.ndarray:
    """(H, W, 6) world rays (origin, direction with unit camera-z component) through pixel centres,
    as Open3D's ``RaycastingScene.cast_rays`` takes them; the hit distance ``t_hit`` is then the
    z-depth."""
    k = intrinsics
    u, v = np.meshgrid(np.arange(k.width) + 0.5, np.arange(k.height) + 0.5)
    d_cam = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)
    d_world = d_cam @ cam_to_world[:3, :3].T
    origin = np.broadcast_to(cam_to_world[:3, 3], d_world.shape)
    return np.concatenate([origin, d_world], axis=-1)
