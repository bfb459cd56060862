# Dashboards: Ray's own (the head writes them into its session dir, shared read-only at /tmp/ray)
# and SLAMuZero's training dashboard from deploy/grafana/dashboards.
apiVersion: 1
providers:
  - name: Ray
    folder: Ray
    type: file
    allowUiUpdates: false
    options:
      path: /tmp/ray/session_latest/metrics/grafana/dashboards
  - name: SLAMuZero
    folder: SLAMuZero
    type: file
    allowUiUpdates: false
    options:
      path: /var/lib/grafana/dashboards/slamuzero
