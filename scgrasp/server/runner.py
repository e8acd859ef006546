"""Start a gRPC service with everything a deployable service needs, written once:
grpc.health.v1 (NOT_SERVING until the service says it is ready), reflection, a Prometheus
/metrics endpoint, error mapping, large message limits and graceful shutdown."""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable, Sequence
from concurrent import futures
from dataclasses import dataclass, field

import grpc
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection
from prometheus_client import CollectorRegistry, ProcessCollector, start_http_server

from scgrasp.server.config import ServerConfig
from scgrasp.server.interceptor import ErrorMappingInterceptor, ServerMetrics

log = logging.getLogger(__name__)

SERVING = health_pb2.HealthCheckResponse.SERVING
NOT_SERVING = health_pb2.HealthCheckResponse.NOT_SERVING


def channel_options(max_message_bytes: int) -> list[tuple[str, int]]:
    """Options shared by servers and clients: message limits both ways."""
    return [
        ("grpc.max_send_message_length", max_message_bytes),
        ("grpc.max_receive_message_length", max_message_bytes),
    ]


@dataclass
class ServiceHandle:
    """A running service: its server, bound ports, health and metrics registry."""

    name: str
    server: grpc.Server
    port: int
    host: str
    service_names: tuple[str, ...]
    health: health.HealthServicer
    registry: CollectorRegistry
    grace_s: float
    metrics_port: int | None = None
    _metrics_server: object | None = field(default=None, repr=False)

    @property
    def address(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{host}:{self.port}"

    def set_serving(self, serving: bool) -> None:
        """Flip grpc.health.v1 for the whole server and each of its services."""
        status = SERVING if serving else NOT_SERVING
        for name in ("", *self.service_names):
            self.health.set(name, status)

    def stop(self, grace_s: float | None = None) -> None:
        """Graceful stop: report NOT_SERVING, refuse new RPCs, let running ones finish."""
        self.set_serving(False)
        self.server.stop(self.grace_s if grace_s is None else grace_s).wait()
        if self._metrics_server is not None:
            self._metrics_server.shutdown()  # type: ignore[attr-defined]
            self._metrics_server.server_close()  # type: ignore[attr-defined]
            self._metrics_server = None

    def wait(self) -> None:
        self.server.wait_for_termination()


def start_server(
    name: str,
    config: ServerConfig,
    register: Callable[[grpc.Server], None],
    service_names: Sequence[str],
    registry: CollectorRegistry | None = None,
) -> ServiceHandle:
    """Build, bind and start a server. Health starts NOT_SERVING: call set_serving(True) when
    the models or the world are ready.

    Args:
        name: the service's name for logs ("executor", "complete-bowl", ...).
        config: where to listen and the limits.
        register: adds the servicers to the server (``add_XServicer_to_server``).
        service_names: full proto names of the registered services, for health and reflection.
        registry: the Prometheus registry to expose (one per server, so several services can
            share a process); a new one when None.
    """
    registry = registry if registry is not None else CollectorRegistry()
    metrics = ServerMetrics(registry)
    options = channel_options(config.max_message_bytes)
    if config.max_connection_age_s is not None:
        options.append(("grpc.max_connection_age_ms", int(config.max_connection_age_s * 1000)))
        options.append(("grpc.max_connection_age_grace_ms", int(config.grace_s * 1000)))
    server = grpc.server(
        futures.ThreadPoolExecutor(max_workers=config.max_workers, thread_name_prefix=name),
        interceptors=[ErrorMappingInterceptor(metrics)],
        options=options,
        maximum_concurrent_rpcs=config.max_concurrent_rpcs,
    )
    register(server)
    health_servicer = health.HealthServicer(experimental_non_blocking=True)
    health_pb2_grpc.add_HealthServicer_to_server(health_servicer, server)
    names = tuple(service_names)
    reflection.enable_server_reflection(
        (
            *names,
            health_pb2.DESCRIPTOR.services_by_name["Health"].full_name,
            reflection.SERVICE_NAME,
        ),
        server,
    )
    host = config.host
    bind = f"[{host}]:{config.port}" if ":" in host else f"{host}:{config.port}"
    port = server.add_insecure_port(bind)
    if port == 0:
        raise OSError(f"{name}: could not bind {bind}")
    server.start()
    handle = ServiceHandle(
        name, server, port, host, names, health_servicer, registry, config.grace_s
    )
    handle.set_serving(False)
    if config.metrics_port is not None:
        # process_cpu_seconds_total & co.: what `bench load` sums over the services of a stack
        ProcessCollector(registry=registry)
        http_server, _ = start_http_server(config.metrics_port, addr=host, registry=registry)
        handle._metrics_server = http_server
        handle.metrics_port = http_server.server_port
    log.info("%s listening on %s (metrics port %s)", name, handle.address, handle.metrics_port)
    return handle


def serve_when_ready(
    handle: ServiceHandle, warm_up: Callable[[], None], *, block: bool = False
) -> ServiceHandle:
    """Run ``warm_up`` (load models, build the world) in a background thread, then report
    SERVING; with ``block`` wait for it. Until then health says NOT_SERVING."""

    def _run():
        warm_up()
        handle.set_serving(True)

    thread = threading.Thread(target=_run, name=f"{handle.name}-warm-up", daemon=True)
    thread.start()
    if block:
        thread.join()
    return handle


def serve_forever(start: Callable[..., ServiceHandle], config) -> None:
    """A service's main(): log to stderr, ``start(config)``, stop gracefully on SIGTERM/SIGINT."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    run_until_signal(start(config))


def run_until_signal(handle: ServiceHandle) -> None:
    """Block until SIGTERM or SIGINT, then stop gracefully (for a service's main())."""
    done = threading.Event()

    def _stop(signum, _frame):
        log.info("%s: signal %s, stopping (grace %.1fs)", handle.name, signum, handle.grace_s)
        done.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    done.wait()
    handle.stop()


def service_full_name(file_descriptor, service: str) -> str:
    """The full proto name of ``service`` in a generated module's DESCRIPTOR."""
    return file_descriptor.services_by_name[service].full_name
