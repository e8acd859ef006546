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
    """(N, 3) float64 world points of the valid pixels of an (H, W) metric z-depth image, in
    row-major pixel order.

    Pixel centres are used: x = (u + 0.5 - cx) / fx * z (OpenCV camera frame); NaN or <= 0 depth
    is missing; ``mask`` (H, W) bool restricts the pixels.
    """
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= mask
    v, u = np.nonzero(valid)
    return backproject_pixels(depth, intrinsics, camera_to_world, v, u)


#: The reach of ``fill_mask_depth`` where the segment service fills an instance's rim points
#: (``mask_rim_points``; sent apart from its cloud, and used by the complete service only for
#: the categories it helps: ``InferenceConfig.rim_categories``). At 4 px, merged into every
#: cloud, it helped the hammers and bottles and hurt the boxes (``benchmarks/results/hammer_s35/``).
RIM_FILL_PX = 4


def fill_mask_depth(depth: np.ndarray, mask: np.ndarray, max_px: float = RIM_FILL_PX) -> np.ndarray:
    """A copy of the (H, W) z-depth image in which every pixel of ``mask`` without a depth (NaN
    or <= 0) within ``max_px`` of a mask pixel with one takes the depth of the nearest such pixel:
    the RealSense SDK's hole filling ("nearest from around"), inside one object's mask only.

    Why: the camera (a D435, and the executor's ``scgrasp.sensor.DepthNoise``) drops the depth of
    up to 3 px along depth edges, and an object's silhouette is one, so its cloud loses the rim
    that bounds it while the mask (from colour) still covers it. On the complete bench's 10 normal
    hammer scenes, filling the rim completes at 2.12 mm, F@5 0.927 against 2.43 mm, 0.891, but a
    box's rim pixels across an edge land off its faces (normal box 2.18 -> 2.54 mm), and a plane
    fitted around the nearest pixel instead spoilt the bowls' thin rims (2.23 -> 3.09 mm;
    ``benchmarks/results/hammer_s35/``), so the filled points travel apart from the cloud
    (``mask_rim_points``) and only some categories use them. SciPy's
    exact Euclidean distance transform finds the nearest pixel; only the mask's bounding box
    (grown by ``max_px``) is searched.
    """
    out = np.array(depth, dtype=depth.dtype, copy=True)
    valid = np.isfinite(depth) & (depth > 0)
    if max_px <= 0 or not (mask & ~valid).any() or not (mask & valid).any():
        return out
    from scipy import ndimage

    rr, cc = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    r = int(np.ceil(max_px))
    r0, r1 = max(int(rr[0]) - r, 0), min(int(rr[-1]) + r + 1, depth.shape[0])
    c0, c1 = max(int(cc[0]) - r, 0), min(int(cc[-1]) + r + 1, depth.shape[1])
    m, v = mask[r0:r1, c0:c1], valid[r0:r1, c0:c1]
    dist, (iy, ix) = ndimage.distance_transform_edt(~(m & v), return_indices=True)
    hole = m & ~v & (dist <= max_px)
    sub = out[r0:r1, c0:c1]
    sub[hole] = depth[r0:r1, c0:c1][iy[hole], ix[hole]]
    return out


def mask_rim_points(
    depth: np.ndarray,
    mask: np.ndarray,
    intrinsics,
    camera_to_world: np.ndarray,
    max_px: float = RIM_FILL_PX,
) -> np.ndarray:
    """(M, 3) float64 world points of the pixels of ``mask`` that have no depth but get one from
    ``fill_mask_depth`` (within ``max_px`` of a mask pixel with a depth): the object's rim that
    the camera dropped, in raster order; (0, 3) when there is none."""
    valid = np.isfinite(depth) & (depth > 0)
    filled = fill_mask_depth(depth, mask, max_px)
    v, u = np.nonzero(mask & ~valid & np.isfinite(filled) & (filled > 0))
    return backproject_pixels(filled, intrinsics, camera_to_world, v, u)


def backproject_pixels(
    depth: np.ndarray, intrinsics, camera_to_world: np.ndarray, v: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """(N, 3) float64 world points of the pixels (``v``, ``u``) (rows, columns; valid depth)."""
    z = depth[v, u].astype(np.float64)
    k = intrinsics
    cam = np.stack([(u + 0.5 - k.cx) / k.fx * z, (v + 0.5 - k.cy) / k.fy * z, z], axis=1)
    return transform_points(camera_to_world, cam)


def pixel_heights(
    depth: np.ndarray, intrinsics, camera_to_world: np.ndarray, normal, offset: float
) -> np.ndarray:
    """(H, W) float64 signed distance of each pixel's world point to the plane ``normal . p ==
    offset`` (positive on the normal's side), NaN where the depth is missing.

    Without back-projecting the image: n . (R c + t) = z (R^T n) . ((u + 0.5 - cx) / fx,
    (v + 0.5 - cy) / fy, 1) + n . t, and the dot product splits into a row term and a column
    term. On a 640 x 480 frame ~10x cheaper than ``backproject`` of every pixel, which held the
    orchestrator's GIL for ~35 ms per request (refusals under overload waited behind it).
    """
    n = np.asarray(normal, dtype=np.float64)
    a = camera_to_world[:3, :3].T @ n
    k = intrinsics
    h, w = depth.shape
    cols = a[0] * (np.arange(w) + 0.5 - k.cx) / k.fx
    rows = a[1] * (np.arange(h) + 0.5 - k.cy) / k.fy + a[2]
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float64)
    return d * (rows[:, None] + cols[None, :]) + (n @ camera_to_world[:3, 3] - offset)


def pool_depth(depth: np.ndarray, factor: int) -> np.ndarray:
    """(H // factor, W // factor) float32: the nearest valid depth of each ``factor`` x
    ``factor`` block of an (H, W) metric depth image (NaN where the block has none).

    The nearest, not the mean: free space read from the pooled image is then never claimed
    behind a surface any pixel of the block saw (conservative at silhouettes). An image smaller
    than ``factor`` is pooled by its own size (never an empty result).
    """
    d = np.asarray(depth, dtype=np.float32)
    factor = min(factor, *d.shape)
    if factor <= 1:
        return np.where(np.isfinite(d) & (d > 0), d, np.nan).astype(np.float32)
    h, w = d.shape[0] // factor, d.shape[1] // factor
    blocks = d[: h * factor, : w * factor].reshape(h, factor, w, factor)
    blocks = np.where(np.isfinite(blocks) & (blocks > 0), blocks, np.inf)
    out = blocks.min(axis=(1, 3))
    return np.where(np.isfinite(out), out, np.nan).astype(np.float32)


def observed_free(
    points: np.ndarray,
    depth: np.ndarray,
    intrinsics,
    camera_to_world: np.ndarray,
    margin: float,
    guard_px: int = 0,
) -> np.ndarray:
    """(N,) bool: which world points (N, 3) the camera saw to be empty, i.e. lie in front of the
    observed depth of their pixel by more than ``margin`` metres.

    ``depth`` (H', W') metric z-depth may be any downsampling of the camera's ``intrinsics``
    image (pixel (u', v') covers its W/W' x H/H' block, as ``pool_depth`` makes); NaN or <= 0
    is unknown. Points behind the camera, outside the image or on unknown pixels are not free.
    ``guard_px``: compare with the nearest depth within that many pixels of the point's pixel
    (a point at an object's silhouette can fall on a pixel whose centre ray just missed it).
    """
    row, col, z, inside = pixels_of(points, intrinsics, camera_to_world, depth.shape)
    free = np.zeros(len(z), dtype=bool)
    if not inside.any():
        return free
    if guard_px > 0:
        from scipy.ndimage import minimum_filter

        known = np.where(np.isfinite(depth) & (depth > 0), depth, np.inf)
        near = minimum_filter(known, size=2 * guard_px + 1, mode="nearest")
        depth = np.where(np.isfinite(near), near, np.nan)
    d = np.full(len(z), np.nan)
    d[inside] = depth[row[inside], col[inside]]
    ok = np.isfinite(d) & (d > 0)
    free[ok] = z[ok] < d[ok] - margin
    return free


def pixels_of(
    points: np.ndarray, intrinsics, camera_to_world: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(row, col, z, inside) of world points (N, 3) in an (H', W') image that may be any
    downsampling of the camera's ``intrinsics`` image: the pixel each point falls in, its
    camera z, and whether it lies in front of the camera and inside the image."""
    k = intrinsics
    cam = transform_points(np.linalg.inv(camera_to_world), np.asarray(points, dtype=np.float64))
    z = cam[:, 2]
    front = z > 1e-6
    zs = np.where(front, z, 1.0)
    hp, wp = shape
    u = ((cam[:, 0] / zs) * k.fx + k.cx) * (wp / k.width)
    v = ((cam[:, 1] / zs) * k.fy + k.cy) * (hp / k.height)
    col, row = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    inside = front & (col >= 0) & (col < wp) & (row >= 0) & (row < hp)
    return row, col, z, inside
