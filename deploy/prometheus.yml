# Scrapes every SCFL process of deploy/docker-compose.yml (docs/metrics.md lists the series).
global:
  scrape_interval: 5s
scrape_configs:
  - job_name: scfl
    static_configs:
      - targets: ["driver:9100"]
        labels: {role: driver}
      - targets: ["env:9100"]
        labels: {role: env}
      - targets: ["federation:9100"]
        labels: {role: federation}
      - targets: ["learner-0:9100", "learner-1:9100", "learner-2:9100", "learner-3:9100"]
        labels: {role: learner}
