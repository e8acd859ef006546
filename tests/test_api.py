"""The generated API is fresh, and messages convert to value types and back with validation."""

import filecmp
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scgrasp import convert
from scgrasp.api.v1 import types_pb2 as pb
from scgrasp.convert import is_empty
from scgrasp.errors import InvalidArgument
from scgrasp.geometry import look_at
from scgrasp.types import Camera, CameraIntrinsics, Grasp, PointCloud, RGBDFrame

ROOT = Path(__file__).resolve().parents[1]


def test_generated_code_is_not_stale(tmp_path):
    subprocess.run(
        [sys.executable, str(ROOT / "tools/codegen.py"), "--out", str(tmp_path)],
        check=True,
        capture_output=True,
    )
    fresh = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    committed = sorted(
        p.relative_to(ROOT)
        for p in (ROOT / "scgrasp/api").rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )
    assert fresh == committed, "run `make codegen`: the set of generated files changed"
    stale = [str(p) for p in fresh if not filecmp.cmp(tmp_path / p, ROOT / p, shallow=False)]
    assert not stale, f"run `make codegen`: stale generated files {stale}"


def test_tensor_round_trip_and_checks():
    a = np.arange(24, dtype=np.float32).reshape(2, 3, 4)
    t = convert.to_tensor(a)
    np.testing.assert_array_equal(convert.from_tensor(t, "x"), a)
    with pytest.raises(InvalidArgument, match="x.data"):
        convert.from_tensor(pb.Tensor(dtype="float32", shape=[2, 2], data=b"\0" * 12), "x")
    with pytest.raises(InvalidArgument, match="x.dtype"):
        convert.from_tensor(pb.Tensor(dtype="object", shape=[1], data=b"\0"), "x")
    with pytest.raises(InvalidArgument, match="x.shape"):
        convert.from_tensor(t, "x", ndim=2)


def _frame(h=48, w=64):
    cam = Camera(CameraIntrinsics(w, h, 60.0, 60.0, w / 2, h / 2), look_at([1, 0, 0.5], [0, 0, 0]))
    rgb = np.zeros((h, w, 3), np.uint8)
    depth = np.full((h, w), 0.8, np.float32)
    return RGBDFrame(rgb, depth, cam)


def test_frame_round_trip_and_bad_frames():
    f = _frame()
    msg = convert.to_frame(f)
    back = convert.from_frame(msg, "frame")
    np.testing.assert_allclose(back.camera.camera_to_world, f.camera.camera_to_world, atol=1e-9)
    np.testing.assert_array_equal(back.depth, f.depth)

    # depth as uint16 millimetres (RealSense z16): half the bytes, 1 mm steps, 0 = missing
    f.depth[0, :5] = [0.8004, 0.0, np.nan, -1.0, 1.2346]
    mm = convert.to_frame(f, depth_dtype="uint16")
    assert mm.depth.dtype == "uint16" and len(mm.depth.data) * 2 == len(msg.depth.data)
    back = convert.from_frame(mm, "frame")
    assert back.depth.dtype == np.float32
    np.testing.assert_allclose(back.depth[0, [0, 4]], [0.800, 1.235], atol=1e-6)
    assert np.isnan(back.depth[0, 1:4]).all()
    np.testing.assert_allclose(back.depth[1:], 0.8, atol=1e-6)
    with pytest.raises(ValueError, match="depth_dtype"):
        convert.to_frame(f, depth_dtype="int8")

    bad = pb.RGBDFrame()
    bad.CopyFrom(msg)
    bad.depth.CopyFrom(convert.to_tensor(np.ones((10, 10), np.float32)))
    with pytest.raises(InvalidArgument, match=r"frame\.depth"):
        convert.from_frame(bad, "frame")

    bad.CopyFrom(msg)
    bad.depth.CopyFrom(convert.to_tensor(np.full((48, 64), np.nan, np.float32)))
    with pytest.raises(InvalidArgument, match="no valid depth"):
        convert.from_frame(bad, "frame")

    bad.CopyFrom(msg)
    bad.camera.intrinsics.fx = 0.0
    with pytest.raises(InvalidArgument, match=r"camera\.intrinsics\.fx"):
        convert.from_frame(bad, "frame")


def test_pose_validation():
    p = convert.to_pose(np.eye(4))
    p.orientation.w = 2.0
    with pytest.raises(InvalidArgument, match="norm"):
        convert.from_pose(p, "g.pose")
    p.orientation.w = float("nan")
    with pytest.raises(InvalidArgument, match="g.pose.orientation"):
        convert.from_pose(p, "g.pose")


def test_cloud_limits():
    pts = np.random.default_rng(0).normal(size=(100, 3)).astype(np.float32)
    msg = convert.to_cloud(PointCloud(pts, normals=pts / np.linalg.norm(pts, axis=1)[:, None]))
    assert convert.from_cloud(msg, "c").normals.shape == (100, 3)
    with pytest.raises(InvalidArgument, match="at least 200"):
        convert.from_cloud(msg, "c", min_points=200)
    with pytest.raises(InvalidArgument, match="exceed"):
        convert.from_cloud(msg, "c", max_points=50)
    pts[3, 1] = np.nan
    with pytest.raises(InvalidArgument, match="NaN"):
        convert.from_cloud(convert.to_cloud(PointCloud(pts)), "c")


@pytest.mark.parametrize("seed", range(5))
def test_mask_rle_round_trip(seed):
    rng = np.random.default_rng(seed)
    m = rng.random((37, 53)) < 0.3
    m[0, 0] = bool(seed % 2)
    np.testing.assert_array_equal(convert.decode_mask(convert.encode_mask(m)), m)


def test_grasp_round_trip():
    pose = look_at([0.5, 0, 0.3], [0.5, 0, 0.0], up=(1, 0, 0))
    g = Grasp(pose, 0.05, 0.7)
    back = convert.from_grasp(convert.to_grasp(g), "g")
    np.testing.assert_allclose(back.pose, pose, atol=1e-9)
    assert back.width == pytest.approx(0.05) and back.gripper == "franka"


def test_from_grasps_equals_one_by_one_and_names_the_first_bad_grasp():
    """The vectorised decoding gives what from_grasp gives grasp by grasp, and the first bad
    grasp's error, field and index named."""
    rng = np.random.default_rng(4)
    msgs = []
    for i in range(20):
        pose = look_at(rng.normal(size=3), rng.normal(size=3) + np.array([0.0, 0.0, 3.0]))
        msgs.append(convert.to_grasp(Grasp(pose, 0.01 * i, float(rng.random()), "franka")))
    msgs[3].pose.orientation.w *= 1.0005  # within the norm tolerance: renormalised
    msgs[5].gripper, msgs[6].pose.frame = "", ""  # defaults
    one = [convert.from_grasp(g, f"g[{i}]") for i, g in enumerate(msgs)]
    many = convert.from_grasps(msgs, "g")
    assert len(many) == len(one) and convert.from_grasps([], "g") == []
    for a, b in zip(one, many, strict=True):
        np.testing.assert_allclose(b.pose, a.pose, atol=1e-12)
        assert (a.width, a.score, a.gripper, a.frame) == (b.width, b.score, b.gripper, b.frame)
    msgs[9].width = -0.01
    msgs[12].pose.orientation.x = float("nan")
    with pytest.raises(InvalidArgument, match=r"g\[9\]\.width"):
        convert.from_grasps(msgs, "g")
    msgs[9].width = 0.02
    with pytest.raises(InvalidArgument, match=r"g\[12\]\.pose\.orientation.*finite"):
        convert.from_grasps(msgs, "g")
    msgs[12].pose.orientation.x = 3.0
    with pytest.raises(InvalidArgument, match=r"g\[12\]\.pose\.orientation.*norm"):
        convert.from_grasps(msgs, "g")


def test_frame_compressed_images_round_trip_and_bad_ones():
    """rgb as PNG (lossless) or JPEG, depth as a 16-bit PNG of millimetres: decoded to the same
    frame; a file that is not an image, the wrong size, the wrong mode, or both forms of one
    image are INVALID_ARGUMENT naming the field."""
    f = _frame()
    v, u = np.mgrid[0:48, 0:64]
    f.rgb[:] = np.stack([4 * u, 5 * v, 2 * (u + v)], -1).astype(np.uint8)  # smooth, like a scene
    f.rgb[5] = 255  # and one sharp line: PNG is exact
    f.depth[0, :3] = [0.8004, 0.0, np.nan]
    raw = convert.to_frame(f, depth_dtype="uint16")
    png = convert.to_frame(f, image_format="png")
    assert is_empty(png.rgb) and is_empty(png.depth) and png.rgb_encoded[:4] == b"\x89PNG"
    a, b = convert.from_frame(raw, "frame"), convert.from_frame(png, "frame")
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.depth, b.depth)  # NaN where missing, in both
    jpg = convert.from_frame(convert.to_frame(f, image_format="jpeg"), "frame")
    assert jpg.rgb.shape == f.rgb.shape and np.abs(jpg.rgb.astype(int) - f.rgb).mean() < 4
    with pytest.raises(ValueError, match="image format"):
        convert.to_frame(f, image_format="webp")

    bad = pb.RGBDFrame()
    bad.CopyFrom(png)
    bad.rgb_encoded = b"GIF89a not an image"
    with pytest.raises(InvalidArgument, match=r"frame\.rgb_encoded.*not a PNG or JPEG"):
        convert.from_frame(bad, "frame")
    bad.CopyFrom(png)
    bad.depth_encoded = convert.encode_image(np.zeros((10, 12), np.uint16), "png")
    with pytest.raises(InvalidArgument, match=r"frame\.depth_encoded.*12x10"):
        convert.from_frame(bad, "frame")
    bad.CopyFrom(png)
    bad.depth_encoded = convert.encode_image(f.rgb, "png")  # 8-bit colour is not depth
    with pytest.raises(InvalidArgument, match=r"frame\.depth_encoded.*mode"):
        convert.from_frame(bad, "frame")
    bad.CopyFrom(png)
    bad.depth_encoded = png.depth_encoded[: len(png.depth_encoded) // 2]  # truncated
    with pytest.raises(InvalidArgument, match=r"frame\.depth_encoded"):
        convert.from_frame(bad, "frame")
    bad.CopyFrom(png)
    bad.rgb.CopyFrom(raw.rgb)
    with pytest.raises(InvalidArgument, match=r"frame\.rgb_encoded.*either"):
        convert.from_frame(bad, "frame")
