"""Domain errors. Cores raise these; exactly one place (scgrasp.server.interceptor) maps them
to gRPC status codes, so client errors never look like server faults."""

from __future__ import annotations

import grpc


class ScgraspError(Exception):
    """Base of every error a core raises on purpose. ``code`` is the gRPC status it maps to."""

    code: grpc.StatusCode = grpc.StatusCode.INTERNAL


class InvalidArgument(ScgraspError):
    """The request is malformed; the message names the offending field."""

    code = grpc.StatusCode.INVALID_ARGUMENT

    def __init__(self, field: str, problem: str):
        super().__init__(f"{field}: {problem}")
        self.field = field


class NotFound(ScgraspError):
    """A named thing (category, object, gripper) does not exist; the message lists what does."""

    code = grpc.StatusCode.NOT_FOUND


class FailedPrecondition(ScgraspError):
    """The service is in the wrong state for the request (e.g. no scene yet)."""

    code = grpc.StatusCode.FAILED_PRECONDITION


class ResourceExhausted(ScgraspError):
    """A bounded queue is full; the message names the queue."""

    code = grpc.StatusCode.RESOURCE_EXHAUSTED


class Unavailable(ScgraspError):
    """A dependency (model, downstream service) is not available right now; retry later."""

    code = grpc.StatusCode.UNAVAILABLE


class DeadlineExceeded(ScgraspError):
    """The request's deadline passed before the work could be done."""

    code = grpc.StatusCode.DEADLINE_EXCEEDED
