"""Executor service entry point: python -m services.executor.server [--port N] [--objects DIR]."""

from __future__ import annotations

import argparse
import logging

from scgrasp.api.v1 import executor_pb2_grpc
from scgrasp.server import ServiceHandle, start_server
from scgrasp.server.config import add_server_arguments, load_yaml, server_config_from_args
from scgrasp.server.runner import serve_forever, serve_when_ready
from services.executor.config import ExecutorConfig
from services.executor.core import Executor
from services.executor.servicer import SERVICE_NAME, ExecutorServicer

log = logging.getLogger(__name__)


def start(config: ExecutorConfig, *, block_until_ready: bool = False) -> ServiceHandle:
    """Start the executor; health turns SERVING once the world and the robot are loaded."""
    core = Executor(config)
    handle = start_server(
        "executor",
        config.server,
        lambda s: executor_pb2_grpc.add_ExecutorServiceServicer_to_server(
            ExecutorServicer(core), s
        ),
        [SERVICE_NAME],
    )

    return serve_when_ready(handle, core.warm_up, block=block_until_ready)


def parse_config(argv: list[str] | None = None) -> ExecutorConfig:
    parser = argparse.ArgumentParser(description="The simulated Franka Panda world (gRPC).")
    add_server_arguments(parser)
    parser.add_argument("--objects", help="object folder <category>/<name>.(obj|stl|ply|glb)")
    parser.add_argument("--no-depth-noise", action="store_true", help="exact depth by default")
    args = parser.parse_args(argv)
    base = load_yaml(ExecutorConfig, args.config)
    data = base.model_dump()
    data["server"] = server_config_from_args(args, data.get("server")).model_dump()
    if args.objects:
        data["objects_dir"] = args.objects
    if args.no_depth_noise:
        data["depth_noise"] = False
    return ExecutorConfig.model_validate(data)


def main(argv: list[str] | None = None) -> None:
    serve_forever(start, parse_config(argv))


if __name__ == "__main__":
    main()
