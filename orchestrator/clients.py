"""Channels to the downstream services: message limits, round-robin over DNS targets, and
retries of UNAVAILABLE through the gRPC service config (not hand-written loops)."""

from __future__ import annotations

import json

import grpc

from scgrasp.server.config import DEFAULT_MAX_MESSAGE_BYTES
from scgrasp.server.runner import channel_options

SERVICE_CONFIG = {
    "loadBalancingConfig": [{"round_robin": {}}],
    "methodConfig": [
        {
            "name": [{}],
            "retryPolicy": {
                "maxAttempts": 3,
                "initialBackoff": "0.05s",
                "maxBackoff": "0.5s",
                "backoffMultiplier": 2,
                "retryableStatusCodes": ["UNAVAILABLE"],
            },
        }
    ],
}


def make_channel(
    target: str, max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES, *, own_connection=False
) -> grpc.Channel:
    """An insecure channel to ``target`` ("host:port" or "dns:///name:port").

    Channels of one process to one target share their connections (gRPC's global subchannel
    pool); ``own_connection`` gives this one its own, as a separate client process would have.
    """
    options = [
        *channel_options(max_message_bytes),
        ("grpc.service_config", json.dumps(SERVICE_CONFIG)),
        ("grpc.enable_retries", 1),
        ("grpc.keepalive_time_ms", 30_000),
    ]
    if own_connection:
        options.append(("grpc.use_local_subchannel_pool", 1))
    return grpc.insecure_channel(target, options=options)
