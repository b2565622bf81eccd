# The platform as separate containers: the env service, the federation service (the GBS), one
# learner per UAV (N = 4 in configs/*.yaml), Prometheus scraping all of them, and a driver that
# runs one method over the chain through them (`scfl run --mode remote`). Results land in ./runs.
#
#   docker compose -f deploy/docker-compose.yml up --build
#
# Change the config or method in the driver's command; the services take theirs from the driver.
x-service: &service
  image: scfl:latest
  restart: unless-stopped

services:
  env:
    <<: *service
    build: {context: .., dockerfile: deploy/Dockerfile}
    command: ["scfl-env", "--listen", "0.0.0.0:50051", "--metrics-port", "9100"]
  federation:
    <<: *service
    command: ["scfl-federation", "--listen", "0.0.0.0:50051", "--metrics-port", "9100"]
  learner-0:
    <<: *service
    command: ["scfl-learner", "--listen", "0.0.0.0:50051", "--metrics-port", "9100"]
  learner-1:
    <<: *service
    command: ["scfl-learner", "--listen", "0.0.0.0:50051", "--metrics-port", "9100"]
  learner-2:
    <<: *service
    command: ["scfl-learner", "--listen", "0.0.0.0:50051", "--metrics-port", "9100"]
  learner-3:
    <<: *service
    command: ["scfl-learner", "--listen", "0.0.0.0:50051", "--metrics-port", "9100"]
  driver:
    image: scfl:latest
    depends_on: [env, federation, learner-0, learner-1, learner-2, learner-3]
    command: ["scfl", "run", "--config", "configs/quick.yaml", "--mode", "remote",
              "--env-address", "env:50051", "--federation-address", "federation:50051",
              "--learner-address", "learner-0:50051", "--learner-address", "learner-1:50051",
              "--learner-address", "learner-2:50051", "--learner-address", "learner-3:50051",
              "--metrics-port", "9100", "--out", "/runs/quick-scfl", "--no-progress"]
    volumes: ["../runs:/runs"]
  prometheus:
    image: prom/prometheus:latest
    volumes: ["./prometheus.yml:/etc/prometheus/prometheus.yml:ro"]
    ports: ["9090:9090"]
