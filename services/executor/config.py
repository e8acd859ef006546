"""Executor configuration, typed and validated at start-up."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from scgrasp.server import ServerConfig


class ExecutorConfig(BaseModel):
    """What the simulated world is built from and how it behaves by default."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    server: ServerConfig = Field(default_factory=ServerConfig)
    objects_dir: Path | None = Field(
        None, description="a <category>/<name>.(obj|stl|ply|glb) folder in place of the families"
    )
    split: str = Field(
        "test",
        pattern="^(train|test)$",
        description="procedural seed range scenes draw from (held-out: test)",
    )
    depth_noise: bool = Field(True, description="default D435i-like depth noise at capture")
    collision_cache_dir: Path | None = Field(
        None, description="where convex decompositions are cached (default ~/.cache/scgrasp)"
    )
    max_objects: int = Field(12, ge=1, le=30, description="most objects a scene may hold")
    hold_s: float = Field(5.0, gt=0, le=60, description="default hold after the lift, seconds")
