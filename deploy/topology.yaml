# The deployment, described once. Every target reads or is checked against this file:
#   - local processes:  python -m orchestrator.launcher up      (orchestrator/launcher.py)
#   - Docker Compose:   deploy/docker-compose.yml                (tests/test_deploy.py checks it)
#   - Kubernetes:       deploy/k8s/                              (tests/test_deploy.py checks it)
#
# Each service runs `python -m <module> --host H --port <port> --metrics-port <metrics_port>
# <args...>`; the target picks H (127.0.0.1 locally, 0.0.0.0 in a container). An argument may
# name another service's gRPC address as a placeholder, `{name}`, which each target resolves:
#   launcher -> 127.0.0.1:PORT     compose -> NAME:PORT     Kubernetes -> dns:///NAME:PORT
# A service depends on (starts after, waits for) the services its placeholders name.
#
# Fields: module, args, port (gRPC), metrics_port (Prometheus /metrics), env,
# start_period_s (how long start-up, i.e. loading the world / the models, may take before a
# failing health check counts), resources (cpus, memory: the container limit; requests are
# half), replicas, autoscale (Kubernetes HPA: min, max, cpu_percent), category (completion only),
# public (the one port clients reach from outside), nice (CPU priority where services share a
# host: the launcher's `os.nice` level, compose's cpu_shares = the kernel's weight for it, 110 at
# 10; the model services run at 10 so that the orchestrator, which admits and refuses requests,
# is scheduled first on a saturated machine; Kubernetes gives each pod its own CPU request).

image: scgrasp:latest

services:
  executor:
    module: services.executor.server
    args: []
    port: 50051
    metrics_port: 51051
    env: {PYTHONUNBUFFERED: "1", OMP_NUM_THREADS: "1"}
    start_period_s: 180
    resources: {cpus: 2.0, memory: 3Gi}
    replicas: 1   # one simulated world: the scene is state, it does not scale out

  segment:
    module: services.segment.server
    args: []
    port: 50052
    metrics_port: 51052
    env: {PYTHONUNBUFFERED: "1", OMP_NUM_THREADS: "1"}
    start_period_s: 60
    resources: {cpus: 1.0, memory: 1Gi}
    replicas: 1
    nice: 10

  grasp:
    module: services.grasp.server
    args: []
    port: 50053
    metrics_port: 51053
    env: {PYTHONUNBUFFERED: "1", OMP_NUM_THREADS: "1"}
    start_period_s: 60
    resources: {cpus: 1.0, memory: 1Gi}
    replicas: 1
    nice: 10

  # One completion service per category (--preload: SERVING only once its model is loaded).
  complete-apple:
    module: services.complete.server
    category: apple
    args: [--categories, apple, --threads, "1", --preload]
    port: 50061
    metrics_port: 51061
    env: {PYTHONUNBUFFERED: "1", OMP_NUM_THREADS: "1"}
    start_period_s: 120
    resources: {cpus: 1.0, memory: 2Gi}
    replicas: 1
    nice: 10
    autoscale: {min: 1, max: 4, cpu_percent: 70}

  complete-bottle:
    module: services.complete.server
    category: bottle
    args: [--categories, bottle, --threads, "1", --preload]
    port: 50062
    metrics_port: 51062
    env: {PYTHONUNBUFFERED: "1", OMP_NUM_THREADS: "1"}
    start_period_s: 120
    resources: {cpus: 1.0, memory: 2Gi}
    replicas: 1
    nice: 10
    autoscale: {min: 1, max: 4, cpu_percent: 70}

  complete-bowl:
    module: services.complete.server
    category: bowl
    args: [--categories, bowl, --threads, "1", --preload]
    port: 50063
    metrics_port: 51063
    env: {PYTHONUNBUFFERED: "1", OMP_NUM_THREADS: "1"}
    start_period_s: 120
    resources: {cpus: 1.0, memory: 2Gi}
    replicas: 1
    nice: 10
    autoscale: {min: 1, max: 4, cpu_percent: 70}

  complete-box:
    module: services.complete.server
    category: box
    args: [--categories, box, --threads, "1", --preload]
    port: 50064
    metrics_port: 51064
    env: {PYTHONUNBUFFERED: "1", OMP_NUM_THREADS: "1"}
    start_period_s: 120
    resources: {cpus: 1.0, memory: 2Gi}
    replicas: 1
    nice: 10
    autoscale: {min: 1, max: 4, cpu_percent: 70}

  complete-can:
    module: services.complete.server
    category: can
    args: [--categories, can, --threads, "1", --preload]
    port: 50065
    metrics_port: 51065
    env: {PYTHONUNBUFFERED: "1", OMP_NUM_THREADS: "1"}
    start_period_s: 120
    resources: {cpus: 1.0, memory: 2Gi}
    replicas: 1
    nice: 10
    autoscale: {min: 1, max: 4, cpu_percent: 70}

  complete-hammer:
    module: services.complete.server
    category: hammer
    args: [--categories, hammer, --threads, "1", --preload]
    port: 50066
    metrics_port: 51066
    env: {PYTHONUNBUFFERED: "1", OMP_NUM_THREADS: "1"}
    start_period_s: 120
    resources: {cpus: 1.0, memory: 2Gi}
    replicas: 1
    nice: 10
    autoscale: {min: 1, max: 4, cpu_percent: 70}

  orchestrator:
    module: orchestrator.server
    public: true
    args:
      - --executor
      - "{executor}"
      - --segment
      - "{segment}"
      - --grasp
      - "{grasp}"
      - --complete
      - "apple={complete-apple},bottle={complete-bottle},bowl={complete-bowl},\
        box={complete-box},can={complete-can},hammer={complete-hammer}"
    port: 50050
    metrics_port: 51050
    env: {PYTHONUNBUFFERED: "1"}
    start_period_s: 30
    resources: {cpus: 1.0, memory: 1Gi}
    replicas: 1
