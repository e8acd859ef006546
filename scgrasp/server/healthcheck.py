"""Ask a server's grpc.health.v1 whether it is SERVING; exit 0 only when it is.

    python -m scgrasp.server.healthcheck --address 127.0.0.1:50051 [--service NAME] [--timeout 3]

The container health check (deploy/Dockerfile, deploy/docker-compose.yml) and the local
launcher (orchestrator.launcher) use it. ``--service ""`` (the default) asks about the whole
server; every service here flips it together with its own services. Without ``--address`` the
address is ``127.0.0.1:$SCGRASP_GRPC_PORT`` (default port 50051), so one image-wide HEALTHCHECK
serves every service.
"""

from __future__ import annotations

import argparse
import os
import sys

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

SERVING = health_pb2.HealthCheckResponse.SERVING


def status(address: str, service: str = "", timeout_s: float = 3.0) -> str:
    """The health status name ("SERVING", "NOT_SERVING", ...), or "UNREACHABLE: <code>" when
    the server does not answer within ``timeout_s``."""
    with grpc.insecure_channel(address) as channel:
        stub = health_pb2_grpc.HealthStub(channel)
        try:
            reply = stub.Check(
                health_pb2.HealthCheckRequest(service=service),
                timeout=timeout_s,
                wait_for_ready=False,
            )
        except grpc.RpcError as e:
            return f"UNREACHABLE: {e.code().name}"
    return health_pb2.HealthCheckResponse.ServingStatus.Name(reply.status)


def is_serving(address: str, service: str = "", timeout_s: float = 3.0) -> bool:
    return status(address, service, timeout_s) == "SERVING"


def default_address() -> str:
    return f"127.0.0.1:{os.environ.get('SCGRASP_GRPC_PORT', '50051')}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Exit 0 when a gRPC server reports SERVING.")
    parser.add_argument("--address", default=None, help="host:port (default 127.0.0.1:$PORT)")
    parser.add_argument("--service", default="", help="service name ('' = whole server)")
    parser.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for a reply")
    args = parser.parse_args(argv)
    address = args.address or default_address()
    result = status(address, args.service, args.timeout)
    if result == "SERVING":
        return 0
    print(f"{address} {args.service or '(server)'}: {result}", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
