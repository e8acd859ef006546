"""Shared geometry helpers: back-projection, heights over a plane, depth pooling and the
observed free space."""

from __future__ import annotations

import numpy as np

from scgrasp.geometry import (
    backproject,
    backproject_pixels,
    look_at,
    observed_free,
    pixel_heights,
    pool_depth,
)
from scgrasp.types import CameraIntrinsics


def test_pixel_heights_match_the_backprojected_points():
    """The per-pixel height over a tilted plane, computed without back-projecting the image,
    equals the back-projected points' distance to it; missing depth is NaN."""
    k = CameraIntrinsics()
    cam = look_at([0.6, -0.4, 0.7], [0.0, 0.05, 0.0])
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.4, 1.2, (k.height, k.width)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.1] = np.nan
    depth[:5] = 0.0
    normal = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    h = pixel_heights(depth, k, cam, normal, 0.03)
    valid = np.isfinite(depth) & (depth > 0)
    assert np.array_equal(np.isfinite(h), valid)
    pts = backproject(depth, k, cam)
    np.testing.assert_allclose(h[valid], pts @ normal - 0.03, atol=1e-9)
    v, u = np.nonzero(valid)
    some = rng.choice(len(v), 50, replace=False)
    np.testing.assert_array_equal(backproject_pixels(depth, k, cam, v[some], u[some]), pts[some])


def test_pool_depth_keeps_the_nearest_valid_depth():
    d = np.full((4, 6), 2.0, np.float32)
    d[0, 0], d[1, 1] = 1.5, np.nan
    d[2:, 3:] = np.nan  # a block with no valid pixel
    d[2, 0] = 0.0  # zero is missing too
    p = pool_depth(d, 2)
    assert p.shape == (2, 3)
    assert p[0, 0] == 1.5 and p[1, 0] == 2.0
    assert np.isnan(p[1, 2]) and not np.isnan(p[0, 2])
    # smaller than one block: pooled by its own size, never an empty image
    tiny = pool_depth(d[:3, :2], 4)
    assert tiny.shape == (1, 1) and tiny[0, 0] == 1.5


def test_observed_free_in_front_of_a_wall_only():
    k = CameraIntrinsics()
    cam = look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], up=(0.0, 1.0, 0.0))  # looks down -z
    depth = np.full((k.height // 4, k.width // 4), 1.0, np.float32)  # the floor z = 0
    depth[:, : depth.shape[1] // 2] = np.nan  # left half unknown
    depth[:10, :] = 0.3  # a nearer surface along the top rows
    ex = cam[:3, 0]  # image +u in the world
    pts = np.array(
        [
            [0.0, 0.0, 0.5] + 0.05 * ex,  # halfway down, right half: free
            [0.0, 0.0, -0.1] + 0.05 * ex,  # below the floor: not free
            [0.0, 0.0, 0.005] + 0.05 * ex,  # within the margin: not free
            [0.0, 0.0, 0.5] - 0.05 * ex,  # unknown pixel
            [5.0, 0.0, 0.5],  # outside the image
            [0.0, 0.0, 2.0],  # behind the camera
        ]
    )
    free = observed_free(pts, depth, k, cam, margin=0.01)
    np.testing.assert_array_equal(free, [True, False, False, False, False, False])
    # the guard: a point half a pooled pixel below the nearer surface's edge (its pixel sees the
    # floor, a neighbour the nearer surface) is not claimed
    ey = cam[:3, 1]  # image +v in the world
    row10 = (10 * 4 + 2 - k.cy) / k.fy * 0.5  # camera y of the middle of pooled row 10 at z 0.5
    near_edge = np.array([[0.0, 0.0, 0.5]]) + row10 * ey + 0.05 * ex
    assert observed_free(near_edge, depth, k, cam, 0.01)[0]
    assert not observed_free(near_edge, depth, k, cam, 0.01, guard_px=1)[0]


def test_fill_mask_depth_fills_an_objects_rim_from_its_nearest_depth():
    """A mask whose depth has a dropped rim (as the camera drops a silhouette's edge): each rim
    pixel within reach takes the depth of the nearest mask pixel with one; pixels outside the
    mask, beyond reach, and those with a depth keep theirs; the input is not changed."""
    from scgrasp.geometry import fill_mask_depth, mask_rim_points

    depth = np.full((40, 50), 1.0, np.float32)  # the table
    mask = np.zeros((40, 50), bool)
    mask[10:30, 10:40] = True
    cols = np.arange(50, dtype=np.float32)
    depth[mask] = np.broadcast_to(0.5 + 0.001 * cols, (40, 50))[mask]  # a tilted face
    depth[10:13, 10:40] = np.nan  # 3 rows of the rim dropped
    depth[15:30, 10:12] = np.nan  # 2 columns on the left
    depth[0:5, 0:5] = np.nan  # outside the mask
    before = depth.copy()
    out = fill_mask_depth(depth, mask, 4)
    assert np.array_equal(depth, before, equal_nan=True)
    assert np.isfinite(out[mask]).all()
    assert np.allclose(out[10:13, 20], depth[13, 20])  # from straight below
    assert np.allclose(out[20, 10:12], depth[20, 12])  # from its right
    assert np.isnan(out[0:5, 0:5]).all() and np.array_equal(out[~mask], before[~mask], True)
    assert np.array_equal(out[mask & np.isfinite(before)], before[mask & np.isfinite(before)])
    short = fill_mask_depth(depth, mask, 2)  # the top row is 3 px from a depth
    assert np.isnan(short[10, 20]) and np.isfinite(short[11, 20])
    assert np.array_equal(fill_mask_depth(depth, mask, 0), before, equal_nan=True)
    # the rim's points alone, back-projected from the filled depth: one per filled pixel
    k = CameraIntrinsics(width=50, height=40, fx=40.0, fy=40.0, cx=25.0, cy=20.0)
    cam = look_at(np.array([0.3, 0.0, 1.0]), np.array([0.0, 0.0, 0.0]))
    rim = mask_rim_points(depth, mask, k, cam, 4)
    v, u = np.nonzero(mask & np.isnan(before))
    assert rim.shape == (len(v), 3)
    np.testing.assert_allclose(rim, backproject_pixels(out, k, cam, v, u))
    assert mask_rim_points(depth, mask, k, cam, 0).shape == (0, 3)
