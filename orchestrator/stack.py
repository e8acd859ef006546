"""The embedded stack: every service in this one process, each a real gRPC server on its own
loopback port, and the orchestrator routed to them. The default when nothing else is set up;
the CLI, the tests and the benchmarks use it."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.config import SERVER_DEFAULTS, OrchestratorConfig
from orchestrator.pipeline import Pipeline
from orchestrator.server import start as start_orchestrator
from scgrasp.server import ServerConfig, ServiceHandle

log = logging.getLogger(__name__)


@dataclass
class Stack:
    """Running services by name, and the orchestrator's address."""

    handles: dict[str, ServiceHandle]
    pipeline: Pipeline
    config: OrchestratorConfig
    _stopped: bool = field(default=False, repr=False)

    @property
    def address(self) -> str:
        return self.handles["orchestrator"].address

    def stop(self) -> None:
        if self._stopped:
            return
        self._stopped = True
        self.handles["orchestrator"].stop(0)
        self.pipeline.close()
        for name, h in self.handles.items():
            if name != "orchestrator":
                h.stop(0)

    def __enter__(self) -> Stack:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_stack(
    objects_dir: str | Path | None = None,
    *,
    with_executor: bool = True,
    checkpoints: Path | None = None,
    batching_enabled: bool = True,
    metrics: bool = False,
    batching: dict | None = None,
    complete: dict | None = None,
) -> Stack:
    """Start executor (optional), segment, grasp, complete (every category with a checkpoint, in
    one process) and the orchestrator, each on 127.0.0.1 with a free port, all SERVING.
    ``complete``: more ``CompleteConfig`` fields (e.g. ``{"cuboid_categories": []}``)."""
    from services.complete.server import CompleteConfig
    from services.complete.server import start as start_complete
    from services.grasp.server import GraspConfig
    from services.grasp.server import start as start_grasp
    from services.segment.server import SegmentConfig
    from services.segment.server import start as start_segment

    server = ServerConfig(metrics_port=0 if metrics else None)
    handles: dict[str, ServiceHandle] = {}
    try:
        if with_executor:
            from services.executor.config import ExecutorConfig
            from services.executor.server import start as start_executor

            handles["executor"] = start_executor(
                ExecutorConfig(server=server, objects_dir=objects_dir), block_until_ready=True
            )
        handles["segment"] = start_segment(SegmentConfig(server=server), block_until_ready=True)
        handles["grasp"] = start_grasp(
            GraspConfig(server=server.model_copy(update={"max_message_bytes": 256 << 20})),
            block_until_ready=True,
        )
        cc = {"server": server, **(complete or {})}
        if checkpoints is not None:
            cc["checkpoints"] = checkpoints
        handles["complete"] = start_complete(CompleteConfig(**cc), block_until_ready=True)
        config = OrchestratorConfig(
            server=server.model_copy(update=SERVER_DEFAULTS),
            executor=handles["executor"].address if with_executor else None,
            segment=handles["segment"].address,
            grasp=handles["grasp"].address,
            complete={"*": handles["complete"].address},
            batching_enabled=batching_enabled,
            **({"batching": batching} if batching else {}),
        )
        orch, pipeline = start_orchestrator(config)
        handles["orchestrator"] = orch
    except BaseException:
        for h in handles.values():
            h.stop(0)
        raise
    log.info("embedded stack: %s", {k: h.address for k, h in handles.items()})
    return Stack(handles, pipeline, config)
