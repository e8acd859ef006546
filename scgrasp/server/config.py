"""Typed server configuration, validated at start-up (pydantic), passed in explicitly."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field

# A 1280x720 RGB-D frame is 1280*720*(3 + 4) = 6.45 MB raw; batches carry several.
DEFAULT_MAX_MESSAGE_BYTES = 64 * 1024 * 1024

C = TypeVar("C", bound=BaseModel)


class ServerConfig(BaseModel):
    """Where and how a gRPC service listens."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    host: str = Field("127.0.0.1", description="bind address; loopback unless configured")
    port: int = Field(0, ge=0, le=65535, description="gRPC port; 0 picks a free one")
    metrics_port: int | None = Field(
        None, ge=0, le=65535, description="Prometheus /metrics HTTP port; None = off, 0 = free"
    )
    max_workers: int = Field(8, ge=1, le=256, description="gRPC handler threads")
    max_concurrent_rpcs: int | None = Field(
        None, ge=1, description="RPCs in flight beyond this are answered RESOURCE_EXHAUSTED at once"
    )
    max_message_bytes: int = Field(
        DEFAULT_MAX_MESSAGE_BYTES, ge=4 * 1024 * 1024, description="send/receive message limit"
    )
    grace_s: float = Field(5.0, ge=0.0, description="graceful-stop grace period")
    max_connection_age_s: float | None = Field(
        None, gt=0, description="close connections this old so clients re-balance (Kubernetes)"
    )


def load_yaml(cls: type[C], path: str | Path | None, overrides: dict[str, Any] | None = None) -> C:
    """A ``cls`` from an optional YAML file, with non-None ``overrides`` applied on top."""
    data: dict[str, Any] = {}
    if path is not None:
        loaded = yaml.safe_load(Path(path).read_text()) or {}
        if not isinstance(loaded, dict):
            raise ValueError(f"{path}: expected a mapping at the top level")
        data.update(loaded)
    for key, value in (overrides or {}).items():
        if value is not None:
            data[key] = value
    return cls.model_validate(data)


def add_server_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags every service's command line shares."""
    parser.add_argument("--config", help="YAML file with the service's configuration")
    parser.add_argument("--host", help="bind address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="gRPC port (default 0: any free)")
    parser.add_argument("--metrics-port", type=int, help="Prometheus /metrics port (default off)")


def server_config_from_args(args: argparse.Namespace, section: dict[str, Any] | None = None):
    """A ServerConfig from a YAML section (the ``server:`` key) and command-line flags."""
    data = dict(section or {})
    for key in ("host", "port", "metrics_port"):
        value = getattr(args, key, None)
        if value is not None:
            data[key] = value
    return ServerConfig.model_validate(data)
