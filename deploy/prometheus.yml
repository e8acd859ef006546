# Prometheus for deploy/docker-compose.yml: every service's /metrics (ports from
# deploy/topology.yaml; tests/test_deploy.py checks them). DNS service discovery (type A) finds
# every replica of a service scaled with `docker-compose up --scale complete-apple=3`; the
# `service` label is the compose service, `instance` the replica.
global:
  scrape_interval: 15s
  evaluation_interval: 15s

scrape_configs:
  - job_name: scgrasp
    metrics_path: /metrics
    dns_sd_configs:
      - {names: [executor], type: A, port: 51051, refresh_interval: 30s}
      - {names: [segment], type: A, port: 51052, refresh_interval: 30s}
      - {names: [grasp], type: A, port: 51053, refresh_interval: 30s}
      - {names: [complete-apple], type: A, port: 51061, refresh_interval: 30s}
      - {names: [complete-bottle], type: A, port: 51062, refresh_interval: 30s}
      - {names: [complete-bowl], type: A, port: 51063, refresh_interval: 30s}
      - {names: [complete-box], type: A, port: 51064, refresh_interval: 30s}
      - {names: [complete-can], type: A, port: 51065, refresh_interval: 30s}
      - {names: [complete-hammer], type: A, port: 51066, refresh_interval: 30s}
      - {names: [orchestrator], type: A, port: 51050, refresh_interval: 30s}
    relabel_configs:
      # __meta_dns_name is the name looked up: the compose service.
      - source_labels: [__meta_dns_name]
        target_label: service

  - job_name: prometheus
    static_configs:
      - targets: [localhost:9090]
