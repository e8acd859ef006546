# executor: from deploy/topology.yaml (tests/test_deploy.py checks that they agree).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: executor
  labels: {app.kubernetes.io/name: executor, app.kubernetes.io/part-of: scgrasp}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: executor}
  template:
    metadata:
      labels: {app.kubernetes.io/name: executor, app.kubernetes.io/part-of: scgrasp}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "51051"
        prometheus.io/path: /metrics
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      terminationGracePeriodSeconds: 30
      containers:
        - name: executor
          image: scgrasp:latest
          imagePullPolicy: IfNotPresent
          command: [python, -m, services.executor.server]
          args: [--host, "0.0.0.0", --port, "50051", --metrics-port, "51051"]
          env:
            - {name: PYTHONUNBUFFERED, value: "1"}
            - {name: OMP_NUM_THREADS, value: "1"}
          ports:
            - {name: grpc, containerPort: 50051}
            - {name: metrics, containerPort: 51051}
          # Start-up (loading the world / models): up to 180 s before liveness counts.
          startupProbe:
            grpc: {port: 50051}
            periodSeconds: 5
            failureThreshold: 36
          readinessProbe:
            grpc: {port: 50051}
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc: {port: 50051}
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            requests: {cpu: 1000m, memory: 1536Mi}
            limits: {cpu: "2", memory: 3Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: executor
  labels: {app.kubernetes.io/name: executor, app.kubernetes.io/part-of: scgrasp}
spec:
  clusterIP: None   # headless: dns:///executor:50051 lists every ready pod (round-robin)
  selector: {app.kubernetes.io/name: executor}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc}
    - {name: metrics, port: 51051, targetPort: metrics}
