"""Grasp service entry point: python -m services.grasp.server [--port N] [--scorer FILE]."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from scgrasp.api.v1 import grasp_pb2_grpc
from scgrasp.server import ServerConfig, ServiceHandle, start_server
from scgrasp.server.config import add_server_arguments, load_yaml, server_config_from_args
from scgrasp.server.runner import serve_forever, serve_when_ready
from services.grasp.core import GraspGenerator
from services.grasp.scorer import load_scorer
from services.grasp.servicer import SERVICE_NAME, GraspServicer

log = logging.getLogger(__name__)

# A 10-million-point cloud is 120 MB: let it arrive so that it is refused as INVALID_ARGUMENT
# (too many points) rather than at the transport as RESOURCE_EXHAUSTED.
GRASP_MAX_MESSAGE_BYTES = 256 * 1024 * 1024


def _default_server() -> ServerConfig:
    return ServerConfig(max_message_bytes=GRASP_MAX_MESSAGE_BYTES)


class GraspConfig(BaseModel):
    """Grasp service configuration (YAML ``--config`` or flags)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    server: ServerConfig = Field(default_factory=_default_server)
    scorer_path: Path | None = Field(
        None, description="scorer JSON (default: services/grasp/scorer.json, else heuristic)"
    )


def start(config: GraspConfig, *, block_until_ready: bool = False) -> ServiceHandle:
    """Start the grasp service; health turns SERVING once the scorer is loaded and warm."""
    core = GraspGenerator()
    handle = start_server(
        "grasp",
        config.server,
        lambda s: grasp_pb2_grpc.add_GraspServiceServicer_to_server(GraspServicer(core), s),
        [SERVICE_NAME],
    )

    def _warm_up():
        core.scorer = load_scorer(config.scorer_path)
        core.warm_up()

    return serve_when_ready(handle, _warm_up, block=block_until_ready)


def parse_config(argv: list[str] | None = None) -> GraspConfig:
    parser = argparse.ArgumentParser(description="6-DoF parallel-jaw grasp generation (gRPC).")
    add_server_arguments(parser)
    parser.add_argument("--scorer", help="scorer JSON file (default: the committed one)")
    args = parser.parse_args(argv)
    base = load_yaml(GraspConfig, args.config)
    data = base.model_dump()
    data["server"] = server_config_from_args(args, data.get("server")).model_dump()
    if args.scorer:
        data["scorer_path"] = args.scorer
    return GraspConfig.model_validate(data)


def main(argv: list[str] | None = None) -> None:
    serve_forever(start, parse_config(argv))


if __name__ == "__main__":
    main()
