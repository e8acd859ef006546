# Load every dashboard JSON in /var/lib/grafana/dashboards (deploy/grafana/dashboards).
apiVersion: 1
providers:
  - name: scgrasp
    folder: scgrasp
    type: file
    disableDeletion: true
    options:
      path: /var/lib/grafana/dashboards
