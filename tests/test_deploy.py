"""Deployment (deploy/): the compose file, the Kubernetes manifests and the local launcher all
follow deploy/topology.yaml, and the launcher's stack picks an apple for a remote client."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import grpc
import psutil
import pytest
import yaml

from orchestrator.launcher import CONTAINER_HOST, ROOT, Topology, free_base_port, launch
from orchestrator.server import parse_config as parse_orchestrator
from scgrasp.server import ServerConfig, start_server
from scgrasp.server.healthcheck import main as healthcheck

DEPLOY = ROOT / "deploy"
K8S = DEPLOY / "k8s"
CATEGORIES = {"apple", "bottle", "bowl", "box", "can", "hammer"}
COMPOSE_EXTRAS = {"prometheus": None, "grafana": ["grafana"], "loadtest": ["loadtest"]}
APPLE_PICK = ["executor", "segment", "grasp", "complete-apple", "orchestrator"]


@pytest.fixture(scope="module")
def topology() -> Topology:
    return Topology.load(DEPLOY / "topology.yaml")


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((DEPLOY / "docker-compose.yml").read_text())


@pytest.fixture(scope="module")
def k8s() -> dict[tuple[str, str], dict]:
    """(kind, name) -> manifest, from every file the kustomization lists."""
    kustomization = yaml.safe_load((K8S / "kustomization.yaml").read_text())
    out: dict[tuple[str, str], dict] = {}
    for name in kustomization["resources"]:
        for doc in yaml.safe_load_all((K8S / name).read_text()):
            if doc:
                key = (doc["kind"], doc["metadata"]["name"])
                assert key not in out, f"{key} twice"
                out[key] = doc
    return out


def _bytes(quantity: str | int) -> int:
    """'3Gi', '3g', '512Mi', '512m' (compose) or a number of bytes."""
    s = str(quantity).strip()
    units = {"Ki": 2**10, "Mi": 2**20, "Gi": 2**30, "k": 2**10, "m": 2**20, "g": 2**30}
    for suffix in sorted(units, key=len, reverse=True):
        if s.endswith(suffix) or s.endswith(suffix.upper()):
            return int(float(s[: -len(suffix)]) * units[suffix])
    return int(s)


def _cpus(quantity: str | float) -> float:
    s = str(quantity)
    return float(s[:-1]) / 1000 if s.endswith("m") else float(s)


# ----------------------------------------------------------------------------- the description


def test_topology_names_every_service_and_category(topology):
    assert {"executor", "segment", "grasp", "orchestrator"} <= set(topology.services)
    assert set(topology.categories) == CATEGORIES
    for category, name in topology.categories.items():
        spec = topology.services[name]
        assert name == f"complete-{category}"
        assert spec.module == "services.complete.server"
        assert spec.args[spec.args.index("--categories") + 1] == category
        assert spec.autoscale and spec.autoscale["min"] <= spec.autoscale["max"]
    orchestrator = topology.services["orchestrator"]
    assert orchestrator.public
    assert set(orchestrator.depends_on) == set(topology.services) - {"orchestrator"}


def test_topology_rejects_unknown_placeholders(tmp_path):
    bad = tmp_path / "topology.yaml"
    bad.write_text("services:\n  a: {module: m, port: 1, metrics_port: 2, args: ['{nowhere}']}\n")
    with pytest.raises(ValueError, match="nowhere"):
        Topology.load(bad)


# ----------------------------------------------------------------------------- Docker Compose


def test_docker_compose_accepts_the_file():
    binary = shutil.which("docker-compose")
    if binary is None:
        pytest.skip("the docker-compose binary is not installed (apt-get install docker-compose)")
    run = subprocess.run(
        [binary, "-f", str(DEPLOY / "docker-compose.yml"), "config", "-q"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr


def test_compose_follows_the_topology(topology, compose):
    services = compose["services"]
    assert set(services) == set(topology.services) | set(COMPOSE_EXTRAS)
    for name, profiles in COMPOSE_EXTRAS.items():
        assert services[name].get("profiles") == profiles, name

    def resolve(name: str) -> str:
        return f"{name}:{topology.services[name].port}"

    for name, spec in topology.services.items():
        svc = services[name]
        assert svc["image"] == topology.image
        assert svc["command"] == spec.command(resolve, host=CONTAINER_HOST), name
        env = {k: str(v) for k, v in svc["environment"].items()}
        assert env.items() >= spec.env.items(), name
        assert env["SCGRASP_GRPC_PORT"] == str(spec.port)
        health = svc["healthcheck"]
        assert health["test"][:4] == ["CMD", "python", "-m", "scgrasp.server.healthcheck"]
        assert f"127.0.0.1:{spec.port}" in health["test"], name
        assert health["start_period"] == f"{spec.start_period_s:.0f}s", name
        assert svc["restart"] == "unless-stopped"
        assert float(svc["cpus"]) == float(spec.resources["cpus"]), name
        assert int(svc.get("cpu_shares", 1024)) == spec.cpu_shares, name
        assert _bytes(svc["mem_limit"]) == _bytes(spec.resources["memory"]), name
        depends = svc.get("depends_on", {})
        assert set(depends) == set(spec.depends_on), name
        assert all(d["condition"] == "service_healthy" for d in depends.values())
        published = svc.get("ports", [])
        assert published == ([f"{spec.port}:{spec.port}"] if spec.public else []), name
    for name, svc in services.items():
        depends = svc.get("depends_on", [])
        assert set(depends) <= set(services), f"{name} depends on a missing service"


def test_prometheus_scrapes_every_metrics_port(topology):
    config = yaml.safe_load((DEPLOY / "prometheus.yml").read_text())
    job = next(j for j in config["scrape_configs"] if j["job_name"] == "scgrasp")
    targets = {(sd["names"][0], sd["port"]) for sd in job["dns_sd_configs"]}
    assert targets == {(n, s.metrics_port) for n, s in topology.services.items()}


def test_grafana_is_provisioned():
    g = DEPLOY / "grafana"
    ds = yaml.safe_load((g / "provisioning/datasources/prometheus.yml").read_text())
    (source,) = ds["datasources"]
    assert source["url"] == "http://prometheus:9090"
    provider = yaml.safe_load((g / "provisioning/dashboards/scgrasp.yml").read_text())
    assert provider["providers"][0]["options"]["path"] == "/var/lib/grafana/dashboards"
    dashboard = json.loads((g / "dashboards/scgrasp.json").read_text())
    assert dashboard["panels"]
    for panel in dashboard["panels"]:
        assert panel["datasource"]["uid"] == source["uid"]
        assert all(t["expr"] for t in panel["targets"])


def test_dockerfile_builds_one_non_root_image_with_a_grpc_healthcheck():
    text = (DEPLOY / "Dockerfile").read_text()
    assert [line for line in text.splitlines() if line.startswith("FROM")] == [
        "FROM python:3.11-slim"
    ]
    for package in ("libusb-1.0-0", "libgl1", "libgomp1", "libegl1"):
        assert package in text
    assert "torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu" in text
    assert "\nUSER scgrasp\n" in text
    assert "scgrasp.server.healthcheck" in text.split("HEALTHCHECK", 1)[1]
    ignore = (DEPLOY / "Dockerfile.dockerignore").read_text().split()
    assert {".venv", "data", "out"} <= set(ignore)
    assert "services/complete/checkpoints" not in ignore  # the models go into the image


# ----------------------------------------------------------------------------- Kubernetes


def test_kustomization_lists_every_manifest():
    kustomization = yaml.safe_load((K8S / "kustomization.yaml").read_text())
    files = {p.name for p in K8S.glob("*.yaml")} - {"kustomization.yaml"}
    assert sorted(kustomization["resources"]) == sorted(files)


def _container(deployment: dict) -> dict:
    (container,) = deployment["spec"]["template"]["spec"]["containers"]
    return container


def test_k8s_follows_the_topology(topology, k8s):
    def resolve(name: str) -> str:
        return f"dns:///{name}:{topology.services[name].port}"

    for name, spec in topology.services.items():
        deployment = k8s[("Deployment", name)]
        if spec.autoscale:  # the HPA owns the replica count
            assert "replicas" not in deployment["spec"], name
        else:
            assert deployment["spec"]["replicas"] == spec.replicas, name
        labels = deployment["spec"]["template"]["metadata"]["labels"]
        assert deployment["spec"]["selector"]["matchLabels"].items() <= labels.items()
        c = _container(deployment)
        assert c["image"] == topology.image
        assert c["command"] == ["python", "-m", spec.module]
        if name != "orchestrator":
            assert c["args"] == spec.command(resolve, host=CONTAINER_HOST)[3:], name
        env = {e["name"]: e["value"] for e in c.get("env", [])}
        assert env.items() >= spec.env.items(), name
        ports = {p["name"]: p["containerPort"] for p in c["ports"]}
        assert ports == {"grpc": spec.port, "metrics": spec.metrics_port}, name
        for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
            assert c[probe]["grpc"] == {"port": spec.port}, (name, probe)
        startup = c["startupProbe"]
        assert startup["periodSeconds"] * startup["failureThreshold"] >= spec.start_period_s
        limits, requests = c["resources"]["limits"], c["resources"]["requests"]
        assert _cpus(limits["cpu"]) == float(spec.resources["cpus"]), name
        assert _bytes(limits["memory"]) == _bytes(spec.resources["memory"]), name
        assert _cpus(requests["cpu"]) <= _cpus(limits["cpu"])
        assert _bytes(requests["memory"]) <= _bytes(limits["memory"])
        annotations = deployment["spec"]["template"]["metadata"]["annotations"]
        assert annotations["prometheus.io/port"] == str(spec.metrics_port)

        service = k8s[("Service", name)]
        assert service["spec"]["clusterIP"] == "None", f"{name}: headless for dns:///"
        assert service["spec"]["selector"].items() <= labels.items()
        svc_ports = {p["name"]: p["port"] for p in service["spec"]["ports"]}
        assert svc_ports == {"grpc": spec.port, "metrics": spec.metrics_port}

        if spec.autoscale:
            hpa = k8s[("HorizontalPodAutoscaler", name)]
            assert hpa["spec"]["scaleTargetRef"] == {
                "apiVersion": "apps/v1",
                "kind": "Deployment",
                "name": name,
            }
            assert hpa["spec"]["minReplicas"] == spec.autoscale["min"]
            assert hpa["spec"]["maxReplicas"] == spec.autoscale["max"]
            (metric,) = hpa["spec"]["metrics"]
            target = metric["resource"]["target"]["averageUtilization"]
            assert target == spec.autoscale["cpu_percent"]
    for category, name in topology.categories.items():
        for kind in ("Deployment", "Service", "HorizontalPodAutoscaler"):
            assert (kind, name) in k8s, f"{category}: no {kind}"


def test_k8s_orchestrator_routes_from_a_configmap_like_the_topology(topology, k8s, tmp_path):
    spec = topology.services["orchestrator"]
    c = _container(k8s[("Deployment", "orchestrator")])
    config_path = Path(c["args"][c["args"].index("--config") + 1])
    (mount,) = c["volumeMounts"]
    assert config_path.parent == Path(mount["mountPath"])
    volumes = k8s[("Deployment", "orchestrator")]["spec"]["template"]["spec"]["volumes"]
    (volume,) = [v for v in volumes if v["name"] == mount["name"]]
    configmap = k8s[("ConfigMap", volume["configMap"]["name"])]
    local = tmp_path / config_path.name
    local.write_text(configmap["data"][config_path.name])
    from_k8s = parse_orchestrator(["--config", str(local)])

    def resolve(name: str) -> str:
        return f"dns:///{name}:{topology.services[name].port}"

    from_topology = parse_orchestrator(spec.command(resolve, host=CONTAINER_HOST)[3:])
    assert from_k8s.model_dump(exclude={"server"}) == from_topology.model_dump(exclude={"server"})
    for key in ("host", "port", "metrics_port"):
        assert getattr(from_k8s.server, key) == getattr(from_topology.server, key)
    public = [
        s
        for (kind, _), s in k8s.items()
        if kind == "Service" and s["spec"].get("type") in ("LoadBalancer", "NodePort")
    ]
    assert [p["port"] for s in public for p in s["spec"]["ports"]] == [spec.port]
    assert public[0]["spec"]["selector"] == {"app.kubernetes.io/name": "orchestrator"}


# ----------------------------------------------------------------------------- health check


def test_healthcheck_exits_zero_only_when_serving():
    assert healthcheck(["--address", "127.0.0.1:1", "--timeout", "0.5"]) == 1
    handle = start_server("probe", ServerConfig(), lambda _server: None, ["x.Probe"])
    try:
        assert healthcheck(["--address", handle.address, "--timeout", "2"]) == 1
        handle.set_serving(True)
        assert healthcheck(["--address", handle.address, "--timeout", "2"]) == 0
        assert healthcheck(["--address", handle.address, "--service", "x.Probe"]) == 0
        assert healthcheck(["--address", handle.address, "--service", "x.Other"]) == 1
    finally:
        handle.stop(0)


# ----------------------------------------------------------------------------- the launcher


def test_launcher_up_and_down_from_the_command_line(topology, tmp_path):
    base = free_base_port(topology)
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "orchestrator.launcher"]
    up = subprocess.Popen(
        [*cmd, "up", "--only", "grasp", "--base-port", str(base), "--run-dir", str(run_dir)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        lines = []
        for line in up.stdout:
            lines.append(line)
            if line.startswith("all SERVING"):
                break
        assert lines and lines[-1].startswith("all SERVING"), lines
        grasp = f"127.0.0.1:{base + 3}"
        assert grasp in lines[0]
        assert healthcheck(["--address", grasp]) == 0
        state = json.loads((run_dir / "services.json").read_text())
        child = state["services"]["grasp"]["pid"]
        down = subprocess.run(
            [*cmd, "down", "--run-dir", str(run_dir)], cwd=ROOT, timeout=60, capture_output=True
        )
        assert down.returncode == 0, down.stdout
        assert up.wait(30) == 0
        assert not (run_dir / "launcher.pid").exists()
        with pytest.raises(ProcessLookupError):
            os.kill(child, 0)
    finally:
        if up.poll() is None:
            up.send_signal(signal.SIGINT)
            up.wait(30)


@pytest.mark.slow
def test_launched_stack_picks_the_green_apple_for_a_remote_client(topology, tmp_path):
    from orchestrator.client import Client
    from scgrasp.api.v1 import executor_pb2, executor_pb2_grpc

    started = time.monotonic()
    with launch(
        topology, base_port=free_base_port(topology), only=APPLE_PICK, run_dir=tmp_path
    ) as up:
        assert set(up.processes) == set(APPLE_PICK)
        # the model services below the orchestrator (topology ``nice``), all their threads
        for name, proc in up.processes.items():
            threads = psutil.Process(proc.pid).threads()
            levels = {os.getpriority(os.PRIO_PROCESS, t.id) for t in threads}
            assert levels == {topology.services[name].nice}, (name, levels)
        assert topology.services["complete-apple"].nice > topology.services["orchestrator"].nice
        with grpc.insecure_channel(up.address("executor")) as channel:
            scene = executor_pb2_grpc.ExecutorServiceStub(channel).Reset(
                executor_pb2.ResetRequest(seed=5, layout="B", clutter=executor_pb2.CLUTTER_NORMAL),
                timeout=120,
            )
        assert any(o.is_target for o in scene.scene.objects)
        with Client(up.address("orchestrator")) as client:
            result = client.pick("green apple", completion=True)
        assert result.plan.category == "apple"
        assert result.success, [(a.outcome, a.detail) for a in result.attempts]
        with urllib.request.urlopen(up.metrics_url("orchestrator"), timeout=10) as r:
            assert b"grpc_server_handled_total" in r.read()
        processes = list(up.processes.values())
    assert all(p.poll() is not None for p in processes), "a service outlived stop()"
    print(f"launch + reset + pick + stop: {time.monotonic() - started:.1f}s")
