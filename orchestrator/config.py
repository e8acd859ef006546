"""Orchestrator configuration: downstream addresses (embedded, local processes, compose and
Kubernetes differ only here), batching per stage, deadlines. Typed and validated at start-up."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from scgrasp.server import ServerConfig


class StageBatching(BaseModel):
    """One stage's dynamic batching (see orchestrator.batching)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_batch_size: int = Field(8, ge=1, le=256)
    max_delay_ms: float = Field(5.0, ge=0.0, le=1000.0)
    max_queue: int = Field(64, ge=1, le=10_000)
    workers: int = Field(1, ge=1, le=32, description="batches of this stage in flight at once")


# The orchestrator's handlers mostly wait on the stage queues, so it needs many threads; beyond
# them gRPC answers RESOURCE_EXHAUSTED at once instead of letting requests wait for a thread.
SERVER_DEFAULTS = {"max_workers": 128, "max_concurrent_rpcs": 64}


def _default_batching() -> dict[str, StageBatching]:
    return {
        "segment": StageBatching(max_batch_size=8, max_delay_ms=5.0),
        "complete": StageBatching(max_batch_size=8, max_delay_ms=5.0),
        "grasp": StageBatching(max_batch_size=8, max_delay_ms=5.0),
    }


class OrchestratorConfig(BaseModel):
    """Where the services are and how requests flow to them.

    Addresses are gRPC targets: ``host:port`` for one process, ``dns:///name:port`` for a
    Kubernetes headless Service (the channel balances round-robin across its pods).
    ``complete`` maps a category to its completion service; the key ``"*"`` serves the rest.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    server: ServerConfig = Field(default_factory=lambda: ServerConfig(**SERVER_DEFAULTS))
    executor: str | None = Field(None, description="executor address (Pick needs it)")
    segment: str = Field(..., description="segment service address")
    grasp: str = Field(..., description="grasp service address")
    complete: dict[str, str] = Field(..., description="category -> completion address; '*'")
    batching: dict[str, StageBatching] = Field(default_factory=_default_batching)
    batching_enabled: bool = Field(True, description="off: every request is its own batch")
    default_deadline_s: float = Field(30.0, gt=0, description="when a client sets none")
    deadline_margin_s: float = Field(0.05, ge=0, description="kept back from downstream calls")
    top_k: int = Field(5, ge=1, le=100)
    cone_deg: float = Field(40.0, gt=0, le=180)
    num_grasps: int = Field(
        64,
        ge=1,
        le=200,
        description="grasps asked of the grasp service (at most its GraspParams.max_grasps_limit, "
        "200)",
    )
    max_hypotheses: int = Field(
        16,
        ge=1,
        description="PlanOptions.num_hypotheses above this is refused before any work (the "
        "completion services' InferenceConfig.max_hypotheses)",
    )
    scene_points: int = Field(4096, ge=0, description="scene points sent for collision checks")
    pick_more: int = Field(
        5,
        ge=0,
        le=100,
        description="Pick: when none of the top K grasps plans, up to this many next-ranked grasps "
        "of the same shape are tried (0: none; PickRequest.no_fallback turns it off)",
    )
    pick_fallback: bool = Field(
        True,
        description="Pick with completion: when no grasp on the completed shape plans (or there "
        "is none), try grasps on the observed points (PickRequest.no_fallback turns it off)",
    )
    grasp_observed: bool = Field(
        True,
        description="with completion, the target's observed points go to the grasp service too: "
        "no grasp whose fingers come down on them (a completion too narrow on its hidden side)",
    )
    free_space_pool: int = Field(
        4,
        ge=0,
        description="the scene depth goes to completion pooled (nearest of NxN blocks) for "
        "free-space carving and a shadow-conditioned checkpoint's shadow points (trained on "
        "4 x 4); 0 = not sent",
    )

    def complete_address(self, category: str) -> str | None:
        return self.complete.get(category) or self.complete.get("*")

    def stage(self, name: str) -> StageBatching:
        s = self.batching.get(name, StageBatching())
        if not self.batching_enabled:
            return StageBatching(
                max_batch_size=1, max_delay_ms=0.0, max_queue=s.max_queue, workers=s.workers
            )
        return s
