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
