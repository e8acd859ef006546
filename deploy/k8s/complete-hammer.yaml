# complete-hammer: from deploy/topology.yaml (tests/test_deploy.py checks that they agree).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: complete-hammer
  labels: {app.kubernetes.io/name: complete-hammer, app.kubernetes.io/part-of: scgrasp}
spec:
  # no `replicas`: the HorizontalPodAutoscaler below owns it (apply would reset it)
  selector:
    matchLabels: {app.kubernetes.io/name: complete-hammer}
  template:
    metadata:
      labels: {app.kubernetes.io/name: complete-hammer, app.kubernetes.io/part-of: scgrasp}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "51066"
        prometheus.io/path: /metrics
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      terminationGracePeriodSeconds: 30
      containers:
        - name: complete-hammer
          image: scgrasp:latest
          imagePullPolicy: IfNotPresent
          command: [python, -m, services.complete.server]
          args: [--host, "0.0.0.0", --port, "50066", --metrics-port, "51066",
                 --categories, hammer, --threads, "1", --preload]
          env:
            - {name: PYTHONUNBUFFERED, value: "1"}
            - {name: OMP_NUM_THREADS, value: "1"}
          ports:
            - {name: grpc, containerPort: 50066}
            - {name: metrics, containerPort: 51066}
          # Start-up (loading the world / models): up to 120 s before liveness counts.
          startupProbe:
            grpc: {port: 50066}
            periodSeconds: 5
            failureThreshold: 24
          readinessProbe:
            grpc: {port: 50066}
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc: {port: 50066}
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            requests: {cpu: 500m, memory: 1024Mi}
            limits: {cpu: "1", memory: 2Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: complete-hammer
  labels: {app.kubernetes.io/name: complete-hammer, app.kubernetes.io/part-of: scgrasp}
spec:
  clusterIP: None   # headless: dns:///complete-hammer:50066 lists every ready pod (round-robin)
  selector: {app.kubernetes.io/name: complete-hammer}
  ports:
    - {name: grpc, port: 50066, targetPort: grpc}
    - {name: metrics, port: 51066, targetPort: metrics}
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: complete-hammer
  labels: {app.kubernetes.io/name: complete-hammer, app.kubernetes.io/part-of: scgrasp}
spec:
  scaleTargetRef: {apiVersion: apps/v1, kind: Deployment, name: complete-hammer}
  minReplicas: 1
  maxReplicas: 4
  metrics:
    - type: Resource
      resource:
        name: cpu
        target: {type: Utilization, averageUtilization: 70}
