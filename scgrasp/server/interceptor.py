"""The one place that maps domain errors to gRPC status codes (of a call, and of one item of a
batch: ``item_error``), and records the standard grpc_server_* metrics for every unary call."""

from __future__ import annotations

import logging
import time

import grpc
from prometheus_client import CollectorRegistry, Counter, Histogram

from scgrasp.api.v1 import types_pb2
from scgrasp.errors import ScgraspError

log = logging.getLogger(__name__)


def item_error(e: Exception, field: str) -> types_pb2.ItemError:
    """The ``ItemError`` of one batch item that failed (the other items keep their results):
    a ``ScgraspError`` keeps its code and message; anything else is INTERNAL naming ``field``
    (e.g. ``items[3]``) and the exception's type, and is logged with its traceback."""
    if isinstance(e, ScgraspError):
        return types_pb2.ItemError(code=e.code.value[0], message=str(e))
    log.error("unhandled error in %s", field, exc_info=e)
    return types_pb2.ItemError(
        code=grpc.StatusCode.INTERNAL.value[0],
        message=f"{field}: internal error: {type(e).__name__}: {e}",
    )


_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)


class ServerMetrics:
    """grpc_server_started_total, grpc_server_handled_total, grpc_server_handling_seconds."""

    def __init__(self, registry: CollectorRegistry):
        labels = ["grpc_service", "grpc_method"]
        self.started = Counter(
            "grpc_server_started_total", "RPCs started on the server.", labels, registry=registry
        )
        self.handled = Counter(
            "grpc_server_handled_total",
            "RPCs completed on the server, by status code.",
            [*labels, "grpc_code"],
            registry=registry,
        )
        self.seconds = Histogram(
            "grpc_server_handling_seconds",
            "Time to handle an RPC on the server.",
            labels,
            buckets=_BUCKETS,
            registry=registry,
        )


class ErrorMappingInterceptor(grpc.ServerInterceptor):
    """Turns ScgraspError into its status code (client errors are never INTERNAL) and any
    other exception into INTERNAL with its type named; records metrics."""

    def __init__(self, metrics: ServerMetrics):
        self._metrics = metrics

    def intercept_service(self, continuation, handler_call_details):
        handler = continuation(handler_call_details)
        if handler is None or handler.unary_unary is None:
            return handler
        _, _, rest = handler_call_details.method.partition("/")
        service, _, method = rest.partition("/")
        inner = handler.unary_unary
        metrics = self._metrics

        def wrapped(request, context):
            metrics.started.labels(service, method).inc()
            start = time.perf_counter()
            code = grpc.StatusCode.OK
            try:
                return inner(request, context)
            except ScgraspError as e:
                code = e.code
                context.abort(e.code, str(e))
            except Exception as e:
                # context.abort() inside the servicer raises too; keep the code it set.
                set_code = context.code() if hasattr(context, "code") else None
                if set_code is not None and set_code != grpc.StatusCode.OK:
                    code = set_code
                    raise
                code = grpc.StatusCode.INTERNAL
                log.exception("unhandled error in %s/%s", service, method)
                context.abort(code, f"internal error: {type(e).__name__}: {e}")
            finally:
                metrics.seconds.labels(service, method).observe(time.perf_counter() - start)
                metrics.handled.labels(service, method, code.name).inc()

        return grpc.unary_unary_rpc_method_handler(
            wrapped,
            request_deserializer=handler.request_deserializer,
            response_serializer=handler.response_serializer,
        )
