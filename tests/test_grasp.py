"""The grasp service as a real gRPC server on a loopback port (port 0): grasps on synthetic
objects on a table, widths, table and scene collisions, the paper's ranking, bad requests."""

import grpc
import numpy as np
import pytest
import trimesh
from grpc_health.v1 import health_pb2, health_pb2_grpc

from scgrasp import convert
from scgrasp.api.v1 import grasp_pb2 as pb
from scgrasp.api.v1 import grasp_pb2_grpc
from scgrasp.grippers import GRIPPERS
from scgrasp.ranking import in_cone, rank_grasps, rank_indices
from scgrasp.types import Grasp, Plane, PointCloud
from services.grasp.collision import CollisionParams, frame_coords, hits_gripper
from services.grasp.server import GRASP_MAX_MESSAGE_BYTES, GraspConfig, start
from services.grasp.servicer import SERVICE_NAME

OPTS = [
    ("grpc.max_send_message_length", GRASP_MAX_MESSAGE_BYTES),
    ("grpc.max_receive_message_length", GRASP_MAX_MESSAGE_BYTES),
]


@pytest.fixture(scope="module")
def stub():
    handle = start(GraspConfig(), block_until_ready=True)
    channel = grpc.insecure_channel(handle.address, options=OPTS)
    yield grasp_pb2_grpc.GraspServiceStub(channel), channel
    channel.close()
    handle.stop(0)


def _can(n=2048, seed=0, radius=0.033, height=0.12, xy=(0.5, 0.0)):
    """A cylinder standing on the table (z = 0): (points, normals) sampled on its surface."""
    m = trimesh.creation.cylinder(radius=radius, height=height, sections=48)
    m.apply_translation([xy[0], xy[1], height / 2])
    pts, fidx = trimesh.sample.sample_surface(m, n, seed=seed)
    return m, pts.astype(np.float32), m.face_normals[fidx].astype(np.float32)


def _item(points, normals=None, gripper="franka", scene=None, table=True, **kw):
    item = pb.GenerateItem(
        object=convert.to_cloud(PointCloud(np.asarray(points, np.float32), normals)),
        gripper=gripper,
        **kw,
    )
    if table:
        item.table.CopyFrom(convert.to_plane(Plane()))
    if scene is not None:
        item.scene.CopyFrom(convert.to_cloud(PointCloud(np.asarray(scene, np.float32))))
    return item


def _generate(stub, *items):
    s, _ = stub
    resp = s.Generate(pb.GenerateRequest(items=list(items)), timeout=60)
    return [[convert.from_grasp(g, "g") for g in r.grasps] for r in resp.results], resp


def _code(stub, request):
    s, _ = stub
    with pytest.raises(grpc.RpcError) as e:
        s.Generate(request, timeout=60)
    return e.value.code(), e.value.details()


def _box_corners_world(g: Grasp, sweep: float = 0.0):
    spec = GRIPPERS[g.gripper]
    out = []
    for b in spec.collision_boxes(min(g.width + 0.02, spec.max_width)):
        c, s = np.asarray(b.center), np.asarray(b.size)
        for corner in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T:
            for dz in (0.0, -sweep):
                local = c + corner * s / 2 + [0, 0, dz]
                out.append(g.pose[:3, :3] @ local + g.pose[:3, 3])
    return np.array(out)


# --------------------------------------------------------------------------- ranking (pure)


def _g(approach, score):
    z = np.asarray(approach, float)
    z /= np.linalg.norm(z)
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, np.cross(z, x), z
    return Grasp(pose, 0.03, score)


def _tilted(deg):
    r = np.radians(deg)
    return [np.sin(r), 0.0, -np.cos(r)]


def test_ranking_prefers_the_cone_then_score():
    grasps = [
        _g(_tilted(60), 0.99),  # outside, best score
        _g(_tilted(10), 0.50),
        _g(_tilted(35), 0.70),
        _g(_tilted(90), 0.95),  # side
        _g(_tilted(0), 0.60),
        _g(_tilted(39), 0.65),
        _g(_tilted(20), 0.80),
    ]
    ranked = rank_grasps(grasps, k=5)
    assert [g.score for g in ranked] == [0.80, 0.70, 0.65, 0.60, 0.50]
    assert all(in_cone(np.stack([g.approach for g in ranked])))


def test_ranking_fills_from_outside_the_cone():
    grasps = [_g(_tilted(70), 0.9), _g(_tilted(5), 0.3), _g(_tilted(45), 0.5), _g([1, 0, 0], 0.7)]
    ranked = rank_grasps(grasps, k=5)
    assert [g.score for g in ranked] == [0.3, 0.9, 0.7, 0.5]  # cone first, then by score
    assert len(rank_grasps(grasps, k=2)) == 2
    assert rank_grasps([], k=5) == []
    # upward approaches are outside; the boundary (exactly 40 degrees) is inside
    assert not in_cone(np.array([[0, 0, 1.0]]))[0]
    assert in_cone(np.array([_tilted(40.0)]))[0]
    assert not in_cone(np.array([_tilted(40.5)]))[0]


def test_ranking_k_and_ties():
    a = np.array([_tilted(0)] * 8)
    s = np.array([0.5, 0.9, 0.5, 0.9, 0.1, 0.2, 0.3, 0.4])
    assert rank_indices(a, s, k=5).tolist() == [1, 3, 0, 2, 7]  # stable among equal scores
    assert rank_indices(a, s, k=0).tolist() == []
    assert len(rank_indices(a, s, k=20)) == 8


# --------------------------------------------------------------------------- server


def test_health_and_grippers(stub):
    s, channel = stub
    h = health_pb2_grpc.HealthStub(channel)
    assert (
        h.Check(health_pb2.HealthCheckRequest(service=SERVICE_NAME)).status
        == health_pb2.HealthCheckResponse.SERVING
    )
    names = {g.name: g for g in s.ListGrippers(pb.ListGrippersRequest()).grippers}
    assert set(names) == {"franka", "robotiq_2f85"}
    assert names["franka"].max_width == pytest.approx(0.078)


@pytest.mark.parametrize("gripper", ["franka", "robotiq_2f85"])
def test_grasps_on_a_can_fit_the_gripper_and_clear_the_table(stub, gripper):
    _, pts, nrm = _can()
    (grasps,), resp = _generate(stub, _item(pts, nrm, gripper, max_grasps=30, seed=1))
    assert len(grasps) >= 5
    spec = GRIPPERS[gripper]
    for g in grasps:
        assert 0.0 < g.width <= spec.max_width
        assert 0.0 <= g.score <= 1.0
        assert g.gripper == gripper
        # the TCP lies inside the can's footprint, between the pads
        assert np.linalg.norm(g.pose[:2, 3] - [0.5, 0.0]) < 0.045
        # every corner of the gripper boxes (at the commanded opening, swept back over the
        # approach) stays above the table
        assert _box_corners_world(g, sweep=0.10)[:, 2].min() > 0.0
    scores = [g.score for g in grasps]
    assert scores == sorted(scores, reverse=True)
    t = resp.results[0].timings.seconds
    assert t["total"] > 0 and "close" in t
    # the paper's ranking on the server's output: top-down grasps exist on an upright can
    ranked = rank_grasps(grasps, k=5)
    assert len(ranked) == 5 and all(in_cone(np.stack([g.approach for g in ranked])))


def _lying_handle_facets():
    """A 26 mm round handle lying on the table along x, meshed by marching cubes on 5.5 mm cells
    (a hammer's 65^3 completion grid), sampled with the facets' own normals."""
    from services.complete.model import extract_surface

    spacing, r = 0.0055, 0.013
    xs = np.arange(-30, 31) * spacing
    ys = (np.arange(12) - 5.5) * spacing
    zs = np.arange(12) * spacing - 0.002
    x, y, z = np.meshgrid(xs, ys, zs, indexing="ij")
    grid = np.maximum(np.sqrt(y**2 + (z - r) ** 2) - r, np.abs(x) - 0.15)
    verts, faces = extract_surface(grid, np.array([xs[0], ys[0], zs[0]]), spacing)
    mesh = trimesh.Trimesh(verts + np.array([0.5, 0.0, 0.0]), faces)
    pts, fidx = trimesh.sample.sample_surface(mesh, 2048, seed=0)
    return pts.astype(np.float32), mesh.face_normals[fidx].astype(np.float32)


def test_top_grasps_on_a_low_object_reach_its_widest_section(stub):
    """Levelled closing axes and proposals lifted off the table (instead of dropped) put the
    top-down grasps on a handle lying flat lower, pads over its widest section (its axis 13 mm
    up): measured over these five requests, the top five's fingertips at a median 6-10 mm
    against 10-13 mm with both off (``level_axes=False, table_lift_max=0``)."""
    from services.grasp.core import GeneratorParams, GraspGenerator, GraspRequest
    from services.grasp.sampler import SamplerParams
    from services.grasp.scorer import load_scorer

    pts, nrm = _lying_handle_facets()
    tip = GRIPPERS["franka"].finger_tip_depth
    off = GraspGenerator(
        GeneratorParams(sampler=SamplerParams(level_axes=False), table_lift_max=0.0), load_scorer()
    )
    medians = {"on": [], "off": []}
    for seed in range(5):
        (grasps,), _ = _generate(stub, _item(pts, nrm, max_grasps=20, seed=seed))
        req = GraspRequest(cloud=PointCloud(pts, nrm), table=Plane(), max_grasps=20, seed=seed)
        for key, found in (("on", grasps), ("off", off.generate(req).grasps)):
            ranked = rank_grasps(found, k=5)
            assert len(ranked) == 5, (key, seed)
            for g in ranked:
                assert _box_corners_world(g, sweep=0.10)[:, 2].min() > 0.0
            tips = [g.pose[2, 3] + tip * g.pose[2, 2] for g in ranked]  # fingertip heights
            medians[key].append(float(np.median(tips)))
    assert max(medians["on"]) < 0.0115, medians
    assert np.mean(medians["on"]) < np.mean(medians["off"]) - 0.0015, medians


def test_width_matches_the_object(stub):
    _, pts, nrm = _can(radius=0.025)
    (grasps,), _ = _generate(stub, _item(pts, nrm, max_grasps=10, seed=2))
    top = [g for g in grasps if in_cone(g.approach[None])[0]]
    assert top
    for g in top:
        assert g.width == pytest.approx(0.05, abs=0.008)


def test_too_wide_objects_get_no_grasp_across(stub):
    # a 12 cm cylinder is wider than either gripper: no grasp may claim to span it
    _, pts, nrm = _can(radius=0.06, height=0.05)
    (grasps,), _ = _generate(stub, _item(pts, nrm, "robotiq_2f85", max_grasps=20, seed=3))
    for g in grasps:
        assert g.width <= GRIPPERS["robotiq_2f85"].max_width


def test_scene_points_are_avoided(stub):
    _, pts, nrm = _can()
    # a wall of points 3 cm beside the can, as tall as it
    yy, zz = np.meshgrid(np.linspace(-0.1, 0.1, 60), np.linspace(0.0, 0.15, 40))
    wall = np.stack([np.full(yy.size, 0.5 + 0.033 + 0.03), yy.ravel(), zz.ravel()], 1)
    (free,), _ = _generate(stub, _item(pts, nrm, max_grasps=40, seed=4))
    (near,), _ = _generate(stub, _item(pts, nrm, scene=wall, max_grasps=40, seed=4))
    assert near
    poses = np.stack([g.pose for g in near])
    openings = np.array([min(g.width + 0.02, 0.078) for g in near])
    hit = hits_gripper(
        frame_coords(poses, wall), openings, GRIPPERS["franka"], CollisionParams(inflation=0.0)
    )
    assert not hit.any()
    # some of the grasps without the wall would have hit it
    poses = np.stack([g.pose for g in free])
    openings = np.array([min(g.width + 0.02, 0.078) for g in free])
    assert hits_gripper(
        frame_coords(poses, wall), openings, GRIPPERS["franka"], CollisionParams(inflation=0.0)
    ).any()


def test_fingers_do_not_land_on_the_observed_points(stub):
    """A completed can too narrow on its hidden side (radius 28 mm, its axis 5 mm off the real
    one, 35 mm) puts grasps across the view off centre: a finger would come down on the rim the
    camera saw. With those observed points in ``GenerateItem.observed`` no grasp keeps them in
    its fingers or palm; grasps across the other axis remain."""
    _, pts, nrm = _can(radius=0.028, xy=(0.505, 0.0), seed=1)
    _, real, _ = _can(radius=0.035, seed=2)
    seen = real[real[:, 0] < 0.5]  # the half facing the camera (at -x)
    seen_pb = convert.to_cloud(PointCloud(seen.astype(np.float32)))
    (free,), _ = _generate(stub, _item(pts, nrm, max_grasps=40, seed=4))
    (kept,), _ = _generate(stub, _item(pts, nrm, max_grasps=40, seed=4, observed=seen_pb))

    def landing(grasps):
        poses = np.stack([g.pose for g in grasps])
        openings = np.array([min(g.width + 0.02, 0.078) for g in grasps])
        coords = frame_coords(poses, seen)
        return hits_gripper(
            coords, openings, GRIPPERS["franka"], CollisionParams(inflation=0.0), min_points=3
        )

    assert landing(free).any()
    assert kept and not landing(kept).any()
    bad = seen.copy()
    bad[0, 2] = np.inf
    item = _item(pts, nrm, observed=convert.to_cloud(PointCloud(bad.astype(np.float32))))
    code, msg = _code(stub, pb.GenerateRequest(items=[item]))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "items[0].observed" in msg


def test_mesh_and_partial_clouds(stub):
    mesh, pts, _ = _can()
    item = pb.GenerateItem(object_mesh=convert.to_mesh(mesh.vertices, mesh.faces), seed=5)
    item.table.CopyFrom(convert.to_plane(Plane()))
    # the half facing -x only, without normals (estimated by the service)
    half = pts[pts[:, 0] < 0.5 + 0.01]
    (from_mesh, from_partial), _ = _generate(stub, item, _item(half, None, seed=5))
    assert len(from_mesh) >= 5
    assert from_partial
    for g in from_mesh + from_partial:
        assert g.width <= 0.078
        assert _box_corners_world(g)[:, 2].min() > 0.0


def test_same_seed_same_grasps(stub):
    _, pts, nrm = _can()
    (a,), _ = _generate(stub, _item(pts, nrm, seed=7, max_grasps=5))
    (b,), _ = _generate(stub, _item(pts, nrm, seed=7, max_grasps=5))
    assert [g.score for g in a] == [g.score for g in b]
    np.testing.assert_allclose(a[0].pose, b[0].pose)


def test_bad_requests_get_clear_statuses_and_the_server_keeps_serving(stub):
    _, pts, nrm = _can(n=256)
    code, msg = _code(stub, pb.GenerateRequest())
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "items" in msg
    empty = pb.GenerateItem(object=convert.to_cloud(PointCloud(np.zeros((0, 3), np.float32))))
    code, msg = _code(stub, pb.GenerateRequest(items=[empty]))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "items[0].object" in msg
    bad = pts.copy()
    bad[3, 1] = np.nan
    code, msg = _code(stub, pb.GenerateRequest(items=[_item(bad)]))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "NaN" in msg
    assert "items[0].object.points" in msg
    code, msg = _code(stub, pb.GenerateRequest(items=[_item(pts, nrm, gripper="tweezers")]))
    assert code == grpc.StatusCode.NOT_FOUND and "tweezers" in msg and "franka" in msg
    huge = np.zeros((10_000_000, 3), np.float32)
    code, msg = _code(stub, pb.GenerateRequest(items=[_item(huge, table=False)]))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "10000000 points" in msg
    del huge
    code, msg = _code(stub, pb.GenerateRequest(items=[_item(pts, nrm, max_grasps=-1)]))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "max_grasps" in msg
    # still serving
    (grasps,), _ = _generate(stub, _item(pts, nrm, seed=8))
    assert grasps


# --------------------------------------------------------------------------- scorer


def test_logistic_scorer_fits_calibrates_and_round_trips(tmp_path):
    from services.grasp.scorer import FEATURES, LogisticScorer, expand, load_scorer
    from services.grasp.train_scorer import fit_logistic, isotonic

    rng = np.random.default_rng(0)
    feats = rng.uniform(0, 1, size=(400, len(FEATURES)))
    logit = 4 * feats[:, 0] - 6 * feats[:, 2] + 1
    y = rng.random(400) < 1 / (1 + np.exp(-logit))
    x = expand(feats)
    mean, std, w, b = fit_logistic(x, y, l2=1.0)
    raw = 1 / (1 + np.exp(-(((x - mean) / std) @ w + b)))
    cx, cy = isotonic(raw, y)
    assert np.all(np.diff(cy) >= 0) and np.all(np.diff(cx) >= 0)
    model = LogisticScorer(mean, std, w, b, cx, cy)
    path = tmp_path / "scorer.json"
    import json

    path.write_text(json.dumps({"model": model.to_json()}))
    loaded = load_scorer(path)
    p = loaded(feats)
    assert np.all((p >= 0) & (p <= 1))
    np.testing.assert_allclose(p, model(feats))
    # it ranks: higher true success probability, higher score
    hi, lo = p[logit > 2].mean(), p[logit < -1].mean()
    assert hi > lo + 0.3


def test_an_item_that_fails_unexpectedly_fails_only_itself(stub, monkeypatch):
    """A fault injected into one item's generation (no real input is known to crash it): that
    item's result carries INTERNAL naming it, the other item keeps its grasps, the server
    serves on."""
    from services.grasp.core import GraspGenerator

    real = GraspGenerator.generate

    def faulty(self, req):
        if req.seed == 13:
            raise RuntimeError("injected fault")
        return real(self, req)

    monkeypatch.setattr(GraspGenerator, "generate", faulty)
    _, pts, nrm = _can()
    (ok, bad), resp = _generate(stub, _item(pts, nrm, seed=1), _item(pts, nrm, seed=13))
    assert len(ok) >= 1 and not bad
    err = resp.results[1].error
    assert err.code == grpc.StatusCode.INTERNAL.value[0]
    assert "items[1]" in err.message and "RuntimeError" in err.message
    assert resp.results[0].error.code == 0
