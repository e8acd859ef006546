"""Orchestrator entry point: python -m orchestrator.server --config deploy/orchestrator.yaml
or with the addresses as flags (--segment, --grasp, --complete cat=addr,..., --executor)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import yaml
from prometheus_client import CollectorRegistry

from orchestrator.config import SERVER_DEFAULTS, OrchestratorConfig
from orchestrator.pipeline import Pipeline
from orchestrator.servicer import SERVICE_NAME, OrchestratorServicer
from scgrasp.api.v1 import orchestrator_pb2_grpc
from scgrasp.server import ServiceHandle, run_until_signal, start_server
from scgrasp.server.config import add_server_arguments, server_config_from_args


def start(config: OrchestratorConfig) -> tuple[ServiceHandle, Pipeline]:
    """Start the orchestrator; it is SERVING at once (each downstream call reports its own
    service as UNAVAILABLE when it is down)."""
    registry = CollectorRegistry()
    pipeline = Pipeline(config, registry)
    handle = start_server(
        "orchestrator",
        config.server,
        lambda s: orchestrator_pb2_grpc.add_OrchestratorServiceServicer_to_server(
            OrchestratorServicer(pipeline), s
        ),
        [SERVICE_NAME],
        registry=registry,
    )
    handle.set_serving(True)
    return handle, pipeline


def parse_config(argv: list[str] | None = None) -> OrchestratorConfig:
    parser = argparse.ArgumentParser(description="The public pick API (gRPC).")
    add_server_arguments(parser)
    parser.add_argument("--executor", help="executor address")
    parser.add_argument("--segment", help="segment service address")
    parser.add_argument("--grasp", help="grasp service address")
    parser.add_argument("--complete", help="category=address,...; '*=address' for the rest")
    parser.add_argument("--no-batching", action="store_true", help="every request alone")
    args = parser.parse_args(argv)
    data = yaml.safe_load(Path(args.config).read_text()) if args.config else {}
    section = {**SERVER_DEFAULTS, **(data.get("server") or {})}
    data["server"] = server_config_from_args(args, section).model_dump()
    for key in ("executor", "segment", "grasp"):
        if getattr(args, key):
            data[key] = getattr(args, key)
    if args.complete:
        data["complete"] = dict(kv.split("=", 1) for kv in args.complete.split(","))
    if args.no_batching:
        data["batching_enabled"] = False
    return OrchestratorConfig.model_validate(data)


def main(argv: list[str] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    handle, pipeline = start(parse_config(argv))
    try:
        run_until_signal(handle)
    finally:
        pipeline.close()


if __name__ == "__main__":
    main()
