"""Run the deployment topology (deploy/topology.yaml) as local processes: the default when
Docker is not installed, and what tests/test_deploy.py starts.

    python -m orchestrator.launcher up [--topology deploy/topology.yaml] [--only a,b]
        [--base-port N] [--run-dir out/launcher]
    python -m orchestrator.launcher down [--run-dir out/launcher]

``up`` starts every service (``--only``: those named) from the same description the
containers use, on 127.0.0.1 with the topology's ports (``--base-port N`` shifts every gRPC and
metrics port by ``N - 50050``, the lowest gRPC port, so that stacks do not collide), waits until
each reports SERVING, prints the addresses and stays up until SIGINT / SIGTERM (or ``down``,
which signals the pid in ``<run-dir>/launcher.pid``); then it stops the services, dependents
first: SIGTERM, a grace period, SIGKILL. Logs: ``<run-dir>/<service>.log``.

Python API::

    topology = Topology.load()                       # deploy/topology.yaml
    with launch(topology, base_port=40000, only=["executor", "segment"]) as up:
        up.address("segment")                        # "127.0.0.1:40002"
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import random
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from scgrasp.server.healthcheck import status as health_status

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_TOPOLOGY = ROOT / "deploy" / "topology.yaml"
DEFAULT_RUN_DIR = ROOT / "out" / "launcher"
PLACEHOLDER = re.compile(r"\{([a-z0-9][a-z0-9-]*)\}")
LOCAL_HOST = "127.0.0.1"
CONTAINER_HOST = "0.0.0.0"

# ----------------------------------------------------------------------------- the description


@dataclass(frozen=True)
class ServiceSpec:
    """One service of the topology (see the comments in deploy/topology.yaml)."""

    name: str
    module: str
    port: int
    metrics_port: int
    args: tuple[str, ...] = ()
    env: dict[str, str] = field(default_factory=dict)
    start_period_s: float = 60.0
    resources: dict[str, Any] = field(default_factory=dict)
    replicas: int = 1
    autoscale: dict[str, Any] | None = None
    category: str | None = None
    public: bool = False
    nice: int = 0

    @property
    def cpu_shares(self) -> int:
        """Docker's relative CPU weight for ``nice``: the Linux scheduler's weight of that nice
        level (1024 at 0, divided by 1.25 per level: 110 at 10)."""
        return round(1024 / 1.25**self.nice)

    @property
    def depends_on(self) -> list[str]:
        """Services named by placeholders in the arguments, in order of first mention."""
        names: list[str] = []
        for arg in self.args:
            for name in PLACEHOLDER.findall(arg):
                if name not in names:
                    names.append(name)
        return names

    def command(
        self,
        resolve: Callable[[str], str],
        *,
        host: str,
        port: int | None = None,
        metrics_port: int | None = None,
        python: str = "python",
    ) -> list[str]:
        """The command line, placeholders replaced by ``resolve(name)``."""
        return [
            python,
            "-m",
            self.module,
            "--host",
            host,
            "--port",
            str(self.port if port is None else port),
            "--metrics-port",
            str(self.metrics_port if metrics_port is None else metrics_port),
            *self.resolved_args(resolve),
        ]

    def resolved_args(self, resolve: Callable[[str], str]) -> list[str]:
        return [PLACEHOLDER.sub(lambda m: resolve(m.group(1)), a) for a in self.args]


_FIELDS = {
    "module",
    "port",
    "metrics_port",
    "args",
    "env",
    "start_period_s",
    "resources",
    "replicas",
    "autoscale",
    "category",
    "public",
    "nice",
}


@dataclass(frozen=True)
class Topology:
    """Every service by name, in the file's order."""

    services: dict[str, ServiceSpec]
    image: str = "scgrasp:latest"
    path: Path | None = None

    @classmethod
    def load(cls, path: str | Path | None = None) -> Topology:
        path = Path(path or DEFAULT_TOPOLOGY)
        data = yaml.safe_load(path.read_text()) or {}
        services: dict[str, ServiceSpec] = {}
        for name, raw in (data.get("services") or {}).items():
            unknown = set(raw) - _FIELDS
            if unknown:
                raise ValueError(f"{path}: service {name}: unknown fields {sorted(unknown)}")
            services[name] = ServiceSpec(
                name=name,
                module=raw["module"],
                port=int(raw["port"]),
                metrics_port=int(raw["metrics_port"]),
                args=tuple(str(a) for a in raw.get("args") or ()),
                env={k: str(v) for k, v in (raw.get("env") or {}).items()},
                start_period_s=float(raw.get("start_period_s", 60)),
                resources=dict(raw.get("resources") or {}),
                replicas=int(raw.get("replicas", 1)),
                autoscale=raw.get("autoscale"),
                category=raw.get("category"),
                public=bool(raw.get("public", False)),
                nice=int(raw.get("nice", 0)),
            )
        topology = cls(services, str(data.get("image", "scgrasp:latest")), path)
        topology.validate()
        return topology

    def validate(self) -> None:
        """Placeholders name services that exist; ports are unique; no dependency cycles."""
        ports: dict[int, str] = {}
        for spec in self.services.values():
            for name in spec.depends_on:
                if name not in self.services:
                    raise ValueError(f"{spec.name}: placeholder {{{name}}} names no service")
            for p in (spec.port, spec.metrics_port):
                if p in ports:
                    raise ValueError(f"{spec.name}: port {p} is also {ports[p]}'s")
                ports[p] = spec.name
        self.waves(list(self.services))

    @property
    def base_port(self) -> int:
        """The lowest gRPC port: ``--base-port`` shifts every port by ``N - base_port``."""
        return min(s.port for s in self.services.values())

    @property
    def categories(self) -> dict[str, str]:
        """Completion category -> its service's name."""
        return {s.category: s.name for s in self.services.values() if s.category}

    def waves(self, names: Iterable[str]) -> list[list[str]]:
        """``names`` in start-up waves: each wave depends only on earlier ones (or on services
        outside ``names``, which are not started)."""
        todo = [n for n in self.services if n in set(names)]
        started: set[str] = set()
        waves: list[list[str]] = []
        while todo:
            wave = [
                n
                for n in todo
                if all(d in started or d not in todo for d in self.services[n].depends_on)
            ]
            if not wave:
                raise ValueError(f"dependency cycle among {todo}")
            waves.append(wave)
            started.update(wave)
            todo = [n for n in todo if n not in started]
        return waves


# ----------------------------------------------------------------------------- running it


@dataclass
class Launched:
    """Services running as local processes: their addresses, and a way to stop them."""

    topology: Topology
    ports: dict[str, tuple[int, int]]  # name -> (gRPC, metrics), for every topology service
    run_dir: Path
    processes: dict[str, subprocess.Popen] = field(default_factory=dict)
    grace_s: float = 10.0
    _stopped: bool = field(default=False, repr=False)

    def address(self, name: str) -> str:
        """The gRPC address of ``name`` (where it would be when it was not started)."""
        return f"{LOCAL_HOST}:{self.ports[name][0]}"

    def metrics_url(self, name: str) -> str:
        return f"http://{LOCAL_HOST}:{self.ports[name][1]}/metrics"

    def addresses(self) -> dict[str, str]:
        return {name: self.address(name) for name in self.processes}

    def stop(self) -> None:
        """Dependents first: SIGTERM a wave, wait up to ``grace_s``, then SIGKILL what is left."""
        if self._stopped:
            return
        self._stopped = True
        for wave in reversed(self.topology.waves(self.processes)):
            procs = [(n, self.processes[n]) for n in wave]
            for _, proc in procs:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + self.grace_s
            for name, proc in procs:
                try:
                    proc.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    log.warning("%s did not stop within %.0fs: SIGKILL", name, self.grace_s)
                    proc.kill()
                    proc.wait()

    def __enter__(self) -> Launched:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _tail(path: Path, lines: int = 20) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def _wait_serving(launched: Launched, names: list[str], timeout_scale: float) -> None:
    """Block until every service in ``names`` is SERVING; raise if one exits or times out."""
    start = time.monotonic()
    pending = list(names)
    while pending:
        for name in list(pending):
            proc = launched.processes[name]
            log_path = launched.run_dir / f"{name}.log"
            if proc.poll() is not None:
                raise RuntimeError(
                    f"{name} exited with {proc.returncode} while starting; "
                    f"last lines of {log_path}:\n{_tail(log_path)}"
                )
            if health_status(launched.address(name), timeout_s=1.0) == "SERVING":
                log.info("%s SERVING at %s", name, launched.address(name))
                pending.remove(name)
                continue
            limit = launched.topology.services[name].start_period_s * timeout_scale
            if time.monotonic() - start > limit:
                raise TimeoutError(
                    f"{name} not SERVING after {limit:.0f}s; last lines of {log_path}:\n"
                    f"{_tail(log_path)}"
                )
        if pending:
            time.sleep(0.25)


def launch(
    topology: Topology,
    base_port: int | None = None,
    *,
    only: Iterable[str] | None = None,
    run_dir: str | Path | None = None,
    env: dict[str, str] | None = None,
    timeout_scale: float = 1.5,
    grace_s: float = 10.0,
) -> Launched:
    """Start ``only`` (default: every service) and return once all of them are SERVING.

    Args:
        topology: the description (``Topology.load()``).
        base_port: shift every port by ``base_port - topology.base_port`` (None: as written).
        only: names to start; placeholders naming others resolve to where they would be.
        run_dir: folder for the logs (default out/launcher).
        env: extra environment for every process, on top of this one's and the topology's.
        timeout_scale: a service may take ``start_period_s * timeout_scale`` to be SERVING.
        grace_s: SIGTERM -> SIGKILL wait when stopping.
    """
    names = list(topology.services) if only is None else list(only)
    for name in names:
        if name not in topology.services:
            raise KeyError(f"no service {name!r} in {topology.path}")
    offset = 0 if base_port is None else base_port - topology.base_port
    ports = {n: (s.port + offset, s.metrics_port + offset) for n, s in topology.services.items()}
    run_dir = Path(run_dir or DEFAULT_RUN_DIR)
    run_dir.mkdir(parents=True, exist_ok=True)
    launched = Launched(topology, ports, run_dir, grace_s=grace_s)
    try:
        for wave in topology.waves(names):
            for name in wave:
                spec = topology.services[name]
                missing = [d for d in spec.depends_on if d not in names]
                if missing:
                    log.warning("%s: %s not started here", name, ", ".join(missing))
                cmd = spec.command(
                    launched.address,
                    host=LOCAL_HOST,
                    port=ports[name][0],
                    metrics_port=ports[name][1],
                    python=sys.executable,
                )
                child_env = {**os.environ, **spec.env, **(env or {})}
                with open(run_dir / f"{name}.log", "wb") as out:
                    launched.processes[name] = subprocess.Popen(
                        cmd,
                        cwd=ROOT,
                        env=child_env,
                        stdout=out,
                        stderr=subprocess.STDOUT,
                        # in the child before exec: every thread it starts inherits the level
                        preexec_fn=_niceness(spec.nice),
                    )
                log.info("started %s (pid %d): %s", name, launched.processes[name].pid, cmd)
            _wait_serving(launched, wave, timeout_scale)
    except BaseException:
        launched.stop()
        raise
    return launched


def _niceness(level: int) -> Callable[[], None] | None:
    """A ``preexec_fn`` lowering the child's CPU priority by ``level`` (None for 0)."""
    if level == 0:
        return None
    return lambda: os.nice(level)


def free_base_port(topology: Topology) -> int:
    """A base port whose shifted gRPC and metrics ports are all free now."""
    offsets = [
        p - topology.base_port for s in topology.services.values() for p in (s.port, s.metrics_port)
    ]
    for _ in range(50):
        base = random.randrange(20000, 40000, 100)
        try:
            for off in offsets:
                with socket.socket() as s:
                    s.bind(("127.0.0.1", base + off))
        except OSError:
            continue
        return base
    raise RuntimeError("no free port range")


# ----------------------------------------------------------------------------- command line


def _up(args: argparse.Namespace) -> int:
    topology = Topology.load(args.topology)
    only = [n.strip() for n in args.only.split(",") if n.strip()] if args.only else None
    run_dir = Path(args.run_dir)
    pid_file = run_dir / "launcher.pid"
    stop = threading.Event()
    ready = threading.Event()

    def _signal(signum, _frame):
        log.info("signal %s: stopping", signum)
        stop.set()
        if not ready.is_set():  # still starting: abort launch(), which stops what it started
            raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _signal)
    signal.signal(signal.SIGINT, _signal)
    run_dir.mkdir(parents=True, exist_ok=True)
    pid_file.write_text(f"{os.getpid()}\n")  # `down` signals it, then waits for it to vanish
    try:
        try:
            up = launch(topology, args.base_port, only=only, run_dir=run_dir)
        except KeyboardInterrupt:
            return 130
        ready.set()
        with up:
            return _serve(up, run_dir, stop)
    finally:
        pid_file.unlink(missing_ok=True)


def _serve(up: Launched, run_dir: Path, stop: threading.Event) -> int:
    """Print the addresses, then wait for ``stop`` (or a service dying)."""
    state = {
        "pid": os.getpid(),
        "services": {
            n: {"pid": p.pid, "address": up.address(n), "metrics": up.metrics_url(n)}
            for n, p in up.processes.items()
        },
    }
    (run_dir / "services.json").write_text(json.dumps(state, indent=2) + "\n")
    width = max(len(n) for n in up.processes)
    for name in up.processes:
        print(f"{name:<{width}}  {up.address(name):<16}  {up.metrics_url(name)}")
    print(f"all SERVING; logs in {run_dir}; stop with Ctrl-C or `launcher down`", flush=True)
    while not stop.wait(1.0):
        dead = [n for n, p in up.processes.items() if p.poll() is not None]
        if dead:
            log.error("exited: %s (logs in %s); stopping the rest", dead, run_dir)
            return 1
    return 0


def _down(args: argparse.Namespace) -> int:
    pid_file = Path(args.run_dir) / "launcher.pid"
    if not pid_file.exists():
        print(f"nothing running ({pid_file} is missing)")
        return 0
    pid = int(pid_file.read_text().split()[0])
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        print(f"launcher {pid} is gone; removing {pid_file}")
        pid_file.unlink(missing_ok=True)
        return 0
    deadline = time.monotonic() + args.timeout
    while pid_file.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    if pid_file.exists():
        print(f"launcher {pid} still running after {args.timeout:.0f}s", file=sys.stderr)
        return 1
    print(f"stopped launcher {pid}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    up = sub.add_parser("up", help="start the topology and wait for SIGINT / SIGTERM")
    up.add_argument("--topology", default=str(DEFAULT_TOPOLOGY))
    up.add_argument("--only", help="comma-separated service names (default: all)")
    up.add_argument(
        "--base-port", type=int, help="shift every port by N - the lowest gRPC port (50050)"
    )
    down = sub.add_parser("down", help="stop the launcher started with `up`")
    down.add_argument("--timeout", type=float, default=60.0)
    for p in (up, down):
        p.add_argument("--run-dir", default=str(DEFAULT_RUN_DIR), help="pid file and logs")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    return _up(args) if args.command == "up" else _down(args)


if __name__ == "__main__":
    sys.exit(main())
