# Prometheus for a plain `ray start` cluster (also used by docker-compose.yml).
#
# Ray's head writes the scrape targets (every node's metrics export port, the autoscaler and the
# dashboard) to a file-based service-discovery file and rewrites it as nodes join and leave:
#   <temp-dir>/session_latest/prom_metrics_service_discovery.json, linked from
#   <temp-dir>/prom_metrics_service_discovery.json (temp-dir defaults to /tmp/ray).
# Run Prometheus on the head, bound to loopback, and reach it over SSH or the Grafana proxy:
#   prometheus --config.file=deploy/cluster/prometheus.yml --web.listen-address=127.0.0.1:9090
# Project metrics appear as ray_slamuzero_* (see docs/monitoring.md).
global:
  scrape_interval: 10s
  evaluation_interval: 10s

scrape_configs:
  - job_name: ray
    file_sd_configs:
      - files:
          - /tmp/ray/prom_metrics_service_discovery.json
