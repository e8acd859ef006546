"""Complete service entry point.

    python -m services.complete.server --port N [--categories apple,bottle] [--checkpoints DIR]
        [--max-loaded 4] [--hypotheses 4] [--ddim-steps 10] [--refine-steps 10] [--threads 1]
        [--preload] [--config YAML]

Health is SERVING as soon as the server is up: models load lazily on a category's first request
(``--preload`` loads the listed / found ones first, then reports SERVING).
"""

from __future__ import annotations

import argparse
import logging
import threading
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from scgrasp.api.v1 import complete_pb2_grpc
from scgrasp.server import ServerConfig, ServiceHandle, run_until_signal, start_server
from scgrasp.server.config import add_server_arguments, load_yaml, server_config_from_args
from services.complete.inference import RIM_USES, InferenceConfig
from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry
from services.complete.servicer import SERVICE_NAME, CompleteServicer

log = logging.getLogger(__name__)


class CompleteConfig(BaseModel):
    """Complete service configuration (YAML ``--config`` or flags)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    server: ServerConfig = Field(default_factory=ServerConfig)
    checkpoints: Path = Field(DEFAULT_CHECKPOINTS, description="folder of <category>.pt files")
    categories: list[str] | None = Field(None, description="serve only these (default: all)")
    max_loaded: int = Field(4, ge=1, le=64, description="models kept in memory at once")
    hypotheses: int = Field(4, ge=1, le=16, description="default hypotheses per item")
    ddim_steps: int = Field(
        InferenceConfig.ddim_steps, ge=1, le=200, description="DDIM steps per sample"
    )
    resolution: int = Field(
        InferenceConfig.resolution, ge=17, le=257, description="default marching-cubes grid"
    )
    refine_steps: int = Field(
        InferenceConfig.refine_steps, ge=0, le=200, description="test-time refinement steps"
    )
    thin_ratio: float = Field(
        InferenceConfig.thin_ratio,
        ge=0,
        le=10,
        description="a shape no deeper inside than this many cells of the default grid is meshed "
        "one level finer (a bowl's thin wall; 0: never)",
    )
    sdf_precision: Literal["auto", "float32", "bfloat16"] = Field(
        InferenceConfig.sdf_precision,
        description="decoder precision for ranking and meshing (auto: bfloat16 where the CPU "
        "has AMX or AVX512-BF16)",
    )
    cuboid_categories: list[str] = Field(
        list(InferenceConfig.cuboid_categories),
        description="categories whose completion is snapped to the box fitted to the observed "
        "faces where the observation agrees (services/complete/cuboid.py; []: none)",
    )
    rim_categories: list[str] = Field(
        list(InferenceConfig.rim_categories),
        description="categories whose observation takes CompleteItem.rim (the silhouette the "
        "camera dropped, filled from neighbouring depths; []: none)",
    )
    rim_use: Literal[RIM_USES] = Field(
        InferenceConfig.rim_use,
        description="all: the rim joins the observed points; condition: only the canonical frame "
        "and the model's conditioning points; rays: the ranking and refinement ask each rim "
        "point's camera ray to meet the surface; condition_rays: condition and rays",
    )
    torch_threads: int | None = Field(None, ge=1, description="torch intra-op threads")
    preload: bool = Field(False, description="load the models before reporting SERVING")


def start(config: CompleteConfig, *, block_until_ready: bool = False) -> ServiceHandle:
    """Start the complete service; health turns SERVING once it listens (models are lazy)."""
    if config.torch_threads:
        import torch

        torch.set_num_threads(config.torch_threads)
    registry = ModelRegistry(
        config.checkpoints,
        config.categories,
        config.max_loaded,
        InferenceConfig(
            hypotheses=config.hypotheses,
            ddim_steps=config.ddim_steps,
            resolution=config.resolution,
            refine_steps=config.refine_steps,
            thin_ratio=config.thin_ratio,
            sdf_precision=config.sdf_precision,
            cuboid_categories=tuple(config.cuboid_categories),
            rim_categories=tuple(config.rim_categories),
            rim_use=config.rim_use,
        ),
    )
    found = registry.categories()
    log.info("checkpoints in %s: %s", config.checkpoints, found or "none yet")
    handle = start_server(
        "complete",
        config.server,
        lambda s: complete_pb2_grpc.add_CompleteServiceServicer_to_server(
            CompleteServicer(registry), s
        ),
        [SERVICE_NAME],
    )
    if not config.preload:
        handle.set_serving(True)
        return handle

    def _preload():
        for cat in found:
            registry.get(cat)
        handle.set_serving(True)

    thread = threading.Thread(target=_preload, name="complete-preload", daemon=True)
    thread.start()
    if block_until_ready:
        thread.join()
    return handle


def parse_config(argv: list[str] | None = None) -> CompleteConfig:
    parser = argparse.ArgumentParser(description="Category-level shape completion (gRPC).")
    add_server_arguments(parser)
    parser.add_argument("--checkpoints", help=f"checkpoint folder (default {DEFAULT_CHECKPOINTS})")
    parser.add_argument("--categories", help="comma-separated categories to serve (default all)")
    parser.add_argument("--max-loaded", type=int, help="models kept in memory at once")
    parser.add_argument("--hypotheses", type=int, help="default hypotheses per item")
    parser.add_argument("--ddim-steps", type=int, help="DDIM steps")
    parser.add_argument("--resolution", type=int, help="default marching-cubes grid")
    parser.add_argument("--refine-steps", type=int, help="test-time refinement steps (default 10)")
    parser.add_argument(
        "--thin-ratio", type=float, help="finer grid for thin-walled shapes (default 0.6; 0: off)"
    )
    parser.add_argument(
        "--sdf-precision", choices=["auto", "float32", "bfloat16"], help="decoder precision"
    )
    parser.add_argument(
        "--cuboid-categories",
        help="comma-separated categories snapped to a fitted box (default box; '': none)",
    )
    parser.add_argument(
        "--rim-categories",
        help="comma-separated categories whose observation takes the item's rim points "
        f"(default {','.join(InferenceConfig.rim_categories)}; '': none)",
    )
    parser.add_argument("--rim-use", choices=RIM_USES, help="how the rim is used")
    parser.add_argument("--threads", type=int, help="torch intra-op threads")
    parser.add_argument("--preload", action="store_true", help="load models before SERVING")
    args = parser.parse_args(argv)
    base = load_yaml(CompleteConfig, args.config)
    data = base.model_dump()
    data["server"] = server_config_from_args(args, data.get("server")).model_dump()
    if args.checkpoints:
        data["checkpoints"] = args.checkpoints
    if args.categories:
        data["categories"] = [c.strip() for c in args.categories.split(",") if c.strip()]
    for key, value in (
        ("max_loaded", args.max_loaded),
        ("hypotheses", args.hypotheses),
        ("ddim_steps", args.ddim_steps),
        ("resolution", args.resolution),
        ("refine_steps", args.refine_steps),
        ("thin_ratio", args.thin_ratio),
        ("sdf_precision", args.sdf_precision),
        ("torch_threads", args.threads),
        ("rim_use", args.rim_use),
    ):
        if value is not None:
            data[key] = value
    for key in ("cuboid_categories", "rim_categories"):
        if (value := getattr(args, key)) is not None:
            data[key] = [c.strip() for c in value.split(",") if c.strip()]
    if args.preload:
        data["preload"] = True
    return CompleteConfig.model_validate(data)


def main(argv: list[str] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    handle = start(parse_config(argv))
    run_until_signal(handle)


if __name__ == "__main__":
    main()
