"""The whole stack on loopback as real servers: one Pick end to end, batching under concurrent
load, deadlines, cancellation, bad input, and a downstream service that stops and comes back."""

import threading
import time
import urllib.request

import grpc
import pytest

from orchestrator.clients import make_channel
from orchestrator.config import StageBatching
from orchestrator.stack import start_stack
from scgrasp import convert
from scgrasp.api.v1 import executor_pb2 as epb
from scgrasp.api.v1 import executor_pb2_grpc, orchestrator_pb2_grpc
from scgrasp.api.v1 import orchestrator_pb2 as opb
from scgrasp.server import ServerConfig

pytestmark = pytest.mark.slow
PROMPT = "green apple"  # layout B, seed 5, normal clutter (the apple checkpoint is committed)


@pytest.fixture(scope="module")
def stack():
    wide = StageBatching(max_batch_size=8, max_delay_ms=150.0)
    s = start_stack(metrics=True, batching={"segment": wide, "complete": wide, "grasp": wide})
    ex = executor_pb2_grpc.ExecutorServiceStub(make_channel(s.handles["executor"].address))
    ex.Reset(epb.ResetRequest(seed=5, layout="B", clutter=epb.CLUTTER_NORMAL), timeout=120)
    frame = ex.Capture(epb.CaptureRequest(), timeout=30).frame
    orch = orchestrator_pb2_grpc.OrchestratorServiceStub(make_channel(s.address))
    yield s, ex, orch, frame
    s.stop()


def _plan(frame, completion=opb.COMPLETION_OFF, prompt=PROMPT):
    return opb.PlanRequest(
        frame=frame, prompt=prompt, options=opb.PlanOptions(completion=completion)
    )


def test_plan_with_completion_returns_mesh_and_ranked_grasps(stack):
    _, _, orch, frame = stack
    r = orch.PlanGrasps(_plan(frame, opb.COMPLETION_ON), timeout=120)
    assert r.category == "apple"
    assert r.completed.faces.shape and r.completed.faces.shape[0] > 100
    assert 1 <= len(r.grasps) <= 5 and len(r.in_cone) == len(r.grasps)
    # the paper's ranking: in-cone grasps first
    assert list(r.in_cone) == sorted(r.in_cone, reverse=True)
    for key in ("segment", "complete", "grasp", "rank", "total"):
        assert key in r.timings.seconds


def test_the_segmented_rim_reaches_the_complete_service(stack, monkeypatch):
    """The segment service's ``Instance.rim`` (the mask's pixels whose depth the camera dropped)
    travels to the complete service as ``CompleteItem.rim``: on a capture with the camera's depth
    noise, the complete service (in this process) receives rim points next to the object's
    observed ones."""
    from scipy.spatial import cKDTree

    from services.complete import servicer

    seen, decode = [], servicer.observation_from_pb

    def spy(item, field, max_hypotheses):
        obs = decode(item, field, max_hypotheses)
        seen.append(obs)
        return obs

    monkeypatch.setattr(servicer, "observation_from_pb", spy)
    _, ex, orch, _ = stack
    noisy = ex.Capture(epb.CaptureRequest(depth_noise=True), timeout=30).frame
    orch.PlanGrasps(_plan(noisy, opb.COMPLETION_ON), timeout=120)
    assert len(seen) == 1 and seen[0].rim is not None and len(seen[0].rim) > 20
    assert cKDTree(seen[0].points).query(seen[0].rim)[0].max() < 0.01


def test_plan_accepts_depth_in_millimetres(stack):
    _, _, orch, frame = stack
    mm = convert.to_frame(convert.from_frame(frame, "frame"), "uint16")
    assert mm.depth.dtype == "uint16"
    r = orch.PlanGrasps(_plan(mm), timeout=120)
    assert r.category == "apple" and len(r.grasps) >= 1


def test_plan_accepts_compressed_images(stack):
    """A PNG-compressed frame (lossless) segments to the same mask as the raw one; a broken
    image is INVALID_ARGUMENT naming its field, and the stack still serves."""
    _, _, orch, frame = stack
    png = convert.to_frame(convert.from_frame(frame, "frame"), image_format="png")
    assert png.ByteSize() * 4 < frame.ByteSize()
    raw = orch.PlanGrasps(_plan(frame, opb.COMPLETION_OFF), timeout=120)
    small = orch.PlanGrasps(_plan(png, opb.COMPLETION_OFF), timeout=120)
    assert small.category == raw.category and list(small.mask.counts) == list(raw.mask.counts)
    png.depth_encoded = png.depth_encoded[:1000]
    with pytest.raises(grpc.RpcError) as e:
        orch.PlanGrasps(_plan(png, opb.COMPLETION_OFF), timeout=60)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "frame.depth_encoded" in e.value.details()
    assert orch.PlanGrasps(_plan(frame, opb.COMPLETION_OFF), timeout=120).grasps


def test_concurrent_requests_form_batches(stack):
    s, _, orch, frame = stack
    errors = []

    def call():
        try:
            orch.PlanGrasps(_plan(frame), timeout=120)
        except grpc.RpcError as e:
            errors.append(e.code())

    threads = [threading.Thread(target=call) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    port = s.handles["orchestrator"].metrics_port
    text = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics").read().decode()
    line = next(
        x
        for x in text.splitlines()
        if x.startswith('scgrasp_stage_batch_size_bucket{category="",le="1.0",stage="segment"}')
    )
    count = next(
        x
        for x in text.splitlines()
        if x.startswith('scgrasp_stage_batch_size_count{category="",stage="segment"}')
    )
    singles, batches = float(line.split()[-1]), float(count.split()[-1])
    assert batches > singles, "no segment batch larger than one formed under concurrent load"
    assert "grpc_server_handled_total" in text


def test_pick_end_to_end(stack):
    _, ex, orch, _ = stack
    ex.Reset(epb.ResetRequest(seed=5, layout="B", clutter=epb.CLUTTER_NORMAL), timeout=120)
    r = orch.Pick(opb.PickRequest(prompt=PROMPT), timeout=300)
    assert r.success, [(a.outcome, a.detail) for a in r.attempts]
    held = next(a.held_object_id for a in r.attempts if a.outcome == epb.OUTCOME_SUCCESS)
    scene = ex.GetGroundTruth(epb.GroundTruthRequest(), timeout=30).scene
    assert next(o for o in scene.objects if o.id == held).category == "apple"


TRIED = (epb.OUTCOME_COLLISION, epb.OUTCOME_GRASP_FAILED, epb.OUTCOME_SUCCESS)


def _executed(attempts) -> bool:
    return any(a.outcome in TRIED for a in attempts)


def _check_chain(r, no_fallback: bool) -> str:
    """The Pick chain's invariants; returns which stage executed a grasp (or "none")."""
    if no_fallback:  # the paper's protocol: the top K only
        assert not r.more_grasps and not r.fallback_grasps
        return "top" if _executed(r.attempts) else "none"
    if _executed(r.attempts):
        assert not r.more_grasps and not r.fallback_grasps
        return "top"
    assert len(r.more_attempts) == len(r.more_grasps) <= 5
    if _executed(r.more_attempts):
        assert not r.fallback_grasps
        assert r.success == any(a.outcome == epb.OUTCOME_SUCCESS for a in r.more_attempts)
        return "more"
    assert r.fallback_grasps, "the observed points gave no grasp to fall back on"
    assert len(r.fallback_attempts) == len(r.fallback_grasps)
    assert r.success == any(a.outcome == epb.OUTCOME_SUCCESS for a in r.fallback_attempts)
    return "fallback" if _executed(r.fallback_attempts) else "none"


def _scene(seed: int, category: str, clutter=epb.CLUTTER_HARD, layout="random") -> epb.ResetRequest:
    req = epb.ResetRequest(seed=seed, layout=layout, clutter=clutter, depth_noise=True)
    if layout == "random":  # the paper's layouts have their own targets
        req.target_category = category
    return req


#: Scenes whose top grasps often do not plan (bench pick's trials: seed, category, prompt,
#: clutter, top K asked for, layout): tried in order until one executes a next-ranked grasp and
#: one falls back to the observed points. Hammer 1305029 (layout B) fell back and was held in
#: 11 of the pick runs kept under benchmarks/results/ (its top grasps do not plan); without it
#: none of the others fell back on session 36's host (apple 1300001 at top 1 executed no grasp),
#: at that session's code and at the code before it.
CHAIN_CANDIDATES = [
    (1305029, "hammer", "black ball-peen hammer", epb.CLUTTER_NORMAL, 5, "B"),
    (1300004, "apple", "yellow apple", epb.CLUTTER_HARD, 5, "random"),
    (1300000, "apple", "red apple", epb.CLUTTER_NORMAL, 1, "random"),
    (1300001, "apple", "green apple", epb.CLUTTER_HARD, 1, "random"),
    (1300007, "apple", "red apple", epb.CLUTTER_HARD, 1, "random"),
    (1301007, "bottle", "navy blue bottle", epb.CLUTTER_HARD, 1, "random"),
    (1300001, "apple", "green apple", epb.CLUTTER_HARD, 5, "random"),
    (1402007, "bowl", "beige bowl", epb.CLUTTER_HARD, 5, "random"),
]


def test_pick_tries_more_grasps_then_the_observed_points_only_when_nothing_moved(stack):
    """When none of the top K grasps plans, the next ranked grasps of the completed shape are
    tried, then the grasps on the observed points; each only when nothing was executed before,
    and neither when the request asks for the paper's protocol (``no_fallback``).

    Which grasps plan in a given scene depends on the checkpoints and on the machine's floating
    point (the same commit gave a next-ranked grasp in apple 1300004 on one machine and the
    observed points on another; bowl 1402007 fell back until session 19's bowl checkpoint), so
    the scenes are sought among a few candidates (``CHAIN_CANDIDATES``) until one executes a
    next-ranked grasp and one falls back; every Pick on the way must keep the chain's
    invariants. The scene that fell back, asked again with ``no_fallback``, gets neither."""
    _, ex, orch, _ = stack
    stages, seen = [], set()
    fell_back = None
    for seed, category, prompt, clutter, top_k, layout in CHAIN_CANDIDATES:
        reset = _scene(seed, category, clutter, layout)
        ex.Reset(reset, timeout=120)
        options = opb.PlanOptions(seed=seed, top_k=top_k)
        r = orch.Pick(opb.PickRequest(prompt=prompt, options=options), timeout=300)
        stage = _check_chain(r, no_fallback=False)
        stages.append((seed, top_k, stage))
        seen.add(stage)
        if stage == "fallback" and fell_back is None:
            fell_back = (reset, prompt, options)
        if {"more", "fallback"} <= seen:
            break
    assert {"more", "fallback"} <= seen, (
        f"the candidate scenes no longer exercise the chain: {stages}"
    )
    reset, prompt, options = fell_back
    ex.Reset(reset, timeout=120)
    r = orch.Pick(opb.PickRequest(prompt=prompt, options=options, no_fallback=True), timeout=300)
    assert _check_chain(r, no_fallback=True) == "none"


def test_bad_input_and_deadlines(stack):
    _, _, orch, frame = stack
    with pytest.raises(grpc.RpcError) as e:
        orch.PlanGrasps(_plan(frame, prompt="  "), timeout=10)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT and "prompt" in e.value.details()
    req = _plan(frame)
    req.category = "chair"
    with pytest.raises(grpc.RpcError) as e:
        orch.PlanGrasps(req, timeout=10)
    assert e.value.code() == grpc.StatusCode.NOT_FOUND and "category" in e.value.details()
    assert "'apple'" in e.value.details()  # lists the known ones
    # options no stage could honour: refused before any work, naming options.<field>
    bad = {
        "completion": 7,
        "top_k": -3,
        "cone_deg": float("nan"),
        "num_hypotheses": 17,
        "gripper": "suction",
    }
    for field, value in bad.items():
        req = _plan(frame)
        setattr(req.options, field, value)
        with pytest.raises(grpc.RpcError) as e:
            orch.PlanGrasps(req, timeout=10)
        assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT, field
        assert f"options.{field}" in e.value.details(), e.value.details()
    req = opb.PickRequest(prompt="green apple")
    req.options.gripper = "robotiq_2f85"  # known, but Pick executes on the Panda
    with pytest.raises(grpc.RpcError) as e:
        orch.Pick(req, timeout=10)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "options.gripper" in e.value.details()
    with pytest.raises(grpc.RpcError) as e:
        orch.PlanGrasps(_plan(frame), timeout=0.05)
    assert e.value.code() == grpc.StatusCode.DEADLINE_EXCEEDED
    # a cancelled call does not hurt the server
    fut = orch.PlanGrasps.future(_plan(frame), timeout=60)
    fut.cancel()
    assert len(orch.PlanGrasps(_plan(frame), timeout=120).grasps) >= 1


def test_downstream_stopped_is_unavailable_and_recovers(stack):
    s, _, orch, frame = stack
    from services.grasp.server import GraspConfig
    from services.grasp.server import start as start_grasp

    port = s.handles["grasp"].port
    s.handles["grasp"].stop(0)
    with pytest.raises(grpc.RpcError) as e:
        orch.PlanGrasps(_plan(frame), timeout=60)
    assert e.value.code() == grpc.StatusCode.UNAVAILABLE
    assert "grasp service" in e.value.details()
    s.handles["grasp"] = start_grasp(
        GraspConfig(server=ServerConfig(port=port)), block_until_ready=True
    )
    deadline = time.monotonic() + 30
    while True:
        try:
            assert len(orch.PlanGrasps(_plan(frame), timeout=60).grasps) >= 1
            break
        except grpc.RpcError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def test_a_seventh_category_is_one_file(stack, tmp_path, monkeypatch):
    """A category beyond the paper's six is served as soon as its checkpoint is in the
    completion service's folder: the orchestrator asks the services (ListCategories) about a
    name it does not know, and routes it; a name no service lists stays NOT_FOUND."""
    import shutil

    import orchestrator.pipeline
    from services.complete.server import CompleteConfig

    _, _, _, frame = stack
    monkeypatch.setattr(orchestrator.pipeline, "CATEGORY_REFRESH_S", 0.0)
    shutil.copy(CompleteConfig().checkpoints / "apple.pt", tmp_path / "apple.pt")
    s = start_stack(with_executor=False, checkpoints=tmp_path)
    try:
        orch = orchestrator_pb2_grpc.OrchestratorServiceStub(make_channel(s.address))
        req = _plan(frame, opb.COMPLETION_ON)
        req.category = "fruit"
        with pytest.raises(grpc.RpcError) as e:
            orch.PlanGrasps(req, timeout=60)
        assert e.value.code() == grpc.StatusCode.NOT_FOUND and "'fruit'" in e.value.details()
        shutil.copy(tmp_path / "apple.pt", tmp_path / "fruit.pt")  # "trained" while it runs
        r = orch.PlanGrasps(req, timeout=120)
        assert r.category == "fruit"
        assert r.completed.faces.shape and r.completed.faces.shape[0] > 100
        assert r.grasps
    finally:
        s.stop()
