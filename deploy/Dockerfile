# One image with every binary (scfl, scfl-env, scfl-learner, scfl-federation), built from Debian 12
# packages only, by the same steps as CI: scripts/install-deps.sh, then `make build` (the release
# CMake preset, Ninja, -j2); `--build-arg SCFL_TEST=1` also runs `make test` as CI does.
# The release preset pins -march=x86-64-v3 (CMakeLists.txt): the image gives the bytes of every other build.
#
#   docker build -f deploy/Dockerfile --build-arg SCFL_GIT_COMMIT=$(git rev-parse HEAD) -t scfl:0.1.0 .
#
# (.git is not in the build context, see .dockerignore: the commit comes in as a build argument
# and ends up in every binary's --version and every run folder's run.json.)
FROM debian:12.8 AS build
ARG SCFL_GIT_COMMIT=unknown
ARG SCFL_TEST=0
WORKDIR /src
# The dependency layer first, so that it is cached across source changes.
COPY scripts/install-deps.sh scripts/install-deps.sh
RUN ./scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cmake --preset release -DSCFL_GIT_COMMIT=${SCFL_GIT_COMMIT} >/dev/null \
    && make build \
    && if [ "${SCFL_TEST}" = 1 ]; then make test; fi

FROM debian:12.8
RUN apt-get update && apt-get install -y --no-install-recommends \
      libgrpc++1.51 libgrpc29 libprotobuf32 libprometheus-cpp-core1.0 libprometheus-cpp-pull1.0 \
      libyaml-cpp0.7 libabsl20220623 ca-certificates \
    && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/build/bin/scfl /src/build/bin/scfl-env /src/build/bin/scfl-learner \
     /src/build/bin/scfl-federation /usr/local/bin/
COPY configs /opt/scfl/configs
# An unprivileged user owns the process and what it writes (/runs: the run folders). Compose runs
# the driver as the host user instead (SCFL_UID/SCFL_GID), so files in ./runs are the user's.
RUN groupadd --system --gid 10001 scfl \
    && useradd --system --uid 10001 --gid scfl --home-dir /opt/scfl --shell /usr/sbin/nologin scfl \
    && mkdir -p /runs && chown scfl:scfl /runs
USER scfl
WORKDIR /opt/scfl
# Each service listens on 0.0.0.0:50051 and exposes /metrics on 9100 (see docker-compose.yml).
EXPOSE 50051 9100
# grpc.health.v1 of the server on 50051 (compose names the service: --service scfl.v1.EnvService,
# and gives the TLS files). A TLS service needs the client certificate: set SCFL_HEALTH_ARGS to
# "--tls-cert /certs/NAME.pem --tls-key /certs/NAME.key --tls-ca /certs/ca.pem".
HEALTHCHECK --interval=5s --timeout=3s --start-period=5s --retries=3 \
  CMD scfl health 127.0.0.1:50051 --timeout 2 $SCFL_HEALTH_ARGS
CMD ["scfl", "--help"]
