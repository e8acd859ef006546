# orchestrator: from deploy/topology.yaml (tests/test_deploy.py checks that they agree).
# The orchestrator's routing: an OrchestratorConfig (orchestrator/config.py) with dns:///
# addresses of the headless Services (each channel balances round-robin over the ready pods).
apiVersion: v1
kind: ConfigMap
metadata:
  name: orchestrator-config
  labels: {app.kubernetes.io/name: orchestrator, app.kubernetes.io/part-of: scgrasp}
data:
  orchestrator.yaml: |
    server:
      host: 0.0.0.0
      port: 50050
      metrics_port: 51050
      max_connection_age_s: 300   # public clients reconnect now and then: pods re-balance
    executor: dns:///executor:50051
    segment: dns:///segment:50052
    grasp: dns:///grasp:50053
    complete:
      apple: dns:///complete-apple:50061
      bottle: dns:///complete-bottle:50062
      bowl: dns:///complete-bowl:50063
      box: dns:///complete-box:50064
      can: dns:///complete-can:50065
      hammer: dns:///complete-hammer:50066
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: orchestrator
  labels: {app.kubernetes.io/name: orchestrator, app.kubernetes.io/part-of: scgrasp}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: orchestrator}
  template:
    metadata:
      labels: {app.kubernetes.io/name: orchestrator, app.kubernetes.io/part-of: scgrasp}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "51050"
        prometheus.io/path: /metrics
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      terminationGracePeriodSeconds: 30
      containers:
        - name: orchestrator
          image: scgrasp:latest
          imagePullPolicy: IfNotPresent
          command: [python, -m, orchestrator.server]
          args: [--config, /etc/scgrasp/orchestrator.yaml]
          env:
            - {name: PYTHONUNBUFFERED, value: "1"}
          ports:
            - {name: grpc, containerPort: 50050}
            - {name: metrics, containerPort: 51050}
          # Start-up (loading the world / models): up to 30 s before liveness counts.
          startupProbe:
            grpc: {port: 50050}
            periodSeconds: 5
            failureThreshold: 6
          readinessProbe:
            grpc: {port: 50050}
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc: {port: 50050}
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            requests: {cpu: 500m, memory: 512Mi}
            limits: {cpu: "1", memory: 1Gi}
          volumeMounts:
            - {name: config, mountPath: /etc/scgrasp, readOnly: true}
      volumes:
        - name: config
          configMap: {name: orchestrator-config}
---
apiVersion: v1
kind: Service
metadata:
  name: orchestrator
  labels: {app.kubernetes.io/name: orchestrator, app.kubernetes.io/part-of: scgrasp}
spec:
  clusterIP: None   # headless: dns:///orchestrator:50050 lists every ready pod (round-robin)
  selector: {app.kubernetes.io/name: orchestrator}
  ports:
    - {name: grpc, port: 50050, targetPort: grpc}
    - {name: metrics, port: 51050, targetPort: metrics}
---
# The public API: one address for remote clients (NodePort 30050 where there is no
# load balancer: `kubectl get svc orchestrator-public`).
apiVersion: v1
kind: Service
metadata:
  name: orchestrator-public
  labels: {app.kubernetes.io/name: orchestrator, app.kubernetes.io/part-of: scgrasp}
spec:
  type: LoadBalancer
  selector: {app.kubernetes.io/name: orchestrator}
  ports:
    - {name: grpc, port: 50050, targetPort: grpc, nodePort: 30050}
