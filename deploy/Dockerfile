# One image with every binary (scfl, scfl-env, scfl-learner, scfl-federation), built from Debian 12
# packages only. Portable code (no -march=native): the image runs on any x86-64 host.
FROM debian:12 AS build
RUN apt-get update && apt-get install -y --no-install-recommends \
      build-essential cmake ninja-build pkg-config \
      libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler \
      libabsl-dev libeigen3-dev prometheus-cpp-dev libyaml-cpp-dev libcli11-dev \
      nlohmann-json3-dev libgtest-dev libgmock-dev googletest libbenchmark-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release -DSCFL_NATIVE=OFF -DBUILD_TESTING=OFF \
    && cmake --build /build -j2 --target scfl scfl-env scfl-learner scfl-federation

FROM debian:12
RUN apt-get update && apt-get install -y --no-install-recommends \
      libgrpc++1.51 libgrpc29 libprotobuf32 libprometheus-cpp-core1.0 libprometheus-cpp-pull1.0 \
      libyaml-cpp0.7 libabsl20220623 ca-certificates \
    && rm -rf /var/lib/apt/lists/*
COPY --from=build /build/bin/scfl /build/bin/scfl-env /build/bin/scfl-learner \
     /build/bin/scfl-federation /usr/local/bin/
COPY configs /opt/scfl/configs
WORKDIR /opt/scfl
# Each service listens on 0.0.0.0:50051 and exposes /metrics on 9100 (see docker-compose.yml).
EXPOSE 50051 9100
CMD ["scfl", "--help"]
