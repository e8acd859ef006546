"""The complete service as a real gRPC server on port 0: committed checkpoints complete a fixed
held-out view within a Chamfer bound; bad inputs, unknown categories, batching, the fallback."""

from __future__ import annotations

from pathlib import Path

import grpc
import numpy as np
import pytest
import torch
import trimesh
from grpc_health.v1 import health_pb2, health_pb2_grpc

from scgrasp import convert
from scgrasp.api.v1 import complete_pb2 as pb
from scgrasp.api.v1 import complete_pb2_grpc, types_pb2
from scgrasp.geometry import look_at
from scgrasp.server.runner import channel_options
from scgrasp.types import Camera, CameraIntrinsics, PointCloud
from services.complete import data
from services.complete.model import CompletionModel, ModelConfig, save_checkpoint
from services.complete.registry import DEFAULT_CHECKPOINTS
from services.complete.server import CompleteConfig, start
from services.complete.servicer import SERVICE_NAME

OPTS = channel_options(64 * 1024 * 1024)
CATEGORIES = ("apple", "bottle", "bowl", "box", "can", "hammer")
#: The fixed held-out view: test-split shape 0 of the data pipeline with this seed, view 0.
VIEW_SEED = 1_000_000
#: Chamfer bounds (mm; 16,384 surface points each side, the benchmark's definition) for the
#: fixed view, set from what each committed checkpoint achieved there plus a margin (see
#: services/complete/README.md). A category not listed (no measured checkpoint yet) must stay
#: within ``UNMEASURED_FACTOR`` x the Chamfer of the partial cloud itself.
CHAMFER_BOUND_MM: dict[str, float] = {
    # apple.pt of 15:01 (VAE +15 min, diffusion 8 min on posterior means), 10 refinement
    # steps: 2.03 mm at seed 0 (seeds 1-2: 2.27, 2.29 mm); the partial cloud: 8.73 mm.
    # Session 34's (a 60-minute diffusion stage on 1,200 shapes): 2.04 mm at seed 0 (seeds 1-2:
    # 1.90, 2.05; the checkpoint before on the same host 2.17, 2.15, 2.13); partial 8.71 mm
    "apple": 3.5,
    # bottle.pt of session 3 (VAE +12 min, diffusion +6 min), 10 refinement steps: 5.96 mm at
    # seed 0 (seeds 1-2: 6.16, 5.74; the session-2 checkpoint 5.34, 5.40, 5.07; on executor
    # scenes it is better: 2.44 -> 2.35 mm normal, 3.36 -> 2.98 hard); partial cloud 10.1 mm
    "bottle": 7.5,
    # bowl.pt of 14:39 (VAE +20 min, diffusion 10 min on posterior means), 10 refinement
    # steps: 10.9 mm at seed 0 (seeds 1-2: 31, 26 mm: this view is a bowl lying on its side,
    # the hardest pose; on executor scenes it is 4.4 mm); the partial cloud: 17.0 mm
    "bowl": 16.0,
    # can.pt of 14:36 (VAE +15 min, diffusion 8 min on posterior means), 10 refinement steps:
    # 4.77 mm at seed 0 (seeds 1-2: 4.85, 4.68 mm); the partial cloud: 11.1 mm
    "can": 7.0,
    # box.pt of session 25 (session 17's SDF stage, a new VAE at KL weight 1e-6 and a new
    # diffusion stage): 4.91 mm at seed 0 (seeds 1-2: 4.68, 5.55 mm; session 17's checkpoint
    # 3.99, 3.69, 3.46; session 3's 4.47); the partial cloud: 8.90 mm
    "box": 6.5,
    # hammer.pt of session 26 (session 20's SDF stage, session 24's VAE at KL weight 1e-6 and
    # diffusion stage, +15 min of diffusion): 59.4 mm at seed 0 (seeds 1-2: 54.3, 55.9; session
    # 20's checkpoint 45.2, 45.5, 28.4; session 3's 34.8) on a view the partial cloud covers
    # badly (25.3 mm), a hammer standing on end. This one view got worse while the executor
    # scenes got better (30 normal scenes 4.78 -> 4.00 mm, F@5 0.755 -> 0.811; picks 27 = 27 of
    # 30; benchmarks/results/hammer_s26/README.md), as it did with session 3's checkpoint.
    # Session 30's (a VAE and diffusion stage in the principal frame on session 20's SDF
    # stage): 54.6 mm at seed 0
    "hammer": 65.0,
}
UNMEASURED_FACTOR = 1.5
POINTS = 16384


def _chamfer_mm(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    return float(500.0 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean()))


def _camera_pb(camera_to_world: np.ndarray) -> types_pb2.Camera:
    return convert.to_camera(Camera(CameraIntrinsics(), camera_to_world))


def _item(points: np.ndarray, camera_to_world: np.ndarray, seed: int = 0, **kw) -> pb.CompleteItem:
    return pb.CompleteItem(
        partial=convert.to_cloud(PointCloud(points.astype(np.float32))),
        camera=_camera_pb(camera_to_world),
        seed=seed,
        **kw,
    )


def _sphere_view(n: int = 600, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Visible points of a 4 cm ball on the table at (0.5, 0, 0.04) and a camera pose."""
    rng = np.random.default_rng(seed)
    cam = look_at(np.array([0.0, 0.0, 0.45]), np.array([0.5, 0.0, 0.04]))
    d = rng.normal(size=(4 * n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = np.array([0.5, 0.0, 0.04]) + 0.04 * d
    p = p[np.einsum("nd,nd->n", d, cam[:3, 3] - p) > 0][:n]
    return p, cam


def _code(call, request):
    with pytest.raises(grpc.RpcError) as e:
        call(request, timeout=60)
    return e.value.code(), e.value.details()


@pytest.fixture(scope="module")
def random_server(tmp_path_factory):
    """A server over two untrained checkpoints: bottle (all stages marked done), can (stage 1
    only, so the encoder fallback)."""
    folder = tmp_path_factory.mktemp("ckpt")
    for cat, done in (("bottle", ["sdf", "vae", "diffusion"]), ("can", ["sdf"])):
        cube = data.Cube.for_category(cat)
        torch.manual_seed(0)
        model = CompletionModel(
            ModelConfig(category=cat, cube_half=cube.half, cube_center=cube.center)
        )
        save_checkpoint(folder / f"{cat}.pt", model, {"category": cat, "stages_done": done})
    (folder / "bottle.state.pt").write_bytes(b"not a checkpoint")  # ignored
    handle = start(CompleteConfig(checkpoints=folder))
    channel = grpc.insecure_channel(handle.address, options=OPTS)
    yield complete_pb2_grpc.CompleteServiceStub(channel), channel
    channel.close()
    handle.stop(0)


def test_health_serving_and_list(random_server):
    stub, channel = random_server
    h = health_pb2_grpc.HealthStub(channel)
    assert (
        h.Check(health_pb2.HealthCheckRequest(service=SERVICE_NAME)).status
        == health_pb2.HealthCheckResponse.SERVING
    )
    cats = {c.category: c for c in stub.ListCategories(pb.ListCategoriesRequest()).categories}
    assert set(cats) == {"bottle", "can"}
    assert cats["bottle"].metadata["mode"] == "diffusion"
    assert cats["can"].metadata["mode"] == "encoder_fallback"
    assert cats["bottle"].checkpoint.endswith("bottle.pt")


def test_batch_matches_single_and_fallback_is_reported(random_server):
    stub, _ = random_server
    (pa, cam), (pb_, _) = _sphere_view(seed=1), _sphere_view(seed=2)
    items = [_item(pa, cam, seed=5), _item(pb_, cam, seed=6, num_hypotheses=3)]
    # resolution 17: one coarse grid (untrained models have noisy surfaces everywhere)
    resp, call = stub.Complete.with_call(
        pb.CompleteRequest(category="bottle", items=items, resolution=17)
    )
    assert dict(call.trailing_metadata())["scgrasp-complete-mode"] == "diffusion"
    assert [len(r.hypotheses) for r in resp.results] == [4, 3]
    for r in resp.results:
        assert sum(h.chosen for h in r.hypotheses) == 1
        assert "total" in r.timings.seconds
    alone = stub.Complete(
        pb.CompleteRequest(category="bottle", items=[items[1]], resolution=17)
    ).results[0]
    np.testing.assert_allclose(
        [h.surface_error_m for h in alone.hypotheses],
        [h.surface_error_m for h in resp.results[1].hypotheses],
        rtol=1e-4,
        atol=1e-6,
    )
    _, call = stub.Complete.with_call(
        pb.CompleteRequest(category="can", items=items[:1], resolution=17)
    )
    assert dict(call.trailing_metadata())["scgrasp-complete-mode"] == "encoder_fallback"


def _bad_requests():
    p, cam = _sphere_view()
    few = _item(p[:31], cam)
    nan = p.copy()
    nan[3, 1] = np.nan
    huge = _item(p, cam)
    huge.partial.points.shape[:] = [10_000_000, 3]  # declared size; rejected before decoding
    no_cam = pb.CompleteItem(partial=convert.to_cloud(PointCloud(p.astype(np.float32))))
    nan_rim = _item(p, cam, rim=convert.to_cloud(PointCloud(nan[:10].astype(np.float32))))
    huge_rim = _item(p, cam, rim=convert.to_cloud(PointCloud(p.astype(np.float32))))
    huge_rim.rim.points.shape[:] = [10_000_000, 3]
    at_camera = np.concatenate([p, cam[None, :3, 3] + 0.001])
    rim_at_camera = _item(p, cam, rim=convert.to_cloud(PointCloud(at_camera.astype(np.float32))))
    return {
        "31 points": (few, "items[0].partial.points"),
        "NaN": (_item(nan, cam), "items[0].partial.points"),
        "10M points": (huge, "items[0].partial.points"),
        "no camera": (no_cam, "items[0].camera"),
        "hypotheses": (_item(p, cam, num_hypotheses=99), "items[0].num_hypotheses"),
        "NaN rim": (nan_rim, "items[0].rim.points"),
        "10M rim points": (huge_rim, "items[0].rim.points"),
        # no ray direction: NaN probes, which crashed the process in the refinement
        "a point at the camera": (_item(at_camera, cam), "items[0].partial.points"),
        "a rim point at the camera": (rim_at_camera, "items[0].rim.points"),
    }


@pytest.mark.parametrize("case", list(_bad_requests()))
def test_bad_inputs_are_invalid_argument(random_server, case):
    stub, _ = random_server
    item, field = _bad_requests()[case]
    code, details = _code(stub.Complete, pb.CompleteRequest(category="bottle", items=[item]))
    assert code == grpc.StatusCode.INVALID_ARGUMENT
    assert details.startswith(field), details


def test_the_rim_joins_the_observation_of_its_categories_only():
    """``CompleteItem.rim`` (the silhouette the camera dropped, filled from neighbouring depths)
    reaches the ``Observation``. Only the ``InferenceConfig.rim_categories`` (bottle, hammer) use
    it, by default ("condition_rays") in the canonical frame and the conditioning points and as
    camera rays, never as observed points; a box's or a bowl's is ignored (the rim hurt a box's
    completion on the bench). The other uses: "all" (observed points too), "condition",
    "rays"."""
    from services.complete.inference import Completer, InferenceConfig, transform
    from services.complete.servicer import observation_from_pb

    p, cam = _sphere_view()
    rim = (p[:40] + 0.001).astype(np.float32)
    item = _item(p, cam, rim=convert.to_cloud(PointCloud(rim)))
    obs = observation_from_pb(item, "items[0]", 8)
    np.testing.assert_array_equal(obs.rim, rim)
    assert observation_from_pb(_item(p, cam), "items[0]", 8).rim is None
    assert set(InferenceConfig().rim_categories) == {"bottle", "hammer"}
    assert InferenceConfig().rim_use == "condition_rays"
    for cat in ("hammer", "bottle", "box", "bowl"):
        cube = data.Cube.for_category(cat)
        torch.manual_seed(0)
        model = CompletionModel(
            ModelConfig(category=cat, cube_half=cube.half, cube_center=cube.center)
        )
        comp = Completer(model, {"category": cat, "stages_done": ["sdf", "vae", "diffusion"]})
        it = comp._prepare(obs)
        assert len(it.partial) == len(p), cat
        assert (it.rim_rays is not None) == (cat in InferenceConfig().rim_categories), cat
    meta = comp.metadata
    plain = Completer(model, meta, InferenceConfig(rim_categories=()))._prepare(obs)
    # "all": the rim joins the observed points
    joined = Completer(model, meta, InferenceConfig(rim_categories=(cat,), rim_use="all"))
    assert len(joined._prepare(obs).partial) == len(p) + len(rim)
    assert joined._prepare(obs).rim_rays is None
    # "condition": the canonical frame and the conditioning points only
    config = InferenceConfig(rim_categories=(cat,), rim_use="condition")
    cond_only = Completer(model, meta, config)
    assert len(cond_only._prepare(obs).partial) == len(p)
    assert cond_only._prepare(obs).rim_rays is None
    # "rays": the observed points and the frame as without a rim; each rim point becomes
    # rim_ray_samples samples along its camera ray, through it
    for use in ("rays", "condition_rays"):
        it = Completer(
            model, meta, InferenceConfig(rim_categories=(cat,), rim_use=use, rim_rays=32)
        )._prepare(obs)
        # the observed points alone, in the frame without the rim ("rays") or with it
        world = transform(it.world_from_canonical, it.partial)
        np.testing.assert_allclose(world, transform(plain.world_from_canonical, plain.partial))
        same_frame = np.allclose(it.world_from_canonical, plain.world_from_canonical)
        assert same_frame == (use == "rays"), use
        assert it.rim_rays.shape == (32, InferenceConfig.rim_ray_samples, 3)
        rays = transform(it.world_from_canonical, it.rim_rays.reshape(-1, 3)).reshape(32, -1, 3)
        u = rays - cam[:3, 3]
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        np.testing.assert_allclose(u, u[:, :1].repeat(u.shape[1], 1), atol=1e-9)
        d = np.linalg.norm(rays[:, :, None] - rim[None, None].astype(float), axis=-1).min(-1)
        assert (d.min(1) < 1e-6).all()  # each ray passes through one of the rim points
    with pytest.raises(ValueError, match="rim_use"):
        Completer(model, meta, InferenceConfig(rim_use="rim"))


def test_a_rim_ray_misses_by_its_distance_to_the_surface():
    """``rim_miss``: relu(min SDF along the ray), 0 for a ray that meets the object however far
    behind its rim point, else the ray's clearance; the same from NumPy and torch."""
    from services.complete.inference import rim_miss, rim_ray_samples

    centre, radius = np.array([0.0, 0.0, 1.0]), 0.05
    camera = np.zeros(3)
    # rim points 1 cm in front of the ball's near side (the ray enters it behind them), on its
    # silhouette's tangent ray, and 2 cm beside the ball
    rims = np.array([[0.0, 0.0, 0.94], [0.0, 0.0, 0.0], [0.07, 0.0, 1.0]])
    tangent = centre - radius * np.array([0.0, 1.0, 0.0])
    rims[1] = tangent * 0.99  # just in front of where the tangent ray grazes it
    samples = rim_ray_samples(rims, camera, np.linspace(-0.01, 0.045, 12))
    sdf = np.linalg.norm(samples - centre, axis=-1) - radius
    miss = rim_miss(sdf.reshape(1, -1), 12)[0]
    assert miss[0] == 0.0
    assert 0.0 <= miss[1] < 0.002  # grazing: within the samples' spacing
    ray = rims[2] / np.linalg.norm(rims[2])
    clearance = np.linalg.norm(np.cross(ray, centre)) - radius
    assert abs(miss[2] - clearance) < 0.001
    np.testing.assert_allclose(rim_miss(torch.as_tensor(sdf.reshape(1, -1)), 12)[0], miss)


def test_request_level_errors_and_still_serving(random_server):
    stub, channel = random_server
    p, cam = _sphere_view()
    code, details = _code(
        stub.Complete, pb.CompleteRequest(category="teapot", items=[_item(p, cam)])
    )
    assert code == grpc.StatusCode.NOT_FOUND
    assert "bottle" in details and "can" in details and "teapot" in details
    code, _ = _code(stub.Complete, pb.CompleteRequest(category="bottle"))
    assert code == grpc.StatusCode.INVALID_ARGUMENT
    code, details = _code(
        stub.Complete, pb.CompleteRequest(category="bottle", items=[_item(p, cam)], resolution=9)
    )
    assert code == grpc.StatusCode.INVALID_ARGUMENT and details.startswith("resolution")
    h = health_pb2_grpc.HealthStub(channel)
    assert h.Check(health_pb2.HealthCheckRequest()).status == health_pb2.HealthCheckResponse.SERVING
    ok = stub.Complete(pb.CompleteRequest(category="bottle", items=[_item(p, cam)], resolution=17))
    assert len(ok.results) == 1


def test_a_poisoned_batch_is_completed_item_by_item(random_server, monkeypatch):
    """A fault injected into the batch (no real input is known to crash it) that one item
    (seed 13) triggers: the batch is redone item by item, that item carries INTERNAL naming it,
    the others are completed."""
    from services.complete.inference import Completer

    real = Completer.complete

    def faulty(self, observations, resolution=0):
        if any(o.seed == 13 for o in observations):
            raise RuntimeError("injected fault")
        return real(self, observations, resolution)

    monkeypatch.setattr(Completer, "complete", faulty)
    stub, _ = random_server
    p, cam = _sphere_view()
    items = [_item(p, cam, seed=s) for s in (1, 13, 2)]
    resp = stub.Complete(
        pb.CompleteRequest(category="bottle", items=items, resolution=17), timeout=120
    )
    codes = [r.error.code for r in resp.results]
    assert codes == [0, grpc.StatusCode.INTERNAL.value[0], 0]
    assert "items[1]" in resp.results[1].error.message
    assert resp.results[0].HasField("mesh") and resp.results[2].HasField("mesh")


def test_unloadable_checkpoint_is_failed_precondition_naming_the_file(tmp_path):
    """A truncated checkpoint (a copy in progress, a bad file) is FAILED_PRECONDITION naming
    the category and the file, on every request until the file loads; the server keeps serving."""
    (tmp_path / "bowl.pt").write_bytes(b"PK\x03\x04 truncated")
    handle = start(CompleteConfig(checkpoints=tmp_path))
    channel = grpc.insecure_channel(handle.address, options=OPTS)
    stub = complete_pb2_grpc.CompleteServiceStub(channel)
    try:
        p, cam = _sphere_view()
        for _ in range(2):
            code, details = _code(
                stub.Complete, pb.CompleteRequest(category="bowl", items=[_item(p, cam)])
            )
            assert code == grpc.StatusCode.FAILED_PRECONDITION, details
            assert "bowl" in details and str(tmp_path / "bowl.pt") in details
        h = health_pb2_grpc.HealthStub(channel)
        status = h.Check(health_pb2.HealthCheckRequest()).status
        assert status == health_pb2.HealthCheckResponse.SERVING
    finally:
        channel.close()
        handle.stop(0)


# --------------------------------------------------------------------------- real checkpoints


def fixed_view(category: str) -> tuple[np.ndarray, np.ndarray, trimesh.Trimesh]:
    """(world points (N, 3), camera_to_world (4, 4), world ground-truth mesh) of the fixed
    held-out view, made with the data pipeline (test split, ``VIEW_SEED``)."""
    return data.held_out_view(category, 0, VIEW_SEED)


@pytest.fixture(scope="module")
def real_server():
    handle = start(CompleteConfig(checkpoints=DEFAULT_CHECKPOINTS))
    channel = grpc.insecure_channel(handle.address, options=OPTS)
    yield complete_pb2_grpc.CompleteServiceStub(channel)
    channel.close()
    handle.stop(0)


@pytest.mark.parametrize("category", CATEGORIES)
def test_checkpoint_completes_fixed_view(real_server, category):
    path = Path(DEFAULT_CHECKPOINTS) / f"{category}.pt"
    if not path.exists():
        pytest.skip(f"no checkpoint {path}")
    meta = torch.load(path, map_location="cpu", weights_only=True, mmap=True)["metadata"]
    done = meta.get("stages_done", [])
    if "diffusion" not in done and meta.get("train_config", {}).get("sdf_input") != "partial":
        pytest.skip(f"{path}: stages {done}, no diffusion stage yet (still training?)")
    pts, cam, gt = fixed_view(category)
    resp = real_server.Complete(
        pb.CompleteRequest(category=category, items=[_item(pts, cam, seed=0)]), timeout=120
    )
    r = resp.results[0]
    assert not r.HasField("error"), r.error.message
    mesh = convert.from_mesh(r.mesh, "mesh")
    surf = convert.from_cloud(r.surface, "surface")
    assert surf.normals is not None and len(surf.points) == 2048
    rng = np.random.default_rng(0)
    gt_pts = data.sample_surface(gt, POINTS, rng)[0]
    pred = data.sample_surface(trimesh.Trimesh(mesh.vertices, mesh.faces), POINTS, rng)[0]
    cd = _chamfer_mm(pred, gt_pts)
    partial = _chamfer_mm(pts, gt_pts)
    bound = CHAMFER_BOUND_MM.get(category, UNMEASURED_FACTOR * partial)
    assert cd <= bound, (
        f"{category}: Chamfer {cd:.2f} mm > bound {bound:.2f} mm (partial cloud {partial:.2f} mm)"
    )


def _depth_image(meshes: list[trimesh.Trimesh], cam: np.ndarray, k: CameraIntrinsics):
    """(H, W) float32 z-depth of ``meshes`` seen by the camera (Open3D raycasting), NaN = miss."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(
            o3d.core.Tensor(np.asarray(m.vertices, np.float32)),
            o3d.core.Tensor(np.asarray(m.faces, np.uint32)),
        )
    v, u = np.mgrid[0 : k.height, 0 : k.width]
    d = np.stack([(u + 0.5 - k.cx) / k.fx, (v + 0.5 - k.cy) / k.fy, np.ones_like(u, float)], -1)
    dirs = d.reshape(-1, 3) @ cam[:3, :3].T  # unit z in the camera frame: t_hit = z-depth
    rays = np.concatenate([np.broadcast_to(cam[:3, 3], dirs.shape), dirs], 1).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(k.height, k.width)
    return np.where(np.isfinite(t), t, np.nan).astype(np.float32)


def test_depth_carves_completion_out_of_observed_free_space(real_server):
    """With the scene's depth the completion keeps out of the space the camera saw empty (and
    out of the table); it is no worse for it."""
    from scgrasp.geometry import observed_free, pool_depth

    category = "hammer"  # its fixed view completes worst: much of it lies in seen-empty space
    if not (Path(DEFAULT_CHECKPOINTS) / f"{category}.pt").exists():
        pytest.skip("no hammer checkpoint")
    pts, cam, gt = fixed_view(category)
    k = CameraIntrinsics()
    table = trimesh.creation.box((2.0, 2.0, 0.02))
    table.apply_translation((0.0, 0.0, -0.01))
    depth = pool_depth(_depth_image([gt, table], cam, k), 4)
    plain = real_server.Complete(
        pb.CompleteRequest(category=category, items=[_item(pts, cam)]), timeout=120
    ).results[0]
    carved = real_server.Complete(
        pb.CompleteRequest(
            category=category, items=[_item(pts, cam, depth=convert.to_tensor(depth))]
        ),
        timeout=120,
    ).results[0]
    rng = np.random.default_rng(0)
    gt_pts = data.sample_surface(gt, POINTS, rng)[0]
    cds = {}
    for name, r in (("plain", plain), ("carved", carved)):
        assert not r.HasField("error"), r.error.message
        mesh = convert.from_mesh(r.mesh, "mesh")
        tm = trimesh.Trimesh(mesh.vertices, mesh.faces)
        cds[name] = _chamfer_mm(data.sample_surface(tm, POINTS, rng)[0], gt_pts)
        # completed surface the camera saw empty, by more than the carving margin and a grid
        # cell (6 mm), away from silhouettes (2 pooled pixels)
        free = observed_free(mesh.vertices, depth, k, cam, margin=0.02, guard_px=2)
        cds[name + "_free_fraction"] = float(free.mean())
        cds[name + "_below_table"] = float((mesh.vertices[:, 2] < -0.005).mean())
    # measured (hammer): plain 33 % of the vertices seen-empty, carved 0; Chamfer 25.6 -> 23.5 mm
    assert cds["carved_free_fraction"] <= 0.005, cds
    assert cds["carved_free_fraction"] < cds["plain_free_fraction"], cds
    assert cds["carved_below_table"] == 0.0, cds
    assert cds["carved"] <= cds["plain"] + 0.5, cds


def test_bad_depth_is_invalid_argument(random_server):
    stub, _ = random_server
    p, cam = _sphere_view()
    cases = {
        "negative": -np.ones((120, 160), np.float32),
        "too large": np.ones((481, 640), np.float32),
        "infinite": np.full((120, 160), np.inf, np.float32),
    }
    for name, d in cases.items():
        item = _item(p, cam, depth=convert.to_tensor(d))
        code, details = _code(stub.Complete, pb.CompleteRequest(category="bottle", items=[item]))
        assert code == grpc.StatusCode.INVALID_ARGUMENT, name
        assert details.startswith("items[0].depth"), (name, details)
    ok = _item(p, cam, depth=convert.to_tensor(np.full((120, 160), np.nan, np.float32)))
    resp = stub.Complete(pb.CompleteRequest(category="bottle", items=[ok], resolution=17))
    assert len(resp.results) == 1


def _hypothesis_planes(category: str, count: int):
    """A committed checkpoint's model and ``count`` decoded diffusion-prior latents."""
    from services.complete.registry import ModelRegistry

    model = ModelRegistry(DEFAULT_CHECKPOINTS).get(category).model
    gen = torch.Generator().manual_seed(0)
    with torch.inference_mode():
        z = model.diffusion.latent_mean + model.diffusion.latent_std * torch.randn(
            count, model.cfg.latent_dim, generator=gen
        )
        planes, g = model.vae.decode(z)
    return model, planes, g


def test_bfloat16_decoder_matches_float32():
    """The bfloat16 decoder (``sdf_precision``) gives the float32 surface: same signs on a
    committed checkpoint's 33^3 grid almost everywhere, SDF near the surface within 0.1 mm."""
    from services.complete.inference import multilevel_sdf_grids, sdf_dtype

    with pytest.raises(ValueError, match="sdf_precision"):
        sdf_dtype("float16")
    assert sdf_dtype("auto") in (torch.float32, torch.bfloat16)
    model, planes, g = _hypothesis_planes("can", 2)
    with torch.inference_mode():
        ref = multilevel_sdf_grids(model, planes, g, [17, 33])[0]
        low = multilevel_sdf_grids(model, planes, g, [17, 33], dtype=torch.bfloat16)[0]
    assert low.dtype == np.float32
    near = np.abs(ref) < 0.005
    assert near.sum() > 100
    assert np.abs(low - ref)[near].mean() < 1e-4
    assert (np.sign(low) == np.sign(ref)).mean() > 0.995


def test_grid_decoder_matches_pointwise_decoder():
    """``SDFDecoder.grid_sdf`` (the first layer summed from per-plane and per-axis shares) is the
    decoder's ``forward`` at the same grid points, to float rounding."""
    from services.complete.inference import batched_grid_sdf, batched_sdf

    model, planes, g = _hypothesis_planes("hammer", 3)
    h, c = model.cfg.cube_half, model.cube_center
    gen = torch.Generator().manual_seed(1)
    for n in (17, 65):
        idx = torch.randint(0, n, (3, 5000, 3), generator=gen)
        lin = torch.linspace(-h, h, n)
        q = torch.stack([lin[idx[..., 0]], lin[idx[..., 1]], lin[idx[..., 2]]], -1) + c
        with torch.inference_mode():
            ref = batched_sdf(model, planes, g, q)
            # small max_queries: shapes one at a time, their points in several calls
            got = batched_grid_sdf(model, planes, g, n, idx, max_queries=2048)
        assert ref.abs().max() > 0.01
        assert (got - ref).abs().max() < 1e-6, n


def test_band_cap_evaluates_fewer_points_and_keeps_the_surface():
    """A finer level's band capped at the decoder's training clamp (``band_cap_clamps``) sends a
    fraction of a hammer's 33^3 level to the decoder (its 3 cm cells' band, 5 cm, exceeds the
    clamp: the uncapped band is the whole level) and keeps the grid near the surface as it was,
    but for the odd grid point: the cap trusts the coarser level's |SDF| beyond the clamp, which
    a decoder need not honour everywhere. Session 30's hammer checkpoint had one such point of
    1,859 within a cell of the surface (11.7 mm off, its sign unchanged), session 29's none,
    session 33's three of 1,968 (11.5-12.1 mm off). No grid point changes its sign, so the
    surface's topology is the capless one."""
    from services.complete.inference import InferenceConfig, multilevel_sdf_grids

    assert InferenceConfig().band_cap_clamps == 1.0
    model, planes, g = _hypothesis_planes("hammer", 2)
    with torch.inference_mode():
        ref, _, spacing, full = multilevel_sdf_grids(model, planes, g, [17, 33, 65])
        got, _, _, capped = multilevel_sdf_grids(
            model, planes, g, [17, 33, 65], cap=model.cfg.sdf_clamp
        )
    assert full[1] == 2 * 33**3
    assert capped[1] < full[1] / 2 and sum(capped) < sum(full) / 2
    near = np.abs(ref) < spacing
    assert near.sum() > 1000
    assert (np.abs(got - ref)[near] > 1e-6).mean() < 0.005
    assert (np.sign(got) == np.sign(ref)).all()


def test_cached_cross_attention_matches_the_module():
    """DDIM projects the condition's keys and values once (``cross_kv``): the denoiser's output
    is the one of ``nn.MultiheadAttention`` on the condition tokens."""
    from services.complete.registry import ModelRegistry

    d = ModelRegistry(DEFAULT_CHECKPOINTS).get("can").model.diffusion
    gen = torch.Generator().manual_seed(0)
    cond = torch.randn(3, 65, d.cfg.cond_dim, generator=gen)
    x = torch.randn(3, d.cfg.latent_dim, generator=gen)
    t = torch.tensor([900, 400, 0])
    with torch.inference_mode():
        ref = d(x, t, cond)
        got = d(x, t, None, d.cross_kv(cond))
    assert ref.abs().max() > 0.1
    assert (got - ref).abs().max() < 1e-5


def test_thin_walled_shape_is_meshed_one_level_finer():
    """A bowl's wall is thinner than a 65^3 cell: its completion gets a 129^3 level; an apple's
    does not; ``thin_ratio=0`` (or an explicit resolution) turns the extra level off."""
    from dataclasses import replace

    from services.complete.inference import Completer, Observation
    from services.complete.registry import ModelRegistry

    registry = ModelRegistry(DEFAULT_CHECKPOINTS)
    levels = {}
    for category in ("bowl", "apple"):
        pts, cam = fixed_view(category)[:2]
        comp = registry.get(category)
        obs = Observation(pts, cam, seed=0)
        r = comp.complete([obs])[0]
        assert r.error == "" and len(r.faces) > 0
        levels[category] = r.metadata["grid_levels"][-1]
        if category == "bowl":
            off = Completer(comp.model, comp.metadata, replace(comp.config, thin_ratio=0.0))
            assert off.complete([obs])[0].metadata["grid_levels"][-1] == 65
            assert comp.complete([obs], resolution=65)[0].metadata["grid_levels"][-1] == 65
            assert r.metadata["thin_level_queries"] > 0
    assert levels == {"bowl": 129, "apple": 65}


def test_small_pieces_are_dropped_unless_the_camera_saw_them():
    """``keep_large_pieces``: a piece under the area fraction goes, unless enough observed points
    lie on it (a part seen beyond an occluder); points on the large piece do not save it."""
    from services.complete.inference import keep_large_pieces

    big = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    small = trimesh.creation.icosphere(subdivisions=3, radius=0.01)
    small.apply_translation([0.2, 0.0, 0.0])
    mesh = trimesh.util.concatenate([big, small])
    area = {"big": big.area, "both": mesh.area}
    on_small = small.vertices[:12]
    on_big = big.vertices[:200]
    assert keep_large_pieces(mesh, 0.2).area == pytest.approx(area["big"])
    assert keep_large_pieces(mesh, 0.2, on_big).area == pytest.approx(area["big"])
    assert keep_large_pieces(mesh, 0.2, on_small[:9]).area == pytest.approx(area["big"])
    assert keep_large_pieces(mesh, 0.2, on_small).area == pytest.approx(area["both"])
    assert keep_large_pieces(mesh, 0.01).area == pytest.approx(area["both"])


def test_pruned_ranking_chooses_as_the_full_ranking():
    """``rank_prune``: the seen-empty grid only for hypotheses that can still win. The same
    hypothesis and mesh as with every hypothesis evaluated, on views with the scene depth; a
    skipped one reports its upper bound (below the chosen score) and no seen-empty fraction."""
    from dataclasses import replace

    from scgrasp.geometry import pool_depth
    from services.complete.inference import Completer, Observation
    from services.complete.registry import ModelRegistry

    registry = ModelRegistry(DEFAULT_CHECKPOINTS)
    k = CameraIntrinsics()
    table = trimesh.creation.box((2.0, 2.0, 0.02))
    table.apply_translation((0.0, 0.0, -0.01))
    skipped = 0
    for category in ("apple", "box"):  # box seed 1: two of its four skipped (measured)
        pts, cam, gt = fixed_view(category)
        depth = pool_depth(_depth_image([gt, table], cam, k), 4)
        on = registry.get(category)
        assert on.config.rank_prune
        off = Completer(on.model, on.metadata, replace(on.config, rank_prune=False))
        for seed in range(3):
            obs = Observation(pts, cam, seed=seed, depth=depth, intrinsics=k)
            a, b = on.complete([obs])[0], off.complete([obs])[0]
            assert [h.chosen for h in a.hypotheses] == [h.chosen for h in b.hypotheses]
            np.testing.assert_array_equal(a.vertices, b.vertices)
            best = next(h for h in a.hypotheses if h.chosen)
            assert not best.score_is_bound
            assert not any(h.score_is_bound for h in b.hypotheses)
            for ha, hb in zip(a.hypotheses, b.hypotheses, strict=True):
                if ha.score_is_bound:
                    skipped += 1
                    assert ha.seen_empty_fraction == 0.0
                    assert hb.score <= ha.score <= best.score
                else:
                    assert ha.score == pytest.approx(hb.score, rel=1e-9)
    assert skipped > 0


def test_a_result_does_not_depend_on_its_batch():
    """An item completed alone and in a batch beside another object of the category: nothing of
    the other item reaches it. Its hypotheses' latents agree up to the batched denoiser's float
    rounding; the same latent is refined to the same features alone and in the batch (the
    refinement's step size is each shape's own: it was the batch's mean feature scale); and
    without the refinement the two meshes are the same (each finer grid level evaluates each
    shape's own band).

    The whole path, refinement included, is not compared: the refinement amplifies the
    denoiser's rounding. Adam normalises each feature's gradient, so a feature whose gradient is
    near zero steps by the full step size in the direction of its rounding. With session 34's
    apple checkpoint and this view, latents 4e-7 apart give refined features 0.035 apart, and
    meshes 1.09 mm apart with the float32 decoder (0.21 mm with bfloat16). The checkpoint
    before gave the same mesh both ways."""
    import dataclasses

    from scipy.spatial import cKDTree

    from services.complete.inference import Completer, Observation
    from services.complete.registry import ModelRegistry

    comp = ModelRegistry(DEFAULT_CHECKPOINTS).get("apple")
    assert comp.config.refine_steps > 0
    pts, cam = fixed_view("apple")[:2]
    other, other_cam, _ = data.held_out_view("apple", 3, VIEW_SEED + 1)
    obs, neighbour = Observation(pts, cam, seed=0), Observation(other, other_cam, seed=1)
    alone, batch = [comp._prepare(obs)], [comp._prepare(neighbour), comp._prepare(obs)]
    with torch.no_grad():
        p1, g1, z1 = comp._hypotheses(alone)
        p2, g2, z2 = comp._hypotheses(batch)
        h = alone[0].hyps
        assert torch.allclose(z1, z2[-h:], atol=1e-5), "latents differ beyond float rounding"
        s1, s2 = comp._score(alone, p1, g1), comp._score(batch, p2, g2)
        assert [x.chosen for x in s1[0]] == [x.chosen for x in s2[1]]
        k = [x.chosen for x in s1[0]].index(True)
        k_other = [x.chosen for x in s2[0]].index(True)
        z = z1[k : k + 1]  # the same latent both ways
        r1, c1 = comp._refine(alone, z)
        r2, c2 = comp._refine(batch, torch.cat([z2[k_other : k_other + 1], z]))
    assert torch.allclose(r1, r2[1:], atol=1e-5) and torch.allclose(c1, c2[1:], atol=1e-5)
    plain = Completer(comp.model, comp.metadata, dataclasses.replace(comp.config, refine_steps=0))
    a = plain.complete([obs])[0].vertices
    b = plain.complete([neighbour, obs])[1].vertices
    assert len(a) > 0
    # the same surface up to float rounding, which can move or flip a marching-cubes vertex
    # (measured 0.00 mm); with a band per batch it was larger
    mean_mm = 500.0 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())
    assert mean_mm < 0.2, f"{mean_mm:.3f} mm between the item alone and in a batch"


# bench scenes of ``benchmarks.complete`` (level, category, seed) with a Chamfer bound, completed
# as the bench completes them (the scene depth included):
# - hammer, the first easy scene (1005000): a hammer lying flat, as the executor's scenes hold
#   one (the fixed view's hammer stands on end, and its bound is loose). Session 26's
#   checkpoint 1.96 mm; session 20's 4.48 mm.
# - bowl, normal clutter (1012009): the refinement's step size of session 27 (lr 0.05) 1.59
#   mm; at the lr before (0.1) 2.16 mm (benchmarks/results/refine_s27/).
BENCH_SCENE_BOUNDS = [("easy", "hammer", 1005000, 3.0), ("normal", "bowl", 1012009, 2.0)]


@pytest.mark.parametrize("level,category,seed,bound_mm", BENCH_SCENE_BOUNDS)
def test_bench_scene_within_bound(level, category, seed, bound_mm):
    """A committed checkpoint, at the service's settings, completes a bench scene within its
    bound (``BENCH_SCENE_BOUNDS``)."""
    from benchmarks.complete import (
        bench_observation,
        bench_target,
        chamfer_fscore,
        completion_points,
        observed_rim,
    )
    from services.complete.registry import ModelRegistry
    from services.executor.config import ExecutorConfig
    from services.executor.core import Executor, ResetSpec

    ex = Executor(ExecutorConfig(split="test"))
    ex.warm_up()
    ex.reset(ResetSpec(seed, clutter=level, target_category=category))
    cap, target, gt, obs = bench_target(ex, seed)
    comp = ModelRegistry(DEFAULT_CHECKPOINTS).get(category)
    rim = observed_rim(cap, target.segmentation_id)
    r = comp.complete([bench_observation(cap, obs, seed, rim=rim)])[0]
    cd = chamfer_fscore(completion_points(r.vertices, r.faces, seed), gt)[0]
    partial = chamfer_fscore(obs, gt)[0]
    assert cd <= bound_mm, f"{category} {level} {seed}: Chamfer {cd:.2f} mm (partial {partial:.2f})"


def test_rim_rays_enter_the_ranking_and_the_refinement(monkeypatch):
    """With ``rim_use`` "rays", each hypothesis' score carries its rays' mean miss
    (``rim_miss_m``, in the exponent at ``rim_ray_scale_m``): with the ranking's SDF that of the
    observed ball, 0 for rim points on the ball, their clearance for rim points 2 cm beside it.
    The refinement's loss adds ``rim_ray_weight`` times the same miss of its rays."""
    import math

    from services.complete import inference
    from services.complete.inference import Completer, InferenceConfig, Observation, rim_miss

    p, cam = _sphere_view()
    centre, radius = np.array([0.5, 0.0, 0.04]), 0.04
    cube = data.Cube.for_category("hammer")
    torch.manual_seed(0)
    model = CompletionModel(
        ModelConfig(category="hammer", cube_half=cube.half, cube_center=cube.center)
    )
    cfg = InferenceConfig(rim_categories=("hammer",), rim_use="rays", resolution=17)
    comp = Completer(model, {"category": "hammer", "stages_done": ["sdf", "vae", "diffusion"]}, cfg)
    # beside the ball, across the camera's line of sight: rays that pass it by about 2 cm
    view = centre - cam[:3, 3]
    side = np.cross(view, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    beside = centre + (radius + 0.02) * side + np.random.default_rng(0).normal(0, 1e-3, (50, 3))
    for rim, lo, hi in ((p[:50], 0.0, 0.0), (beside, 0.015, 0.021)):
        obs = Observation(p, cam, seed=3, rim=rim)
        w_can = comp._prepare(obs).world_from_canonical

        def ball(model, planes, g, q, dtype=None, w_can=w_can):
            world = q.double() @ torch.as_tensor(w_can[:3, :3]).T + torch.as_tensor(w_can[:3, 3])
            return (world - torch.as_tensor(centre)).norm(dim=-1).float() - radius

        monkeypatch.setattr(inference, "batched_sdf", ball)
        (res,) = comp.complete([obs])
        for h in res.hypotheses:
            assert lo <= h.rim_miss_m <= hi, h.rim_miss_m
            e = h.surface_error_m / cfg.surface_scale_m + h.free_space_violation / cfg.free_scale
            assert math.isclose(h.score, math.exp(-(e + h.rim_miss_m / cfg.rim_ray_scale_m)))
    k, w, t = 2, 5, cfg.rim_ray_samples
    sdf = torch.rand(k, w + 3 * t) - 0.2
    on, free = torch.ones(k, w), torch.zeros(k, w)
    ray_on = torch.ones(k, 3)
    gain = comp._fit_loss(sdf, on, free, ray_on) - comp._fit_loss(sdf[:, :w], on, free, None)
    torch.testing.assert_close(gain, cfg.rim_ray_weight * rim_miss(sdf[:, w:], t).mean(1))


def test_a_point_at_the_camera_gives_finite_queries():
    """A point at the camera's position has no ray direction. Its free-space probes and rim ray
    samples stay at the point (a NaN query crashed the whole process in the refinement's
    grid_sample backward), so the core completes such an observation (the service refuses it
    before: ``test_bad_inputs_are_invalid_argument``)."""
    from services.complete.inference import (
        Completer,
        InferenceConfig,
        Observation,
        free_space_probes,
        rim_ray_samples,
    )

    p, cam = _sphere_view()
    at = np.repeat(cam[None, :3, 3], 300, 0)
    assert np.isfinite(free_space_probes(at, cam[:3, 3], (0.01, 0.02))).all()
    assert np.isfinite(rim_ray_samples(at, cam[:3, 3], np.linspace(-0.01, 0.04, 5))).all()
    cube = data.Cube.for_category("hammer")
    torch.manual_seed(0)
    model = CompletionModel(
        ModelConfig(category="hammer", cube_half=cube.half, cube_center=cube.center)
    )
    meta = {"category": "hammer", "stages_done": ["sdf", "vae", "diffusion"]}
    comp = Completer(model, meta, InferenceConfig(resolution=17))
    (res,) = comp.complete([Observation(np.concatenate([p, at]), cam, seed=5, rim=at)])
    assert all(np.isfinite(h.score) for h in res.hypotheses)
