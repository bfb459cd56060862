# Grafana datasource for docker-compose.yml: the compose Prometheus, which scrapes every Ray node.
# The name and uid "prometheus" are what Ray's dashboards and ours select.
apiVersion: 1
datasources:
  - name: Prometheus
    uid: prometheus
    type: prometheus
    access: proxy
    url: http://prometheus:9090
    isDefault: true
    editable: false
    jsonData:
      timeInterval: 10s
