# The whole system in containers: one per service, one completion container per category, the
# orchestrator publishing the public port 50050, Prometheus scraping every /metrics.
# Written by hand from deploy/topology.yaml (names, ports, metrics ports, arguments,
# environment, start periods, resources); tests/test_deploy.py checks that the two agree.
# See deploy/README.md.
#
#   docker-compose -f deploy/docker-compose.yml up -d --build
#   docker-compose -f deploy/docker-compose.yml --profile grafana up -d     # + Grafana on :3000
#   docker-compose -f deploy/docker-compose.yml --profile loadtest up loadtest

x-service: &service
  image: scgrasp:latest
  build: {context: .., dockerfile: deploy/Dockerfile}
  restart: unless-stopped
  init: true
  stop_grace_period: 15s

x-env: &env
  PYTHONUNBUFFERED: "1"

# Each service overrides `test` (its own port) and `start_period` (its loading time).
x-health: &health
  interval: 10s
  timeout: 5s
  retries: 3

services:
  executor:
    <<: *service
    command: [python, -m, services.executor.server, --host, 0.0.0.0, --port, "50051",
              --metrics-port, "51051"]
    environment: {<<: *env, OMP_NUM_THREADS: "1", SCGRASP_GRPC_PORT: "50051"}
    volumes:
      - executor-cache:/home/scgrasp/.cache/scgrasp   # convex decompositions survive restarts
    healthcheck:
      <<: *health
      test: [CMD, python, -m, scgrasp.server.healthcheck, --address, "127.0.0.1:50051"]
      start_period: 180s
    cpus: 2.0
    mem_limit: 3g

  segment:
    <<: *service
    command: [python, -m, services.segment.server, --host, 0.0.0.0, --port, "50052",
              --metrics-port, "51052"]
    environment: {<<: *env, OMP_NUM_THREADS: "1", SCGRASP_GRPC_PORT: "50052"}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, scgrasp.server.healthcheck, --address, "127.0.0.1:50052"]
      start_period: 60s
    cpus: 1.0
    cpu_shares: 110   # topology nice 10: the orchestrator is scheduled first
    mem_limit: 1g

  grasp:
    <<: *service
    command: [python, -m, services.grasp.server, --host, 0.0.0.0, --port, "50053",
              --metrics-port, "51053"]
    environment: {<<: *env, OMP_NUM_THREADS: "1", SCGRASP_GRPC_PORT: "50053"}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, scgrasp.server.healthcheck, --address, "127.0.0.1:50053"]
      start_period: 60s
    cpus: 1.0
    cpu_shares: 110   # topology nice 10: the orchestrator is scheduled first
    mem_limit: 1g

  # One completion container per category; more replicas of one:
  #   docker-compose -f deploy/docker-compose.yml up -d --scale complete-apple=3
  complete-apple:
    <<: *service
    command: [python, -m, services.complete.server, --host, 0.0.0.0, --port, "50061",
              --metrics-port, "51061", --categories, apple, --threads, "1", --preload]
    environment: {<<: *env, OMP_NUM_THREADS: "1", SCGRASP_GRPC_PORT: "50061"}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, scgrasp.server.healthcheck, --address, "127.0.0.1:50061"]
      start_period: 120s
    cpus: 1.0
    cpu_shares: 110   # topology nice 10: the orchestrator is scheduled first
    mem_limit: 2g

  complete-bottle:
    <<: *service
    command: [python, -m, services.complete.server, --host, 0.0.0.0, --port, "50062",
              --metrics-port, "51062", --categories, bottle, --threads, "1", --preload]
    environment: {<<: *env, OMP_NUM_THREADS: "1", SCGRASP_GRPC_PORT: "50062"}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, scgrasp.server.healthcheck, --address, "127.0.0.1:50062"]
      start_period: 120s
    cpus: 1.0
    cpu_shares: 110   # topology nice 10: the orchestrator is scheduled first
    mem_limit: 2g

  complete-bowl:
    <<: *service
    command: [python, -m, services.complete.server, --host, 0.0.0.0, --port, "50063",
              --metrics-port, "51063", --categories, bowl, --threads, "1", --preload]
    environment: {<<: *env, OMP_NUM_THREADS: "1", SCGRASP_GRPC_PORT: "50063"}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, scgrasp.server.healthcheck, --address, "127.0.0.1:50063"]
      start_period: 120s
    cpus: 1.0
    cpu_shares: 110   # topology nice 10: the orchestrator is scheduled first
    mem_limit: 2g

  complete-box:
    <<: *service
    command: [python, -m, services.complete.server, --host, 0.0.0.0, --port, "50064",
              --metrics-port, "51064", --categories, box, --threads, "1", --preload]
    environment: {<<: *env, OMP_NUM_THREADS: "1", SCGRASP_GRPC_PORT: "50064"}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, scgrasp.server.healthcheck, --address, "127.0.0.1:50064"]
      start_period: 120s
    cpus: 1.0
    cpu_shares: 110   # topology nice 10: the orchestrator is scheduled first
    mem_limit: 2g

  complete-can:
    <<: *service
    command: [python, -m, services.complete.server, --host, 0.0.0.0, --port, "50065",
              --metrics-port, "51065", --categories, can, --threads, "1", --preload]
    environment: {<<: *env, OMP_NUM_THREADS: "1", SCGRASP_GRPC_PORT: "50065"}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, scgrasp.server.healthcheck, --address, "127.0.0.1:50065"]
      start_period: 120s
    cpus: 1.0
    cpu_shares: 110   # topology nice 10: the orchestrator is scheduled first
    mem_limit: 2g

  complete-hammer:
    <<: *service
    command: [python, -m, services.complete.server, --host, 0.0.0.0, --port, "50066",
              --metrics-port, "51066", --categories, hammer, --threads, "1", --preload]
    environment: {<<: *env, OMP_NUM_THREADS: "1", SCGRASP_GRPC_PORT: "50066"}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, scgrasp.server.healthcheck, --address, "127.0.0.1:50066"]
      start_period: 120s
    cpus: 1.0
    cpu_shares: 110   # topology nice 10: the orchestrator is scheduled first
    mem_limit: 2g

  orchestrator:
    <<: *service
    command: [python, -m, orchestrator.server, --host, 0.0.0.0, --port, "50050",
              --metrics-port, "51050",
              --executor, "executor:50051", --segment, "segment:50052", --grasp, "grasp:50053",
              --complete, "apple=complete-apple:50061,bottle=complete-bottle:50062,\
                bowl=complete-bowl:50063,box=complete-box:50064,can=complete-can:50065,\
                hammer=complete-hammer:50066"]
    environment: {<<: *env, SCGRASP_GRPC_PORT: "50050"}
    ports: ["50050:50050"]   # the public API
    healthcheck:
      <<: *health
      test: [CMD, python, -m, scgrasp.server.healthcheck, --address, "127.0.0.1:50050"]
      start_period: 30s
    cpus: 1.0
    mem_limit: 1g
    depends_on:
      executor: {condition: service_healthy}
      segment: {condition: service_healthy}
      grasp: {condition: service_healthy}
      complete-apple: {condition: service_healthy}
      complete-bottle: {condition: service_healthy}
      complete-bowl: {condition: service_healthy}
      complete-box: {condition: service_healthy}
      complete-can: {condition: service_healthy}
      complete-hammer: {condition: service_healthy}

  prometheus:
    image: prom/prometheus:v2.53.0
    restart: unless-stopped
    command: [--config.file=/etc/prometheus/prometheus.yml, --storage.tsdb.retention.time=7d]
    volumes:
      - ./prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - prometheus-data:/prometheus
    ports: ["9090:9090"]
    cpus: 0.5
    mem_limit: 512m

  # --- optional (profiles) ------------------------------------------------------------------

  grafana:
    profiles: [grafana]
    image: grafana/grafana:11.1.0
    restart: unless-stopped
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/dashboards:/var/lib/grafana/dashboards:ro
    ports: ["3000:3000"]
    depends_on: [prometheus]
    cpus: 0.5
    mem_limit: 512m

  loadtest:
    profiles: [loadtest]
    image: scgrasp:latest
    build: {context: .., dockerfile: deploy/Dockerfile}
    restart: "no"
    command:
      - python
      - -m
      - benchmarks
      - load
      - --address
      - orchestrator:50050
      - --metrics-urls
      - "http://orchestrator:51050/metrics,http://segment:51052/metrics,\
        http://grasp:51053/metrics,http://complete-apple:51061/metrics"
    environment: {<<: *env}
    depends_on:
      orchestrator: {condition: service_healthy}
    cpus: 1.0
    mem_limit: 1g

volumes:
  executor-cache:
  prometheus-data:
