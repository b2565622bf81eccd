#!/usr/bin/env bash
# Installs the Debian packages the platform needs, only those that are missing.
# Idempotent and silent when everything is already present.
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  libgrpc++-dev protobuf-compiler-grpc protobuf-compiler libprotobuf-dev
  libabsl-dev libeigen3-dev prometheus-cpp-dev
  libyaml-cpp-dev libcli11-dev nlohmann-json3-dev
  libgtest-dev libgmock-dev googletest libbenchmark-dev
  prometheus python3-matplotlib
  python3-grpcio python3-protobuf python3-yaml docker-compose
  openssl libssl-dev            # mutual TLS: scripts/dev-certs.sh, scfl run's throw-away credentials
  clang libclang-rt-dev         # the libFuzzer harnesses (cmake --preset fuzz, scripts/fuzz.sh)
)

# The Kubernetes API schemas for the manifest test of `scfl sweep --emit-k8s` (tests/unit/cli/experiments):
# npm's kubernetes-models, into build/k8s-validator, where npm is available; without it the test skips.
k8s_models() {
  local dir="$(cd "$(dirname "$0")/.." && pwd)/build/k8s-validator"
  [ -d "$dir/node_modules/kubernetes-models" ] && return 0
  command -v npm >/dev/null 2>&1 || return 0
  mkdir -p "$dir"
  npm install --silent --no-audit --no-fund --prefix "$dir" kubernetes-models@5.1.0 >/dev/null 2>&1 ||
    echo "install-deps: npm could not install kubernetes-models; the Kubernetes manifest test will skip" >&2
}
k8s_models

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq >/dev/null
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
