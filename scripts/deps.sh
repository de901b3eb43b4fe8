#!/usr/bin/env bash
# Installs the Debian 12 packages the build and tests need (run as root). Idempotent.
set -euo pipefail
pkgs=(cmake g++ make ccache libeigen3-dev libtinygltf-dev libstb-dev nlohmann-json3-dev catch2 libbenchmark-dev)
missing=()
for p in "${pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq "${missing[@]}"
fi

# The Khronos glTF validator for the io tests (skipped with a message when it cannot be had).
if command -v npm >/dev/null 2>&1; then
  if [ ! -f build/node_modules/gltf-validator/package.json ]; then
    mkdir -p build
    npm install --prefix build --no-audit --no-fund --silent gltf-validator >/dev/null 2>&1 \
      || echo "deps: could not install gltf-validator; the validator test will be skipped" >&2
  fi
fi
