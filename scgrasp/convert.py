"""Conversions between API messages and value types, with validation.

Every decoder takes the field path it reads (e.g. ``"items[2].frame.depth"``) and raises
``InvalidArgument`` naming it, so servicers stay thin and error messages point at the field.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence

import numpy as np
from PIL import Image, UnidentifiedImageError
from scipy.spatial.transform import Rotation

from scgrasp.api.v1 import types_pb2 as pb
from scgrasp.errors import InvalidArgument
from scgrasp.geometry import matrix_to_pose, pose_matrix
from scgrasp.types import Camera, CameraIntrinsics, Grasp, Plane, PointCloud, RGBDFrame, TriMesh

ALLOWED_DTYPES = frozenset(
    {
        "uint8",
        "uint16",
        "int16",
        "int32",
        "int64",
        "uint32",
        "float16",
        "float32",
        "float64",
        "bool",
    }
)
MAX_TENSOR_BYTES = 256 * 1024 * 1024


# --- tensors -----------------------------------------------------------------------------


def to_tensor(array: np.ndarray) -> pb.Tensor:
    """A numpy array as a raw little-endian row-major Tensor."""
    a = np.ascontiguousarray(array)
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    return pb.Tensor(dtype=a.dtype.name, shape=list(a.shape), data=a.tobytes())


def from_tensor(
    t: pb.Tensor,
    field: str,
    *,
    dtype: str | tuple[str, ...] | None = None,
    ndim: int | None = None,
    last_dim: int | None = None,
) -> np.ndarray:
    """Decode a Tensor, checking dtype, rank, last dimension and byte count."""
    if t.dtype not in ALLOWED_DTYPES:
        raise InvalidArgument(f"{field}.dtype", f"unsupported dtype {t.dtype!r}")
    wanted = (dtype,) if isinstance(dtype, str) else dtype
    if wanted is not None and t.dtype not in wanted:
        raise InvalidArgument(f"{field}.dtype", f"expected {' or '.join(wanted)}, got {t.dtype}")
    shape = tuple(int(s) for s in t.shape)
    if any(s < 0 for s in shape):
        raise InvalidArgument(f"{field}.shape", f"negative dimension in {shape}")
    if ndim is not None and len(shape) != ndim:
        raise InvalidArgument(f"{field}.shape", f"expected {ndim} dimensions, got {shape}")
    if last_dim is not None and (not shape or shape[-1] != last_dim):
        raise InvalidArgument(f"{field}.shape", f"last dimension must be {last_dim}, got {shape}")
    dt = np.dtype(t.dtype).newbyteorder("<")
    expected = math.prod(shape) * dt.itemsize
    if expected > MAX_TENSOR_BYTES:
        raise InvalidArgument(f"{field}", f"tensor of {expected} bytes exceeds the limit")
    if len(t.data) != expected:
        raise InvalidArgument(
            f"{field}.data", f"{len(t.data)} bytes do not match shape {shape} of {t.dtype}"
        )
    return np.frombuffer(t.data, dtype=dt).reshape(shape).astype(dt.newbyteorder("="))


def is_empty(t: pb.Tensor) -> bool:
    return not t.dtype and not t.shape and not t.data


# --- poses ---------------------------------------------------------------------------------


def to_pose(m: np.ndarray, frame: str = "world") -> pb.Pose:
    p, q = matrix_to_pose(m)
    return pb.Pose(
        frame=frame,
        position=pb.Vec3(x=p[0], y=p[1], z=p[2]),
        orientation=pb.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
    )


def from_pose(p: pb.Pose, field: str) -> np.ndarray:
    """(4, 4) from a Pose; the quaternion must be finite and unit length (within 1e-3)."""
    pos = np.array([p.position.x, p.position.y, p.position.z])
    q = np.array([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w])
    if not np.all(np.isfinite(pos)):
        raise InvalidArgument(f"{field}.position", "must be finite")
    if not np.all(np.isfinite(q)):
        raise InvalidArgument(f"{field}.orientation", "must be finite")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > 1e-3:
        raise InvalidArgument(f"{field}.orientation", f"quaternion norm {n:.4g} is not 1")
    return pose_matrix(pos, q / n)


# --- camera and frames -----------------------------------------------------------------------


def to_camera(c: Camera) -> pb.Camera:
    k = c.intrinsics
    return pb.Camera(
        intrinsics=pb.CameraIntrinsics(
            width=k.width, height=k.height, fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy
        ),
        camera_to_world=to_pose(c.camera_to_world),
        name=c.name,
    )


def from_camera(c: pb.Camera, field: str) -> Camera:
    k = c.intrinsics
    for name in ("fx", "fy"):
        v = getattr(k, name)
        if not math.isfinite(v) or v <= 0:
            raise InvalidArgument(
                f"{field}.intrinsics.{name}", f"focal length must be > 0, got {v}"
            )
    for name in ("cx", "cy"):
        if not math.isfinite(getattr(k, name)):
            raise InvalidArgument(f"{field}.intrinsics.{name}", "must be finite")
    if k.width <= 0 or k.height <= 0:
        raise InvalidArgument(f"{field}.intrinsics", f"size {k.width}x{k.height} must be positive")
    intr = CameraIntrinsics(k.width, k.height, k.fx, k.fy, k.cx, k.cy)
    return Camera(intr, from_pose(c.camera_to_world, f"{field}.camera_to_world"), c.name)


def depth_to_millimetres(depth: np.ndarray) -> np.ndarray:
    """Metres (NaN / <= 0 = missing) -> uint16 millimetres, 0 = missing (a RealSense z16 image:
    half the bytes of float32, 1 mm steps, at most 65.5 m)."""
    d = np.asarray(depth, dtype=np.float64)
    ok = np.isfinite(d) & (d > 0)
    return np.where(ok, np.clip(np.rint(d * 1e3), 1, 65535), 0).astype(np.uint16)


#: Compressed frame images: rgb as PNG (lossless) or JPEG, depth always as a 16-bit PNG.
IMAGE_FORMATS = ("png", "jpeg")
JPEG_QUALITY = 95
_DEPTH_MODES = ("I;16",)  # how Pillow (>= 11) opens a 16-bit grayscale PNG: uint16 pixels


def encode_image(image: np.ndarray, fmt: str) -> bytes:
    """An (H, W, 3) uint8 or (H, W) uint16 image as a PNG (fast, level 1) or JPEG file."""
    bio = io.BytesIO()
    if fmt == "png":
        Image.fromarray(image).save(bio, "PNG", compress_level=1)
    elif fmt == "jpeg":
        Image.fromarray(image).save(bio, "JPEG", quality=JPEG_QUALITY)
    else:
        raise ValueError(f"image format must be one of {IMAGE_FORMATS}, got {fmt!r}")
    return bio.getvalue()


def decode_image(
    data: bytes, field: str, size: tuple[int, int], formats: tuple[str, ...], modes: tuple[str, ...]
) -> np.ndarray:
    """A PNG / JPEG file (``formats`` as Pillow names them) -> array, checked against the
    expected (height, width) from its header before any pixel is decoded (no image bomb)."""
    try:
        img = Image.open(io.BytesIO(data), formats=list(formats))
    except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError) as e:
        raise InvalidArgument(field, f"not a {' or '.join(formats)} file ({e})") from None
    w, h = img.size
    if w * h * 4 > MAX_TENSOR_BYTES:
        raise InvalidArgument(field, f"image of {w}x{h} pixels exceeds the limit")
    if (h, w) != size:
        raise InvalidArgument(
            field, f"image is {w}x{h}, the camera intrinsics say {size[1]}x{size[0]}"
        )
    if img.mode not in modes:
        raise InvalidArgument(field, f"image mode {img.mode!r}; expected {' or '.join(modes)}")
    try:
        img.load()
    except Exception as e:  # whatever a decoder raises on a client's bytes is the client's error
        raise InvalidArgument(field, f"corrupt {img.format} data ({e})") from None
    return np.asarray(img)


def to_frame(
    f: RGBDFrame, depth_dtype: str = "float32", image_format: str | None = None
) -> pb.RGBDFrame:
    """``depth_dtype``: "float32" metres, or "uint16" millimetres (``depth_to_millimetres``).
    ``image_format`` "png" or "jpeg": the rgb image compressed so (``rgb_encoded``) and the
    depth as a 16-bit PNG of millimetres (``depth_encoded``, whatever ``depth_dtype``)."""
    if depth_dtype not in ("float32", "uint16"):
        raise ValueError(f"depth_dtype must be float32 or uint16, got {depth_dtype!r}")
    msg = pb.RGBDFrame(camera=to_camera(f.camera), stamp_s=f.stamp_s, frame_id=f.frame_id)
    rgb = np.ascontiguousarray(f.rgb, dtype=np.uint8)
    if image_format is not None:
        msg.rgb_encoded = encode_image(rgb, image_format)
        msg.depth_encoded = encode_image(depth_to_millimetres(f.depth), "png")
        return msg
    depth = depth_to_millimetres(f.depth) if depth_dtype == "uint16" else f.depth.astype(np.float32)
    msg.rgb.CopyFrom(to_tensor(rgb))
    msg.depth.CopyFrom(to_tensor(depth))
    return msg


def _one_of(f: pb.RGBDFrame, field: str, name: str) -> bool:
    """Whether image ``name`` comes encoded (``<name>_encoded``) rather than as its Tensor."""
    encoded = bool(getattr(f, f"{name}_encoded"))
    if encoded and not is_empty(getattr(f, name)):
        raise InvalidArgument(f"{field}.{name}_encoded", f"set either {name} or {name}_encoded")
    return encoded


def from_frame(f: pb.RGBDFrame, field: str) -> RGBDFrame:
    """Decode and check an RGB-D frame: sizes agree with each other and the intrinsics; each
    image raw (Tensor) or encoded (PNG / JPEG bytes)."""
    rgb_encoded = _one_of(f, field, "rgb")
    depth_encoded = _one_of(f, field, "depth")
    camera = from_camera(f.camera, f"{field}.camera")
    k = camera.intrinsics
    size = (k.height, k.width)
    if rgb_encoded:
        rgb = decode_image(f.rgb_encoded, f"{field}.rgb_encoded", size, ("PNG", "JPEG"), ("RGB",))
    else:
        rgb = from_tensor(f.rgb, f"{field}.rgb", dtype="uint8", ndim=3, last_dim=3)
    if depth_encoded:
        depth = decode_image(
            f.depth_encoded, f"{field}.depth_encoded", size, ("PNG",), _DEPTH_MODES
        )
    else:
        depth = from_tensor(
            f.depth, f"{field}.depth", dtype=("float32", "float64", "uint16"), ndim=2
        )
    if rgb.shape[:2] != depth.shape:
        raise InvalidArgument(
            f"{field}.depth", f"size {depth.shape} differs from rgb size {rgb.shape[:2]}"
        )
    if size != depth.shape:
        raise InvalidArgument(
            f"{field}.camera.intrinsics",
            f"size {k.width}x{k.height} differs from the image {depth.shape[1]}x{depth.shape[0]}",
        )
    if depth.dtype == np.uint16:  # millimetres, 0 = missing
        depth = np.where(depth > 0, depth.astype(np.float32) * 1e-3, np.float32(np.nan))
    depth = depth.astype(np.float32)
    if not np.any(np.isfinite(depth) & (depth > 0)):
        raise InvalidArgument(f"{field}.depth", "no valid depth pixel (all missing, NaN or <= 0)")
    return RGBDFrame(rgb, depth, camera, f.stamp_s, f.frame_id)


# --- clouds, meshes, planes, grasps ----------------------------------------------------------


def to_cloud(c: PointCloud) -> pb.PointCloud:
    msg = pb.PointCloud(frame=c.frame, points=to_tensor(c.points.astype(np.float32)))
    if c.normals is not None:
        msg.normals.CopyFrom(to_tensor(c.normals.astype(np.float32)))
    if c.colors is not None:
        msg.colors.CopyFrom(to_tensor(c.colors.astype(np.uint8)))
    return msg


def from_cloud(
    c: pb.PointCloud, field: str, *, min_points: int = 1, max_points: int = 1_000_000
) -> PointCloud:
    """Decode a cloud; points must be finite and their count within [min_points, max_points]."""
    pts = from_tensor(c.points, f"{field}.points", dtype=("float32", "float64"), ndim=2, last_dim=3)
    n = len(pts)
    if n < min_points:
        raise InvalidArgument(f"{field}.points", f"{n} points, at least {min_points} needed")
    if n > max_points:
        raise InvalidArgument(f"{field}.points", f"{n} points exceed the limit of {max_points}")
    if not np.all(np.isfinite(pts)):
        raise InvalidArgument(f"{field}.points", "contains NaN or infinite values")
    normals = colors = None
    if not is_empty(c.normals):
        normals = from_tensor(
            c.normals, f"{field}.normals", dtype=("float32", "float64"), ndim=2, last_dim=3
        )
        if len(normals) != n:
            raise InvalidArgument(f"{field}.normals", f"{len(normals)} normals for {n} points")
        if not np.all(np.isfinite(normals)):
            raise InvalidArgument(f"{field}.normals", "contains NaN or infinite values")
        normals = normals.astype(np.float32)
    if not is_empty(c.colors):
        colors = from_tensor(c.colors, f"{field}.colors", dtype="uint8", ndim=2, last_dim=3)
        if len(colors) != n:
            raise InvalidArgument(f"{field}.colors", f"{len(colors)} colours for {n} points")
    return PointCloud(pts.astype(np.float32), normals, colors, c.frame or "world")


def to_mesh(vertices: np.ndarray, faces: np.ndarray, frame: str = "world") -> pb.Mesh:
    return pb.Mesh(
        frame=frame,
        vertices=to_tensor(np.asarray(vertices, dtype=np.float32)),
        faces=to_tensor(np.asarray(faces, dtype=np.int32)),
    )


def from_mesh(m: pb.Mesh, field: str, *, max_faces: int = 2_000_000) -> TriMesh:
    v = from_tensor(
        m.vertices, f"{field}.vertices", dtype=("float32", "float64"), ndim=2, last_dim=3
    )
    f = from_tensor(
        m.faces, f"{field}.faces", dtype=("int32", "int64", "uint32"), ndim=2, last_dim=3
    )
    if len(v) < 4 or len(f) < 4:
        raise InvalidArgument(field, f"{len(v)} vertices / {len(f)} faces: too few for a solid")
    if len(f) > max_faces:
        raise InvalidArgument(f"{field}.faces", f"{len(f)} faces exceed the limit {max_faces}")
    if not np.all(np.isfinite(v)):
        raise InvalidArgument(f"{field}.vertices", "contains NaN or infinite values")
    if f.min() < 0 or f.max() >= len(v):
        raise InvalidArgument(f"{field}.faces", "index out of range of the vertices")
    return TriMesh(v.astype(np.float32), f.astype(np.int32), m.frame or "world")


def to_plane(p: Plane) -> pb.Plane:
    n = p.normal
    return pb.Plane(frame=p.frame, normal=pb.Vec3(x=n[0], y=n[1], z=n[2]), offset=p.offset)


def from_plane(p: pb.Plane, field: str) -> Plane:
    n = np.array([p.normal.x, p.normal.y, p.normal.z])
    norm = float(np.linalg.norm(n))
    if not np.isfinite(norm) or norm < 1e-9 or not math.isfinite(p.offset):
        raise InvalidArgument(f"{field}.normal", "must be a finite non-zero vector")
    return Plane(n / norm, p.offset / norm, p.frame or "world")


def to_grasp(g: Grasp) -> pb.Grasp:
    return pb.Grasp(pose=to_pose(g.pose, g.frame), width=g.width, score=g.score, gripper=g.gripper)


def from_grasp(g: pb.Grasp, field: str) -> Grasp:
    pose = from_pose(g.pose, f"{field}.pose")
    if not math.isfinite(g.width) or g.width < 0:
        raise InvalidArgument(f"{field}.width", f"must be >= 0, got {g.width}")
    if not math.isfinite(g.score):
        raise InvalidArgument(f"{field}.score", "must be finite")
    return Grasp(
        pose, float(g.width), float(g.score), g.gripper or "franka", g.pose.frame or "world"
    )


def from_grasps(msgs: Sequence[pb.Grasp], field: str) -> list[Grasp]:
    """``[from_grasp(g, f"{field}[{i}]") for i, g in enumerate(msgs)]``, the same checks and
    errors (the first bad grasp's), vectorised: 64 grasps in ~0.7 ms instead of ~4.4 ms of
    Python, which the orchestrator's threads spent holding the GIL its refusals wait for."""
    if not msgs:
        return []
    a = np.array(
        [
            (
                g.pose.position.x,
                g.pose.position.y,
                g.pose.position.z,
                g.pose.orientation.x,
                g.pose.orientation.y,
                g.pose.orientation.z,
                g.pose.orientation.w,
                g.width,
                g.score,
            )
            for g in msgs
        ],
        dtype=float,
    )
    pos, q, width, score = a[:, :3], a[:, 3:7], a[:, 7], a[:, 8]
    norm = np.linalg.norm(q, axis=1)
    bad = (
        ~np.isfinite(pos).all(1)
        | ~np.isfinite(q).all(1)
        | ~(np.abs(norm - 1.0) <= 1e-3)
        | ~(np.isfinite(width) & (width >= 0))
        | ~np.isfinite(score)
    )
    if bad.any():
        i = int(np.argmax(bad))
        from_grasp(msgs[i], f"{field}[{i}]")  # raises the one-grasp error
        raise InvalidArgument(f"{field}[{i}]", "invalid grasp")  # (not reached)
    m = np.tile(np.eye(4), (len(msgs), 1, 1))
    m[:, :3, :3] = Rotation.from_quat(q / norm[:, None]).as_matrix()
    m[:, :3, 3] = pos
    return [
        Grasp(m[i], float(w), float(sc), g.gripper or "franka", g.pose.frame or "world")
        for i, (g, w, sc) in enumerate(zip(msgs, width, score, strict=True))
    ]


# --- masks ---------------------------------------------------------------------------------


def encode_mask(mask: np.ndarray) -> pb.Mask:
    """Run-length encode an (H, W) bool mask, row-major, runs alternating 0/1 starting with 0."""
    flat = np.asarray(mask, dtype=bool).ravel()
    change = np.flatnonzero(np.diff(flat.astype(np.int8))) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    counts = np.diff(bounds).tolist()
    if flat.size and flat[0]:
        counts = [0, *counts]
    return pb.Mask(height=mask.shape[0], width=mask.shape[1], counts=counts)


def decode_mask(m: pb.Mask, field: str = "mask") -> np.ndarray:
    """(H, W) bool from a run-length encoded mask."""
    counts = np.asarray(m.counts, dtype=np.int64)
    if m.height <= 0 or m.width <= 0 or counts.sum() != m.height * m.width:
        raise InvalidArgument(field, f"counts sum to {counts.sum()}, not {m.height}x{m.width}")
    values = np.arange(len(counts)) % 2 == 1
    return np.repeat(values, counts).reshape(m.height, m.width)
