# grasp: from deploy/topology.yaml (tests/test_deploy.py checks that they agree).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: grasp
  labels: {app.kubernetes.io/name: grasp, app.kubernetes.io/part-of: scgrasp}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: grasp}
  template:
    metadata:
      labels: {app.kubernetes.io/name: grasp, app.kubernetes.io/part-of: scgrasp}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "51053"
        prometheus.io/path: /metrics
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      terminationGracePeriodSeconds: 30
      containers:
        - name: grasp
          image: scgrasp:latest
          imagePullPolicy: IfNotPresent
          command: [python, -m, services.grasp.server]
          args: [--host, "0.0.0.0", --port, "50053", --metrics-port, "51053"]
          env:
            - {name: PYTHONUNBUFFERED, value: "1"}
            - {name: OMP_NUM_THREADS, value: "1"}
          ports:
            - {name: grpc, containerPort: 50053}
            - {name: metrics, containerPort: 51053}
          # Start-up (loading the world / models): up to 60 s before liveness counts.
          startupProbe:
            grpc: {port: 50053}
            periodSeconds: 5
            failureThreshold: 12
          readinessProbe:
            grpc: {port: 50053}
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc: {port: 50053}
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
  name: grasp
  labels: {app.kubernetes.io/name: grasp, app.kubernetes.io/part-of: scgrasp}
spec:
  clusterIP: None   # headless: dns:///grasp:50053 lists every ready pod (round-robin)
  selector: {app.kubernetes.io/name: grasp}
  ports:
    - {name: grpc, port: 50053, targetPort: grpc}
    - {name: metrics, port: 51053, targetPort: metrics}
