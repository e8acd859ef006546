# segment: from deploy/topology.yaml (tests/test_deploy.py checks that they agree).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: segment
  labels: {app.kubernetes.io/name: segment, app.kubernetes.io/part-of: scgrasp}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: segment}
  template:
    metadata:
      labels: {app.kubernetes.io/name: segment, app.kubernetes.io/part-of: scgrasp}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "51052"
        prometheus.io/path: /metrics
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      terminationGracePeriodSeconds: 30
      containers:
        - name: segment
          image: scgrasp:latest
          imagePullPolicy: IfNotPresent
          command: [python, -m, services.segment.server]
          args: [--host, "0.0.0.0", --port, "50052", --metrics-port, "51052"]
          env:
            - {name: PYTHONUNBUFFERED, value: "1"}
            - {name: OMP_NUM_THREADS, value: "1"}
          ports:
            - {name: grpc, containerPort: 50052}
            - {name: metrics, containerPort: 51052}
          # Start-up (loading the world / models): up to 60 s before liveness counts.
          startupProbe:
            grpc: {port: 50052}
            periodSeconds: 5
            failureThreshold: 12
          readinessProbe:
            grpc: {port: 50052}
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc: {port: 50052}
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            requests: {cpu: 500m, memory: 512Mi}
            limits: {cpu: "1", memory: 1Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: segment
  labels: {app.kubernetes.io/name: segment, app.kubernetes.io/part-of: scgrasp}
spec:
  clusterIP: None   # headless: dns:///segment:50052 lists every ready pod (round-robin)
  selector: {app.kubernetes.io/name: segment}
  ports:
    - {name: grpc, port: 50052, targetPort: grpc}
    - {name: metrics, port: 51052, targetPort: metrics}
