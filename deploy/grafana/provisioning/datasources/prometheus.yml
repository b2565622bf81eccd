# The compose stack's Prometheus, as the default data source (uid "prometheus", which the
# dashboard's panels name).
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
      timeInterval: 5s   # the scrape interval of deploy/prometheus.yml ($__rate_interval >= 4x)
