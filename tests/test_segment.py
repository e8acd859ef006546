"""The segment service on a real server (port 0): the paper's prompts on layouts A and B pick the
right objects, bad requests get INVALID_ARGUMENT naming the field, and the server keeps serving."""

from __future__ import annotations

import time

import grpc
import numpy as np
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from scgrasp import convert
from scgrasp.api.v1 import segment_pb2 as pb
from scgrasp.api.v1 import segment_pb2_grpc
from scgrasp.server import ServerConfig
from scgrasp.server.runner import channel_options
from scgrasp.types import Camera, CameraIntrinsics, RGBDFrame
from services.segment.core import Segmenter, fuse_category
from services.segment.grounding import Grounder
from services.segment.server import SegmentConfig, start

MB = 64 * 1024 * 1024


def _frame(scene_frame) -> RGBDFrame:
    k = scene_frame.intrinsics
    cam = Camera(
        CameraIntrinsics(k.width, k.height, k.fx, k.fy, k.cx, k.cy), scene_frame.cam_to_world
    )
    return RGBDFrame(scene_frame.rgb, scene_frame.depth.astype(np.float32), cam)


@pytest.fixture(scope="module")
def scenes():
    """Layout A (pringles can, wooden block) and B (hammer, bowl, apple, bottle) frames with
    ground truth, normal clutter, depth noise on."""
    from services.executor.camera import Camera as ExecCamera
    from services.executor.scene import SceneBuilder, SceneSpec, render_scene
    from services.executor.world import World

    world, cam = World(), ExecCamera()
    builder = SceneBuilder(world, cam)
    out = {}
    for layout, seed in (("A", 11), ("B", 12)):
        scene = builder.build(SceneSpec(seed, layout, "normal", target=None))
        out[layout] = (scene, render_scene(cam, world, scene))
    world.close()
    return out


@pytest.fixture(scope="module")
def server():
    handle = start(SegmentConfig(server=ServerConfig(port=0)))
    with grpc.insecure_channel(handle.address) as ch:
        health = health_pb2_grpc.HealthStub(ch)
        req = health_pb2.HealthCheckRequest(
            service=pb.DESCRIPTOR.services_by_name["SegmentService"].full_name
        )
        deadline = time.monotonic() + 30
        while health.Check(req).status != health_pb2.HealthCheckResponse.SERVING:
            assert time.monotonic() < deadline, "segment never became SERVING"
            time.sleep(0.05)
    yield handle
    handle.stop(0)


@pytest.fixture(scope="module")
def stub(server):
    ch = grpc.insecure_channel(server.address, options=channel_options(MB))
    yield segment_pb2_grpc.SegmentServiceStub(ch)
    ch.close()


def _prompt(obj) -> str:
    """The paper's style of prompt: the object's label, with its colour for plain labels."""
    if obj.label in ("pringles can", "wooden block", "mallet"):
        return obj.label
    return f"{obj.color_name} {obj.label}"


def test_paper_prompts_pick_the_targets(stub, scenes):
    for layout, (scene, frame) in scenes.items():
        targets = [o for o in scene.objects if o.is_target and o.visible_fraction > 0.2]
        prompts = [_prompt(o) for o in targets]
        req = pb.SegmentRequest(
            items=[pb.SegmentItem(frame=convert.to_frame(_frame(frame)), prompts=prompts)],
            with_point_cloud=True,
        )
        res = stub.Segment(req, timeout=30).results[0]
        assert len(res.prompts) == len(prompts)
        for obj, pr in zip(targets, res.prompts, strict=True):
            assert pr.instances, f"{layout} {pr.prompt!r}: {pr.error.message}"
            inst = pr.instances[0]
            mask = convert.decode_mask(inst.mask)
            gt = frame.seg == obj.body
            iou = (mask & gt).sum() / (mask | gt).sum()
            assert iou > 0.8, f"{layout} {pr.prompt!r}: IoU {iou:.3f}"
            assert inst.category == obj.category, f"{pr.prompt!r}: {inst.category}"
            assert set(inst.shape_category_scores) == set(inst.category_scores)
            assert 0 <= inst.score <= 1 and inst.matched_phrase
            cloud = convert.from_cloud(inst.cloud, "cloud")
            assert len(cloud.points) > 50 and cloud.frame == "world"
            assert np.percentile(cloud.points[:, 2], 5) > -0.01  # on or above the table (z=0)
            rim = convert.from_cloud(inst.rim, "rim", min_points=0)  # the dropped rim, apart
            assert rim.frame == "world" and rim.points.shape[1:] == (3,)
        assert res.timings.seconds["total"] > 0


def _item(frame: RGBDFrame, prompts=("red bowl",)) -> pb.SegmentItem:
    return pb.SegmentItem(frame=convert.to_frame(frame), prompts=list(prompts))


@pytest.mark.parametrize(
    "case,field",
    [
        ("size", "items[0].frame.depth"),
        ("no_prompts", "items[0].prompts"),
        ("long_prompt", "items[0].prompts[0]"),
        ("nan_depth", "items[0].frame.depth"),
        ("zero_focal", "items[0].frame.camera.intrinsics.fx"),
        ("no_items", "items"),
    ],
)
def test_bad_inputs_are_invalid_argument(stub, scenes, case, field):
    frame = _frame(scenes["A"][1])
    item = _item(frame)
    if case == "size":
        item.frame.depth.CopyFrom(convert.to_tensor(frame.depth[:-10]))
    elif case == "no_prompts":
        del item.prompts[:]
    elif case == "long_prompt":
        item.prompts[0] = "x" * 10_000
    elif case == "nan_depth":
        item.frame.depth.CopyFrom(convert.to_tensor(np.full_like(frame.depth, np.nan)))
    elif case == "zero_focal":
        item.frame.camera.intrinsics.fx = 0.0
    req = pb.SegmentRequest(items=[] if case == "no_items" else [item])
    with pytest.raises(grpc.RpcError) as e:
        stub.Segment(req, timeout=10)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert field in e.value.details()
    # still serving afterwards
    ok = stub.Segment(pb.SegmentRequest(items=[_item(frame, ["pringles can"])]), timeout=30)
    assert ok.results[0].prompts[0].instances


def test_unknown_words_never_crash(stub, scenes):
    frame = _frame(scenes["B"][1])
    req = pb.SegmentRequest(
        items=[_item(frame, ["xyzzy plugh", "purple elephant", "mallet"])], max_instances=3
    )
    res = stub.Segment(req, timeout=30).results[0]
    nonsense = res.prompts[0]
    assert not nonsense.instances and "NOT_FOUND" in nonsense.error.message
    assert len(res.prompts[2].instances) >= 1


def test_an_item_that_fails_unexpectedly_fails_only_itself(stub, scenes, monkeypatch):
    """A fault injected into one item (no real frame is known to crash the segmenter): its
    result carries INTERNAL naming it, the other item is segmented."""
    real = Segmenter.segment

    def faulty(self, frame, prompts, *args, **kw):
        if prompts[0] == "poison":
            raise RuntimeError("injected fault")
        return real(self, frame, prompts, *args, **kw)

    monkeypatch.setattr(Segmenter, "segment", faulty)
    frame = _frame(scenes["A"][1])
    req = pb.SegmentRequest(items=[_item(frame, ["poison"]), _item(frame, ["pringles can"])])
    res = stub.Segment(req, timeout=30).results
    assert res[0].error.code == grpc.StatusCode.INTERNAL.value[0]
    assert "items[0]" in res[0].error.message and "RuntimeError" in res[0].error.message
    assert res[1].error.code == 0 and res[1].prompts[0].instances


def test_grounding_parses_synonyms_and_instance_words():
    g = Grounder()
    assert g.parse("pringles can").category == "can"
    assert g.parse("Pringles").category == "can"
    p = g.parse("navy blue bottle")
    assert p.category == "bottle" and p.colors == ("navy blue",)
    assert g.parse("wooden block").size is not None
    assert g.parse("mallet").category == "hammer"
    assert g.parse("soda can").category == "can"
    assert g.parse("water bottle").category == "bottle"
    assert g.parse("cereal box").category == "box"
    assert g.parse("gray bowl").colors == ("grey",)
    assert g.parse("red bwol").category == "bowl"  # typo
    assert g.parse("zzz qqq").unknown == ("zzz", "qqq")


def test_a_category_the_prompt_names_outweighs_an_unsure_shape():
    shape = {"apple": 0.05, "bottle": 0.6, "bowl": 0.05, "box": 0.05, "can": 0.2, "hammer": 0.05}
    fused = fuse_category(shape, "can")  # "soda can"
    assert max(fused, key=fused.get) == "can" and fused["can"] > 0.9
    assert abs(sum(fused.values()) - 1) < 1e-6
    assert fuse_category(shape, None) == shape  # "the red one": the shape decides
    sure = {**{c: 1e-4 for c in shape}, "bottle": 0.9995}
    assert max(fuse_category(sure, "can"), key=fuse_category(sure, "can").get) == "bottle"


def test_fast_segmenter_helpers_match_their_plain_versions():
    """The vectorised helpers of ``GeometricBackend`` compute exactly what the plain whole-image
    versions do (the category model is trained on features of their output)."""
    from services.segment import backends as be
    from services.segment.grounding import srgb_to_lab

    rng = np.random.default_rng(0)
    h, w = 37, 41
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    assert np.array_equal(be._lab(rgb), srgb_to_lab(rgb))
    # normals at some pixels == np.cross of the whole image's central differences
    pts = rng.normal(size=(h, w, 3)).astype(np.float32)
    idx = np.flatnonzero(rng.random((h, w)) < 0.3)
    du, dv = np.full_like(pts, np.nan), np.full_like(pts, np.nan)
    du[:, 2:-2] = pts[:, 4:] - pts[:, :-4]
    dv[2:-2] = pts[4:] - pts[:-4]
    n = np.cross(du, dv)
    ref = (n / np.linalg.norm(n, axis=-1, keepdims=True)).reshape(-1, 3)[idx].T
    assert np.array_equal(be._normals(pts, idx), ref, equal_nan=True)
    # 4-neighbour pairs == brute force
    a, b = be._neighbour_pairs(idx, w)
    on = set(idx.tolist())
    want = {(i, i + 1) for i in on if i % w != w - 1 and i + 1 in on}
    want |= {(i, i + w) for i in on if i + w in on}
    assert set(zip(idx[a].tolist(), idx[b].tolist(), strict=True)) == want
    # radius outliers: the dense voxel grid == the sorted voxel keys
    cloud = np.concatenate([rng.normal(0, 0.01, (2000, 3)), rng.uniform(-0.3, 0.3, (50, 3))])
    cloud = cloud.astype(np.float32)
    dense = be._radius_outliers(cloud, 0.01, 4)
    assert np.array_equal(dense, be._radius_outliers(cloud, 0.01, 4, max_cells=0))
    assert dense[:2000].all() and (~dense[2000:]).sum() >= 45  # the blob stays, strays go
    # relabelling
    assert be._compact(np.array([5, -1, 2, 5, 9, 2])).tolist() == [1, -1, 0, 1, 2, 0]
    joined = be._join(np.array([0, 1, 2, 3, -1]), 4, np.array([3]), np.array([1]))
    assert joined.tolist() == [0, 1, 2, 1, -1]


def test_absent_prompts_name_objects_the_scene_does_not_hold():
    """bench segment's absent-object prompts: a colour that is there with a category that is
    not, and a category that is there with a colour none of its objects has (nor a near one)."""
    from types import SimpleNamespace

    from benchmarks.segment import absent_prompts
    from services.segment.grounding import COLOR_ALIASES

    objs = [
        SimpleNamespace(category="can", color_name="red"),
        SimpleNamespace(category="can", color_name="dark red"),
        SimpleNamespace(category="bowl", color_name="blue"),
    ]
    for seed in range(20):
        p = absent_prompts(objs, np.random.default_rng(seed))
        color, cat = p["other_category"].rsplit(" ", 1)
        assert color in ("red", "dark red", "blue") and cat not in ("can", "bowl")
        color, cat = p["other_colour"].split(" ", 1)
        have = [o.color_name for o in objs if o.category == cat]
        assert have and not set(have) & set(COLOR_ALIASES.get(color, (color,)))
        assert color not in ("red", "brown") or cat != "can"  # named by "red" / "dark red"


def test_kind_words_pick_the_kind_of_object_the_prompt_names():
    """Two bottles and two hammers of different kinds in one rendered scene: "glass bottle" and
    "water bottle", "claw hammer" and "club hammer" each ground to their own object (the label
    model, ``label_model.pt``, loaded with weights_only), and the words parse to their kinds."""
    from services.executor.camera import Camera as ExecCamera
    from services.executor.scene import ObjectRequest, SceneBuilder, SceneSpec, render_scene
    from services.executor.world import World
    from services.segment.category_model import LabelClassifier, load_labels
    from services.segment.core import Segmenter

    g = Grounder()
    assert g.parse("brown claw hammer").kind == "claw hammer"
    assert g.parse("ball peen hammer").kind == "ball-peen hammer"
    assert g.parse("milk carton").kind == "juice carton"
    assert g.parse("green bottle").kind is None  # a plain category word names no kind
    kinds = load_labels()
    assert isinstance(kinds, LabelClassifier) and g.kinds is not None
    hammers = {"claw hammer", "ball-peen hammer", "club hammer", "mallet"}
    assert set(kinds.labels("hammer")) == hammers

    objs = (
        ObjectRequest("bottle", seed=31, variant="long_neck"),
        ObjectRequest("bottle", seed=32, variant="water"),
        ObjectRequest("hammer", seed=33, variant="claw"),
        ObjectRequest("hammer", seed=34, variant="club"),
    )
    world, cam = World(), ExecCamera()
    scene = SceneBuilder(world, cam).build(SceneSpec(5, "random", "easy", objects=objs))
    raw = render_scene(cam, world, scene)
    world.close()
    frame = _frame(raw)
    prompts = ["glass bottle", "water bottle", "claw hammer", "club hammer"]
    out = Segmenter().segment(frame, prompts)
    for prompt, obj, res in zip(prompts, scene.objects, out.prompts, strict=True):
        assert res.instances, (prompt, res.error)
        ids, counts = np.unique(raw.seg[res.instances[0].mask], return_counts=True)
        assert int(ids[np.argmax(counts)]) == obj.body, prompt


def _can_purities(props, seg, bodies) -> list[tuple[int, float]]:
    """(body, fraction of the mask) of the main one of ``bodies`` in each proposal holding any."""
    out = []
    for prop in props:
        ids, counts = np.unique(seg[prop.mask], return_counts=True)
        sel = np.isin(ids, list(bodies))
        if sel.any():
            k = int(np.argmax(np.where(sel, counts, 0)))
            out.append((int(ids[k]), counts[k] / counts.sum()))
    return out


def test_touching_cans_of_one_colour_are_two_instances():
    """Two identical red cans standing with their tops touching (0.5 mm apart) at several
    bearings around the first: the pixel graph joins them (depth noise is as large as the gap at
    the contact; the split switched off shows it), and the neck split of the footprint gives two
    regions, each of one can. "red pringles can" then grounds to one whole can."""
    from dataclasses import replace

    from services.executor.camera import Camera as ExecCamera
    from services.executor.scene import ObjectRequest, SceneBuilder, SceneSpec, render_scene
    from services.executor.world import World
    from services.segment.backends import GeometricBackend, GeometricParams
    from services.segment.core import Segmenter

    world, cam = World(), ExecCamera()
    can = ObjectRequest("can", seed=41, variant="pringles")
    scene = SceneBuilder(world, cam).build(SceneSpec(7, "random", "easy", objects=(can, can)))
    a, b = scene.objects
    radius = float(np.ptp(a.model.mesh.vertices[:, 0])) / 2
    view = a.pose[:2, 3] - render_scene(cam, world, scene).cam_to_world[:2, 3]
    view /= np.linalg.norm(view)
    on, off = GeometricBackend(), GeometricBackend(replace(GeometricParams(), split_cell=0.0))
    segmenter = Segmenter(backend=on)
    try:
        for deg in (0, 90, 150, 240):
            t = np.deg2rad(deg)
            d = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]) @ view
            pose = a.pose.copy()
            pose[:2, 3] += d * (2 * radius + 0.0005)
            world.set_object_pose(b.body, pose)
            raw = render_scene(cam, world, scene)
            frame = _frame(raw)
            bodies = {a.body, b.body}
            assert len(_can_purities(off.propose(frame), raw.seg, bodies)) == 1, deg  # joined
            split = _can_purities(on.propose(frame), raw.seg, bodies)
            assert {i for i, _ in split} == bodies and min(q for _, q in split) > 0.97, deg
            res = segmenter.segment(frame, ["red pringles can"]).prompts[0]
            assert res.instances, res.error
            ids, counts = np.unique(raw.seg[res.instances[0].mask], return_counts=True)
            assert int(ids[np.argmax(counts)]) in bodies and counts.max() / counts.sum() > 0.97
            assert res.instances[0].category == "can"
    finally:
        world.close()


def test_neck_split_needs_two_wide_blobs_and_seen_empty_notches():
    """``_neck_parts`` on synthetic footprints: two touching disks split when the camera sees
    the notches empty and stay whole when an occluder hides them; a hammer (its handle rises
    into its head), a bottle lying down and two separate blobs (an occluded object's pieces)
    never split."""
    from services.segment.backends import _neck_parts

    g = np.mgrid[-0.2:0.2:0.001, -0.2:0.2:0.001].reshape(2, -1).T

    def cloud(inside):
        xy = g[inside(g[:, 0], g[:, 1])]
        return np.c_[xy, np.full(len(xy), 0.1)]

    def split(pts, seen=True):
        part = _neck_parts(pts, 0.002, 0.02, 0.45, lambda _: seen)
        return len(np.unique(part[part > 0]))

    r = 0.035
    disks = cloud(lambda x, y: ((x + r) ** 2 + y**2 < r**2) | ((x - r - 5e-4) ** 2 + y**2 < r**2))
    assert split(disks) == 2
    assert split(disks, seen=False) == 0
    part = _neck_parts(disks, 0.002, 0.02, 0.45, lambda _: True)
    assert np.all(part[disks[:, 0] < -0.005] == part[np.argmin(disks[:, 0])])
    hammer = cloud(
        lambda x, y: (
            ((np.abs(y) < 0.013) & (x > -0.15) & (x < 0.12))
            | ((np.abs(x - 0.12) < 0.02) & (np.abs(y) < 0.055))
        )
    )
    bottle = cloud(
        lambda x, y: (
            ((np.abs(y) < 0.035) & (np.abs(x) < 0.09))
            | ((np.abs(y) < 0.013) & (x > 0) & (x < 0.15))
        )
    )
    apart = cloud(lambda x, y: ((x + 0.06) ** 2 + y**2 < r**2) | ((x - 0.06) ** 2 + y**2 < r**2))
    assert split(hammer) == 0 and split(bottle) == 0 and split(apart) == 0


def test_an_instance_carries_its_masks_dropped_rim_apart_from_its_cloud(scenes):
    """Normal clutter with depth noise: the camera drops the depth along every silhouette, so an
    instance's mask covers pixels without depth. Those within ``rim_fill_px`` (4) of a pixel
    with depth come back as ``Instance.rim``, at their nearest mask pixel's depth: each next to
    the object's own observed points (within 1 cm), while the mask, the cloud and the category
    are exactly those without the rim (``rim_fill_px`` 0)."""
    from scipy.spatial import cKDTree

    scene, frame_ = scenes["B"]
    frame = _frame(frame_)
    prompts = [_prompt(o) for o in scene.objects if o.visible_fraction > 0.2]
    with_rim = Segmenter().segment(frame, prompts).prompts
    plain = Segmenter(rim_fill_px=0).segment(frame, prompts).prompts
    gains = []
    for f, p in zip(with_rim, plain, strict=True):
        assert len(f.instances) == len(p.instances) == 1, f.prompt
        a, b = f.instances[0], p.instances[0]
        assert np.array_equal(a.mask, b.mask) and np.array_equal(a.points, b.points)
        assert a.category == b.category and len(b.rim) == 0
        assert a.rim.dtype == np.float32 and a.rim.shape[1:] == (3,)
        if len(a.rim):
            assert cKDTree(b.points).query(a.rim)[0].max() < 0.01
        gains.append(len(a.rim) / len(b.points))
    assert len(gains) >= 3 and max(gains) > 0.05, gains
    no_cloud = Segmenter().segment(frame, prompts, with_cloud=False).prompts
    assert all(len(pr.instances[0].rim) == 0 for pr in no_cloud)
