"""The executor as a real gRPC server on a loopback port: frames, ground truth, oracle grasps,
planning failures, bad requests and health."""

import grpc
import numpy as np
import open3d as o3d
import pytest
import trimesh
from grpc_health.v1 import health_pb2, health_pb2_grpc

from scgrasp import convert
from scgrasp.api.v1 import executor_pb2 as pb
from scgrasp.api.v1 import executor_pb2_grpc
from scgrasp.geometry import pose_matrix
from scgrasp.server.runner import channel_options
from scgrasp.types import Grasp
from services.executor.config import ExecutorConfig
from services.executor.oracle import oracle_grasps
from services.executor.server import start
from services.executor.servicer import SERVICE_NAME

OPTS = channel_options(64 * 1024 * 1024)


@pytest.fixture(scope="module")
def stub():
    handle = start(ExecutorConfig(), block_until_ready=True)
    channel = grpc.insecure_channel(handle.address, options=OPTS)
    yield executor_pb2_grpc.ExecutorServiceStub(channel), channel
    channel.close()
    handle.stop(0)


def _code(call, *args):
    with pytest.raises(grpc.RpcError) as e:
        call(*args, timeout=30)
    return e.value.code(), e.value.details()


def _single(category, seed):
    return pb.ResetRequest(
        seed=seed,
        clutter=pb.CLUTTER_EASY,
        objects=[pb.ObjectSpec(category=category, procedural_seed=seed)],
        target_index=0,
        depth_noise=False,
    )


def test_health_is_serving(stub):
    _, channel = stub
    h = health_pb2_grpc.HealthStub(channel)
    resp = h.Check(health_pb2.HealthCheckRequest(service=SERVICE_NAME))
    assert resp.status == health_pb2.HealthCheckResponse.SERVING


def test_execute_before_reset_is_failed_precondition():
    # a fresh server: no scene yet
    handle = start(ExecutorConfig(), block_until_ready=True)
    try:
        with grpc.insecure_channel(handle.address) as ch:
            s = executor_pb2_grpc.ExecutorServiceStub(ch)
            code, details = _code(s.Capture, pb.CaptureRequest())
            assert code == grpc.StatusCode.FAILED_PRECONDITION and "Reset" in details
    finally:
        handle.stop(0)


def test_frame_shapes_and_depth_match_raycast(stub):
    s, _ = stub
    scene = s.Reset(pb.ResetRequest(seed=3, layout="B", clutter=pb.CLUTTER_NORMAL)).scene
    assert len(scene.objects) >= 4 and scene.physics["time_step"] == pytest.approx(1 / 240)
    cap = s.Capture(pb.CaptureRequest(with_ground_truth=True, depth_noise=False))
    rgb = convert.from_tensor(cap.frame.rgb, "rgb")
    depth = convert.from_tensor(cap.frame.depth, "depth")
    mask = convert.from_tensor(cap.instance_mask, "mask")
    k = cap.frame.camera.intrinsics
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    assert depth.shape == (480, 640) and depth.dtype == np.float32 and mask.shape == (480, 640)
    assert (k.width, k.height) == (640, 480) and k.fx > 0
    vfov = 2 * np.degrees(np.arctan(k.height / 2 / k.fy))
    assert 40 < vfov < 45  # D435i colour: about 42 degrees vertical

    gt = s.GetGroundTruth(pb.GroundTruthRequest(with_meshes=True))
    rc = o3d.t.geometry.RaycastingScene()
    for m in gt.meshes:
        mesh = convert.from_mesh(m.mesh, "mesh")
        rc.add_triangles(
            o3d.core.Tensor(mesh.vertices), o3d.core.Tensor(mesh.faces.astype(np.uint32))
        )
    cam = convert.from_camera(gt.camera, "camera")
    u, v = np.meshgrid(np.arange(640) + 0.5, np.arange(480) + 0.5)
    d_cam = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], -1).reshape(-1, 3)
    dirs = d_cam @ cam.camera_to_world[:3, :3].T
    origins = np.broadcast_to(cam.camera_to_world[:3, 3], dirs.shape)
    rays = o3d.core.Tensor(np.hstack([origins, dirs]).astype(np.float32))
    t_hit = rc.cast_rays(rays)["t_hit"].numpy().reshape(480, 640)  # t along d_cam = z-depth
    on_obj = (mask >= 0) & np.isfinite(t_hit)
    assert on_obj.sum() > 2000
    err = np.abs(depth[on_obj] - t_hit[on_obj])
    assert np.median(err) < 0.002, f"median depth error {np.median(err) * 1000:.2f} mm"


@pytest.mark.parametrize("category,seed", [("box", 1000011), ("can", 1000012), ("apple", 1000013)])
def test_oracle_grasp_on_isolated_object_succeeds(stub, category, seed):
    s, _ = stub
    scene = s.Reset(_single(category, seed)).scene
    gt = s.GetGroundTruth(pb.GroundTruthRequest(with_meshes=True))
    mesh = convert.from_mesh(gt.meshes[0].mesh, "m")
    grasps = oracle_grasps(
        trimesh.Trimesh(mesh.vertices, mesh.faces),
        rng=np.random.default_rng(seed),
        max_grasps=5,
    )
    assert grasps, "the oracle found no grasp"
    req = pb.ExecuteRequest(
        candidates=[convert.to_grasp(Grasp(p, w, sc)) for p, w, sc in grasps],
        target_id=scene.target_id,
    )
    resp = s.Execute(req, timeout=120)
    assert resp.success, [(a.outcome, a.detail) for a in resp.attempts]
    final = resp.attempts[resp.executed_index]
    assert final.outcome == pb.OUTCOME_SUCCESS and final.lifted_m > 0.08
    assert all(a.outcome == pb.OUTCOME_SKIPPED for a in resp.attempts[resp.executed_index + 1 :])
    # clutter removal: the picked object leaves the scene and the frame
    picked = next(o for o in resp.scene.objects if o.id == scene.target_id)
    assert picked.removed
    cap = s.Capture(pb.CaptureRequest(with_ground_truth=True))
    seg = convert.from_tensor(cap.instance_mask, "mask")
    assert not (seg == picked.segmentation_id).any()


def test_grasp_through_the_table_finds_no_plan(stub):
    s, _ = stub
    scene = s.Reset(_single("box", 1000021)).scene
    below = pose_matrix([0.5, 0.0, -0.05], [1.0, 0.0, 0.0, 0.0])  # TCP 5 cm inside the table
    req = pb.ExecuteRequest(
        candidates=[convert.to_grasp(Grasp(below, 0.05, 0.9))], target_id=scene.target_id
    )
    resp = s.Execute(req, timeout=60)
    assert not resp.success and resp.executed_index == -1
    assert resp.attempts[0].outcome == pb.OUTCOME_NO_PLAN


def test_bad_requests_name_the_field_and_server_keeps_serving(stub):
    s, _ = stub
    invalid = grpc.StatusCode.INVALID_ARGUMENT
    code, details = _code(s.Reset, pb.ResetRequest(layout="Z"))
    assert code == invalid and details.startswith("layout")
    code, details = _code(s.Reset, pb.ResetRequest(seed=2**40))
    assert code == invalid and details.startswith("seed")
    code, details = _code(s.Reset, pb.ResetRequest(objects=[pb.ObjectSpec(category="chair")]))
    assert code == invalid and "objects[0].category" in details
    code, details = _code(
        s.Reset, pb.ResetRequest(objects=[pb.ObjectSpec(category="can", variant="xyz")])
    )
    assert code == invalid and "objects[0].variant" in details and "soda" in details
    import trimesh

    cube = trimesh.creation.box((0.05, 0.05, 0.05))
    for name, value in (("density", -5.0), ("friction", float("nan")), ("rgba", [2.0, 0.5])):
        inline = pb.InlineObject(mesh=convert.to_mesh(cube.vertices, cube.faces))
        if name == "rgba":
            inline.rgba.extend(value)
        else:
            setattr(inline, name, value)
        req = pb.ResetRequest(objects=[pb.ObjectSpec(category="box", inline=inline)])
        code, details = _code(s.Reset, req)
        assert code == invalid and f"objects[0].inline.{name}" in details, details

    # a scene that cannot be built (one object cannot be hidden to a hard clutter's 20-40%):
    # FAILED_PRECONDITION, and the world it rebuilt holds no scene now, not the old one's state
    s.Reset(_single("box", 1000031))
    hard = _single("box", 1000031)
    hard.clutter = pb.CLUTTER_HARD
    code, details = _code(s.Reset, hard)
    assert code == grpc.StatusCode.FAILED_PRECONDITION and "clutter" in details
    code, details = _code(s.Capture, pb.CaptureRequest())
    assert code == grpc.StatusCode.FAILED_PRECONDITION and "Reset" in details

    s.Reset(_single("box", 1000031))
    code, details = _code(s.Execute, pb.ExecuteRequest())
    assert code == invalid and details.startswith("candidates")
    g = convert.to_grasp(Grasp(np.eye(4), 0.05, 0.5))
    g.pose.orientation.w = 3.0
    code, details = _code(s.Execute, pb.ExecuteRequest(candidates=[g]))
    assert code == invalid and "candidates[0].pose.orientation" in details
    g.pose.orientation.w = float("nan")
    code, details = _code(s.Execute, pb.ExecuteRequest(candidates=[g]))
    assert code == invalid and "candidates[0].pose.orientation" in details
    g = convert.to_grasp(Grasp(np.eye(4), 0.5, 0.5))
    code, details = _code(s.Execute, pb.ExecuteRequest(candidates=[g]))
    assert code == invalid and "candidates[0].width" in details
    g = convert.to_grasp(Grasp(np.eye(4), 0.05, 0.5))
    g.gripper = "robotiq_2f85"
    code, details = _code(s.Execute, pb.ExecuteRequest(candidates=[g]))
    assert code == invalid and "candidates[0].gripper" in details
    code, details = _code(s.Execute, pb.ExecuteRequest(candidates=[g], target_id="nope"))
    assert code in (invalid, grpc.StatusCode.NOT_FOUND)
    # still serving
    assert s.Capture(pb.CaptureRequest()).frame.rgb.shape == [480, 640, 3]


def test_scenes_are_deterministic_by_seed(stub):
    s, _ = stub
    a = s.Reset(pb.ResetRequest(seed=11, layout="A", clutter=pb.CLUTTER_EASY)).scene
    b = s.Reset(pb.ResetRequest(seed=11, layout="A", clutter=pb.CLUTTER_EASY)).scene
    labels = [o.label for o in a.objects]
    assert "pringles can" in labels and "wooden block" in labels
    for oa, ob in zip(a.objects, b.objects, strict=True):
        assert oa.name == ob.name
        assert oa.pose.position.x == pytest.approx(ob.pose.position.x, abs=1e-9)
