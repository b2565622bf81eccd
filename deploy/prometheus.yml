# Scrapes every SCFL process of deploy/docker-compose.yml (docs/metrics.md lists the series).
# Every process exports only what it owns: the driver the episodes, the env its steps, the
# federation the rounds, every service its RPCs; all of them scfl_build_info.
global:
  scrape_interval: 5s
  evaluation_interval: 5s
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
