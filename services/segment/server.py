"""Segment service entry point: python -m services.segment.server [--port N]."""

from __future__ import annotations

import argparse
import logging

from pydantic import BaseModel, ConfigDict, Field

from scgrasp.api.v1 import segment_pb2_grpc
from scgrasp.server import ServerConfig, ServiceHandle, start_server
from scgrasp.server.config import add_server_arguments, load_yaml, server_config_from_args
from scgrasp.server.runner import serve_forever, serve_when_ready
from services.segment.core import Segmenter
from services.segment.grounding import Grounder
from services.segment.servicer import SERVICE_NAME, SegmentServicer

log = logging.getLogger(__name__)


class SegmentConfig(BaseModel):
    """Segment service configuration (YAML ``--config`` or flags)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    server: ServerConfig = Field(default_factory=ServerConfig)
    min_score: float = Field(0.05, ge=0.0, le=1.0, description="instances below are dropped")
    torch_threads: int | None = Field(None, ge=1, description="torch intra-op threads")
    kind_words: bool = Field(
        True,
        description="a prompt that names a kind of object ('claw hammer', 'glass bottle') prefers "
        "regions the label model (label_model.pt) takes for that kind; off: kind words only "
        "imply their category",
    )


def start(config: SegmentConfig, *, block_until_ready: bool = False) -> ServiceHandle:
    """Start the segment service; health turns SERVING once the classifier is loaded."""
    core = Segmenter(
        grounder=Grounder(kinds=None if config.kind_words else False), min_score=config.min_score
    )
    handle = start_server(
        "segment",
        config.server,
        lambda s: segment_pb2_grpc.add_SegmentServiceServicer_to_server(SegmentServicer(core), s),
        [SERVICE_NAME],
    )

    def _warm_up():
        if config.torch_threads:
            import torch

            torch.set_num_threads(config.torch_threads)
        core.warm_up()

    return serve_when_ready(handle, _warm_up, block=block_until_ready)


def parse_config(argv: list[str] | None = None) -> SegmentConfig:
    parser = argparse.ArgumentParser(description="Language-prompted RGB-D segmentation (gRPC).")
    add_server_arguments(parser)
    parser.add_argument("--min-score", type=float, help="drop instances scoring below this")
    args = parser.parse_args(argv)
    base = load_yaml(SegmentConfig, args.config)
    data = base.model_dump()
    data["server"] = server_config_from_args(args, data.get("server")).model_dump()
    if args.min_score is not None:
        data["min_score"] = args.min_score
    return SegmentConfig.model_validate(data)


def main(argv: list[str] | None = None) -> None:
    serve_forever(start, parse_config(argv))


if __name__ == "__main__":
    main()
