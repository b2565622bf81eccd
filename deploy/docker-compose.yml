# The platform as separate containers: the env service, the federation service (the GBS), one
# learner per UAV (N = 4 in configs/*.yaml), a driver that runs one method over the chain through
# them (`scfl run --mode remote`), Prometheus scraping all of them and Grafana with the SCFL
# dashboard. Results land in ./runs. deploy/README.md is the walk-through:
#
#   mkdir -p runs
#   SCFL_UID=$(id -u) SCFL_GID=$(id -g) docker compose -f deploy/docker-compose.yml up --build \
#       --exit-code-from driver     # the stack stops when the driver is done, with its status
#
# Every gRPC link is mutual TLS with a credential per principal (docs/reliability.md, "Security"):
# make the development credentials first, into deploy/certs:
#
#   scripts/dev-certs.sh deploy/certs   # the CA (deploy/certs/ca, never mounted) and a folder
#                                       # per container: its own key, certificate and token
#
# Each container mounts only its own folder (deploy/certs/NAME) read-only at /certs: no learner
# sees the driver's token, another learner's, or the CA key; the services' token tables are
# hashes only.
# The files are 0600 and owned by you, so the services run as SCFL_UID/SCFL_GID too. Only the
# metrics endpoints (9100) are plain HTTP, for Prometheus on the compose network.
# The driver starts only once every service answers its gRPC health check (scfl health), and
# Grafana once Prometheus is ready. tests/deploy/compose_local_test.py starts this same topology
# as local processes from the commands below (parsed from this file), so keep them runnable.
x-service: &service
  image: scfl:0.1.0
  restart: unless-stopped
  user: "${SCFL_UID:-10001}:${SCFL_GID:-10001}"
  healthcheck: &health
    test: ["CMD", "scfl", "health", "127.0.0.1:50051", "--timeout", "2"]
    interval: 5s
    timeout: 3s
    retries: 5
    start_period: 10s

services:
  env:
    <<: *service
    volumes: ["./certs/env:/certs:ro"]
    build:
      context: ..
      dockerfile: deploy/Dockerfile
      args: {SCFL_GIT_COMMIT: "${SCFL_GIT_COMMIT:-unknown}"}
    command: ["scfl-env", "--listen", "0.0.0.0:50051", "--metrics-host", "0.0.0.0", "--metrics-port", "9100",
              "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem", "--tls-ca", "/certs/ca.pem",
              "--tokens", "/certs/tokens"]
    healthcheck:
      <<: *health
      test: ["CMD", "scfl", "health", "127.0.0.1:50051", "--service", "scfl.v1.EnvService",
             "--timeout", "2", "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem",
             "--tls-ca", "/certs/ca.pem"]
  federation:
    <<: *service
    volumes: ["./certs/federation:/certs:ro"]
    command: ["scfl-federation", "--listen", "0.0.0.0:50051", "--metrics-host", "0.0.0.0", "--metrics-port", "9100",
              "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem", "--tls-ca", "/certs/ca.pem",
              "--tokens", "/certs/tokens"]
    healthcheck:
      <<: *health
      test: ["CMD", "scfl", "health", "127.0.0.1:50051", "--service", "scfl.v1.FederationService",
             "--timeout", "2", "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem",
             "--tls-ca", "/certs/ca.pem"]
  learner-0:
    <<: *service
    volumes: ["./certs/learner-0:/certs:ro"]
    command: ["scfl-learner", "--listen", "0.0.0.0:50051", "--metrics-host", "0.0.0.0", "--metrics-port", "9100",
              "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem", "--tls-ca", "/certs/ca.pem",
              "--tokens", "/certs/tokens", "--token-file",
              "/certs/token"]
    healthcheck:
      <<: *health
      test: ["CMD", "scfl", "health", "127.0.0.1:50051", "--service", "scfl.v1.LearnerService",
             "--timeout", "2", "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem",
             "--tls-ca", "/certs/ca.pem"]
  learner-1:
    <<: *service
    volumes: ["./certs/learner-1:/certs:ro"]
    command: ["scfl-learner", "--listen", "0.0.0.0:50051", "--metrics-host", "0.0.0.0", "--metrics-port", "9100",
              "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem", "--tls-ca", "/certs/ca.pem",
              "--tokens", "/certs/tokens", "--token-file",
              "/certs/token"]
    healthcheck:
      <<: *health
      test: ["CMD", "scfl", "health", "127.0.0.1:50051", "--service", "scfl.v1.LearnerService",
             "--timeout", "2", "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem",
             "--tls-ca", "/certs/ca.pem"]
  learner-2:
    <<: *service
    volumes: ["./certs/learner-2:/certs:ro"]
    command: ["scfl-learner", "--listen", "0.0.0.0:50051", "--metrics-host", "0.0.0.0", "--metrics-port", "9100",
              "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem", "--tls-ca", "/certs/ca.pem",
              "--tokens", "/certs/tokens", "--token-file",
              "/certs/token"]
    healthcheck:
      <<: *health
      test: ["CMD", "scfl", "health", "127.0.0.1:50051", "--service", "scfl.v1.LearnerService",
             "--timeout", "2", "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem",
             "--tls-ca", "/certs/ca.pem"]
  learner-3:
    <<: *service
    volumes: ["./certs/learner-3:/certs:ro"]
    command: ["scfl-learner", "--listen", "0.0.0.0:50051", "--metrics-host", "0.0.0.0", "--metrics-port", "9100",
              "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem", "--tls-ca", "/certs/ca.pem",
              "--tokens", "/certs/tokens", "--token-file",
              "/certs/token"]
    healthcheck:
      <<: *health
      test: ["CMD", "scfl", "health", "127.0.0.1:50051", "--service", "scfl.v1.LearnerService",
             "--timeout", "2", "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem",
             "--tls-ca", "/certs/ca.pem"]
  driver:
    image: scfl:0.1.0
    restart: "no"
    user: "${SCFL_UID:-10001}:${SCFL_GID:-10001}"
    depends_on:
      env: {condition: service_healthy}
      federation: {condition: service_healthy}
      learner-0: {condition: service_healthy}
      learner-1: {condition: service_healthy}
      learner-2: {condition: service_healthy}
      learner-3: {condition: service_healthy}
    # --final-scrape-wait: the driver stays until Prometheus has scraped its last episodes.
    command: ["scfl", "run", "--config", "configs/quick.yaml", "--mode", "remote",
              "--env-address", "env:50051", "--federation-address", "federation:50051",
              "--learner-address", "learner-0:50051", "--learner-address", "learner-1:50051",
              "--learner-address", "learner-2:50051", "--learner-address", "learner-3:50051",
              "--metrics-host", "0.0.0.0", "--metrics-port", "9100", "--final-scrape-wait", "15",
              "--out", "/runs/quick-scfl", "--no-progress",
              "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem",
              "--tls-ca", "/certs/ca.pem", "--token-file", "/certs/token"]
    healthcheck: {disable: true}
    volumes: ["../runs:/runs", "./certs/driver:/certs:ro"]
  prometheus:
    image: prom/prometheus:v2.42.0
    command: ["--config.file=/etc/prometheus/prometheus.yml", "--storage.tsdb.path=/prometheus"]
    volumes:
      - "./prometheus.yml:/etc/prometheus/prometheus.yml:ro"
      - "prometheus-data:/prometheus"
    ports: ["9090:9090"]
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:9090/-/ready"]
      interval: 5s
      timeout: 3s
      retries: 10
  grafana:
    image: grafana/grafana:10.4.2
    depends_on:
      prometheus: {condition: service_healthy}
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /var/lib/grafana/dashboards/scfl.json
    volumes:
      - "./grafana/provisioning:/etc/grafana/provisioning:ro"
      - "./grafana/dashboards:/var/lib/grafana/dashboards:ro"
    ports: ["3000:3000"]
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:3000/api/health"]
      interval: 5s
      timeout: 3s
      retries: 10

volumes:
  prometheus-data: {}
