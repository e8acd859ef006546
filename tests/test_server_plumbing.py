"""The shared server plumbing on a real server bound to a loopback port: health, reflection,
metrics, error mapping, message limits and graceful stop."""

import urllib.request

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

from scgrasp.api.v1 import grasp_pb2, grasp_pb2_grpc
from scgrasp.errors import InvalidArgument, NotFound
from scgrasp.server import ServerConfig, start_server
from scgrasp.server.runner import channel_options

NAME = grasp_pb2.DESCRIPTOR.services_by_name["GraspService"].full_name


class _Probe(grasp_pb2_grpc.GraspServiceServicer):
    """Raises what the test asks for, to exercise the one error-mapping place."""

    def __init__(self, gate=None):
        self.gate = gate

    def Generate(self, request, context):
        n = len(request.items)
        if n == 4 and self.gate is not None:
            self.gate.wait(10)
        if n == 1:
            raise InvalidArgument("items[0].object.points", "0 points")
        if n == 2:
            raise NotFound("unknown gripper 'x'; known: ['franka']")
        if n == 3:
            raise RuntimeError("boom")
        return grasp_pb2.GenerateResponse(results=[grasp_pb2.GenerateResult()] * n)

    def ListGrippers(self, request, context):
        return grasp_pb2.ListGrippersResponse()


@pytest.fixture
def server():
    handle = start_server(
        "probe",
        ServerConfig(metrics_port=0),
        lambda s: grasp_pb2_grpc.add_GraspServiceServicer_to_server(_Probe(), s),
        [NAME],
    )
    yield handle
    handle.stop(0)


def test_health_starts_not_serving(server):
    with grpc.insecure_channel(server.address) as ch:
        stub = health_pb2_grpc.HealthStub(ch)
        req = health_pb2.HealthCheckRequest(service=NAME)
        assert stub.Check(req).status == health_pb2.HealthCheckResponse.NOT_SERVING
        server.set_serving(True)
        assert stub.Check(req).status == health_pb2.HealthCheckResponse.SERVING
        overall = stub.Check(health_pb2.HealthCheckRequest(service=""))
        assert overall.status == health_pb2.HealthCheckResponse.SERVING


def test_reflection_lists_services(server):
    with grpc.insecure_channel(server.address) as ch:
        stub = reflection_pb2_grpc.ServerReflectionStub(ch)
        responses = stub.ServerReflectionInfo(
            iter([reflection_pb2.ServerReflectionRequest(list_services="")])
        )
        names = {s.name for r in responses for s in r.list_services_response.service}
    assert NAME in names and "grpc.health.v1.Health" in names


def test_errors_map_to_codes_and_server_keeps_serving(server):
    with grpc.insecure_channel(server.address) as ch:
        stub = grasp_pb2_grpc.GraspServiceStub(ch)
        item = grasp_pb2.GenerateItem()
        for n, code, text in [
            (1, grpc.StatusCode.INVALID_ARGUMENT, "items[0].object.points"),
            (2, grpc.StatusCode.NOT_FOUND, "known"),
            (3, grpc.StatusCode.INTERNAL, "RuntimeError"),
        ]:
            with pytest.raises(grpc.RpcError) as e:
                stub.Generate(grasp_pb2.GenerateRequest(items=[item] * n), timeout=5)
            assert e.value.code() == code
            assert text in e.value.details()
        assert len(stub.Generate(grasp_pb2.GenerateRequest(items=[item] * 4)).results) == 4


def test_metrics_endpoint_counts_codes(server):
    with grpc.insecure_channel(server.address) as ch:
        stub = grasp_pb2_grpc.GraspServiceStub(ch)
        stub.ListGrippers(grasp_pb2.ListGrippersRequest())
        with pytest.raises(grpc.RpcError):
            stub.Generate(grasp_pb2.GenerateRequest(items=[grasp_pb2.GenerateItem()]))
    text = urllib.request.urlopen(f"http://127.0.0.1:{server.metrics_port}/metrics").read()
    text = text.decode()
    assert 'grpc_server_handled_total{grpc_code="OK",grpc_method="ListGrippers"' in text
    assert 'grpc_code="INVALID_ARGUMENT",grpc_method="Generate"' in text
    assert "grpc_server_handling_seconds_bucket" in text
    assert "process_cpu_seconds_total" in text  # what bench load sums over a stack


def test_large_messages_pass(server):
    # a 1280x720 RGB-D frame is ~6.5 MB, over gRPC's 4 MiB default
    big = grasp_pb2.GenerateItem(seed=1)
    big.object.points.data = b"\0" * (1280 * 720 * 7)
    opts = channel_options(64 * 1024 * 1024)
    with grpc.insecure_channel(server.address, options=opts) as ch:
        stub = grasp_pb2_grpc.GraspServiceStub(ch)
        req = grasp_pb2.GenerateRequest(items=[big] * 4)
        assert len(stub.Generate(req, timeout=10).results) == 4


def test_loopback_by_default():
    assert ServerConfig().host == "127.0.0.1"
    with pytest.raises(ValueError):
        ServerConfig(port=70000)


def test_rpcs_beyond_the_concurrency_limit_are_refused_at_once():
    import threading
    import time

    gate = threading.Event()
    handle = start_server(
        "probe",
        ServerConfig(max_concurrent_rpcs=2),
        lambda s: grasp_pb2_grpc.add_GraspServiceServicer_to_server(_Probe(gate), s),
        [NAME],
    )
    try:
        stub = grasp_pb2_grpc.GraspServiceStub(grpc.insecure_channel(handle.address))
        held = grasp_pb2.GenerateRequest(items=[grasp_pb2.GenerateItem()] * 4)
        futures = [stub.Generate.future(held, timeout=20) for _ in range(2)]
        time.sleep(0.3)  # both are in the handler, holding the two slots
        t = time.perf_counter()
        with pytest.raises(grpc.RpcError) as e:
            stub.Generate(held, timeout=5)
        assert e.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
        assert time.perf_counter() - t < 0.5
        gate.set()
        assert all(len(f.result().results) == 4 for f in futures)  # accepted ones complete
    finally:
        gate.set()
        handle.stop(0)
