"""The simulated world, camera and scene generator of the executor (PyBullet, CPU only)."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pybullet
import pytest

from scgrasp.geometry import backproject
from scgrasp.objects import generate
from services.executor.camera import Camera, CameraIntrinsics, pixel_rays
from services.executor.scene import CLUTTER_BANDS, SceneBuilder, SceneSpec
from services.executor.world import PhysicsParams, World


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("collision")


@pytest.fixture(scope="module")
def world_with_objects(cache_dir):
    w = World(cache_dir=cache_dir)
    specs = [
        ("bowl", 0.50, 0.10),
        ("hammer", 0.60, -0.12),
        ("bottle", 0.45, -0.03),
        ("can", 0.65, 0.15),
        ("box", 0.40, 0.20),
        ("apple", 0.56, 0.02),
    ]
    for i, (cat, x, y) in enumerate(specs):
        obj = generate(cat, 100 + i)
        z = -obj.mesh.vertices[:, 2].min() + 0.01
        w.add_object(obj, [x, y, z], pybullet.getQuaternionFromEuler([0, 0, 0.7 * i]))
    w.settle(2.0)
    yield w
    w.close()


@pytest.fixture(scope="module")
def builder(cache_dir):
    b = SceneBuilder(World(cache_dir=cache_dir))
    yield b
    b.world.close()


def _raycast_depth(world: World, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    scene = o3d.t.geometry.RaycastingScene()
    bodies = world.object_ids
    for b in bodies:
        m, pose = world.objects[b].model.mesh, world.object_pose(b)
        v = m.vertices @ pose[:3, :3].T + pose[:3, 3]
        scene.add_triangles(
            o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(m.faces.astype(np.uint32))
        )
    ans = scene.cast_rays(
        o3d.core.Tensor(pixel_rays(camera.intrinsics, camera.cam_to_world).astype(np.float32))
    )
    t = ans["t_hit"].numpy()
    ids = ans["geometry_ids"].numpy()
    seg = np.where(np.isfinite(t), np.asarray(bodies)[np.minimum(ids, len(bodies) - 1)], -1)
    return t, seg


def test_frame_shapes_and_intrinsics(world_with_objects):
    cam = Camera()
    k = cam.intrinsics
    assert (k.width, k.height, k.fx, k.fy, k.cx, k.cy) == (640, 480, 615.0, 615.0, 320.0, 240.0)
    assert abs(k.fov_deg[1] - 42.6) < 0.1
    f = cam.render(world_with_objects)
    assert f.rgb.shape == (480, 640, 3) and f.rgb.dtype == np.uint8
    assert f.depth.shape == (480, 640) and f.depth.dtype == np.float32
    assert f.seg.shape == (480, 640) and f.seg.dtype == np.int32
    assert f.cam_to_world.shape == (4, 4)
    assert world_with_objects.table_id not in np.unique(f.seg)
    assert set(world_with_objects.object_ids) <= set(np.unique(f.seg).tolist())


def test_exact_depth_matches_open3d_raycast(world_with_objects):
    cam = Camera()
    f = cam.render(world_with_objects)
    t, seg = _raycast_depth(world_with_objects, cam)
    obj = np.isin(f.seg, world_with_objects.object_ids) & np.isfinite(t)
    assert obj.sum() > 5000
    err = np.abs(f.depth[obj] - t[obj])
    assert np.median(err) < 0.0015, np.median(err)
    # masks match the objects (pixel ids agree almost everywhere)
    ours = np.where(np.isin(f.seg, world_with_objects.object_ids), f.seg, -1)
    assert (ours == seg).mean() > 0.99
    for b in world_with_objects.object_ids:
        a, r = ours == b, seg == b
        assert (a & r).sum() / (a | r).sum() > 0.9


def test_table_backprojects_to_plane(world_with_objects):
    cam = Camera()
    f = cam.render(world_with_objects)
    pts = backproject(f.depth, cam.intrinsics, cam.cam_to_world, f.seg == -1)
    on_table = (pts[:, 0] > 0.3) & (pts[:, 0] < 0.8) & (np.abs(pts[:, 1]) < 0.3)
    assert on_table.sum() > 10000
    assert np.median(np.abs(pts[on_table, 2])) < 0.0015


def test_noise_on_off(world_with_objects):
    cam = Camera()
    exact = cam.render(world_with_objects)
    noisy = cam.render(world_with_objects, noise=True, rng=np.random.default_rng(0))
    again = cam.render(world_with_objects, noise=True, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(noisy.depth, again.depth)
    # missing pixels in the workspace region: none without noise, some with
    region = (slice(250, 480), slice(100, 540))
    assert np.isnan(exact.depth[region]).sum() == 0
    n_missing = np.isnan(noisy.depth[region]).sum()
    assert n_missing > 200
    both = np.isfinite(exact.depth) & np.isfinite(noisy.depth)
    diff = noisy.depth[both] - exact.depth[both]
    assert abs(np.median(diff)) < 3e-4
    z = exact.depth[both]
    near = (z > 0.6) & (z < 0.8)
    assert 0.0007 < np.std(diff[near]) < 0.003


def test_objects_at_rest_after_settle(world_with_objects):
    w = world_with_objects
    assert w.at_rest()
    for b in w.object_ids:
        m, pose = w.objects[b].model.mesh, w.object_pose(b)
        zmin = (m.vertices @ pose[:3, :3].T + pose[:3, 3])[:, 2].min()
        assert -0.002 < zmin < 0.003, (w.objects[b].model.name, zmin)


def test_bowl_collision_is_concave(cache_dir):
    with World(cache_dir=cache_dir) as w:
        bowl = generate("bowl", 7)
        body = w.add_object(bowl, [0.5, 0.0, -bowl.mesh.vertices[:, 2].min() + 0.002])
        assert w.objects[body].n_parts > 1
        w.settle(0.5)
        rim = (w.object_pose(body)[:3, :3] @ bowl.mesh.vertices.T).T[:, 2].max() + w.object_pose(
            body
        )[2, 3]
        col = w.client.createCollisionShape(pybullet.GEOM_SPHERE, radius=0.015)
        vis = w.client.createVisualShape(pybullet.GEOM_SPHERE, radius=0.015)
        ball = w.client.createMultiBody(0.02, col, vis, [0.5, 0.0, rim + 0.05])
        w.client.changeDynamics(ball, -1, rollingFriction=1e-4, spinningFriction=1e-3)
        for _ in range(480):
            w.client.stepSimulation()
        z_ball = w.client.getBasePositionAndOrientation(ball)[0][2]
        assert z_ball + 0.015 < rim - 0.01, (z_ball, rim)


def test_decomposition_cache(cache_dir):
    obj = generate("hammer", 5)
    with World(cache_dir=cache_dir) as w:
        w.add_object(obj)
        first = w.stats.decompositions
    with World(cache_dir=cache_dir) as w:
        w.add_object(obj)
        assert w.stats.decompositions == 0 and w.stats.cache_hits >= 1
    assert first == 1


def test_physics_params_reported():
    d = PhysicsParams().as_dict()
    assert d["time_step"] == pytest.approx(1 / 240)
    assert d["deterministic_overlapping_pairs"] == 1
    assert d["table_friction"] == 0.5


def test_scene_deterministic(builder, cache_dir):
    spec = SceneSpec(seed=3, layout="random", clutter="normal")
    a = builder.build(spec)
    builder.build(SceneSpec(seed=11, layout="B", clutter="easy"))  # history in between
    b = builder.build(spec)
    other = SceneBuilder(World(cache_dir=cache_dir))
    c = other.build(spec)
    other.world.close()
    for x, y, z in zip(a.objects, b.objects, c.objects, strict=True):
        assert x.model.name == y.model.name == z.model.name
        np.testing.assert_array_equal(x.pose, y.pose)
        np.testing.assert_array_equal(x.pose, z.pose)


@pytest.mark.parametrize("clutter", ["easy", "normal", "hard"])
def test_clutter_bands(builder, clutter):
    lo, hi = CLUTTER_BANDS[clutter]
    cam = builder.camera
    for seed in (0, 1):
        s = builder.build(SceneSpec(seed=seed, layout="B", clutter=clutter))
        assert lo < s.target.visible_fraction <= hi
        # the PyBullet render agrees with the raycast measure
        f = cam.render(builder.world)
        seen = (f.seg == s.target.body).sum()
        hidden = [b for b in builder.world.object_ids if b != s.target.body]
        poses = {b: builder.world.object_pose(b) for b in hidden}
        for b in hidden:
            builder.world.client.resetBasePositionAndOrientation(
                b, [5.0 + b, 5.0, 1.0], [0, 0, 0, 1]
            )
        alone = (cam.render(builder.world).seg == s.target.body).sum()
        for b in hidden:
            builder.world.set_object_pose(b, poses[b])
        assert abs(seen / alone - s.target.visible_fraction) < 0.05
        assert builder.world.at_rest() or s.settle.settled


def test_layouts_contain_the_right_objects(builder):
    a = builder.build(SceneSpec(seed=5, layout="A", clutter="easy"))
    targets = [o for o in a.objects if o.is_target]
    assert [(o.category, o.label) for o in targets] == [
        ("can", "pringles can"),
        ("box", "wooden block"),
    ]
    others = [o.category for o in a.objects if not o.is_target]
    assert 3 <= len(others) <= 5 and set(others) <= {"apple", "bottle", "bowl", "hammer"}
    b = builder.build(SceneSpec(seed=5, layout="B", clutter="easy"))
    assert [o.category for o in b.objects if o.is_target] == ["hammer", "bowl", "apple", "bottle"]
    assert 1 <= sum(not o.is_target for o in b.objects) <= 3
    for s in (a, b):
        for o in s.objects:
            x, y = o.pose[:2, 3]
            assert 0.27 < x < 0.78 and -0.33 < y < 0.33
            assert o.pose[2, 2] > 0.9  # still upright


def test_scaled_intrinsics():
    k = CameraIntrinsics().scaled(0.5)
    assert (k.width, k.height, k.fx, k.cx) == (320, 240, 307.5, 160.0)
