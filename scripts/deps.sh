#!/usr/bin/env bash
# Installs the Debian 12 packages the build and tests need (run as root). Idempotent.
set -euo pipefail
# chromium: the three.js interop test renders our GLBs in it headless (tests/io/threejs_interop.cpp).
pkgs=(cmake g++ make ccache libeigen3-dev libtinygltf-dev libstb-dev nlohmann-json3-dev catch2 libbenchmark-dev chromium)
# node and npm from Debian only when absent: a node from elsewhere (e.g. NodeSource, npm bundled)
# conflicts with Debian's npm package.
command -v node >/dev/null 2>&1 || pkgs+=(nodejs)
command -v npm >/dev/null 2>&1 || pkgs+=(npm)
missing=()
for p in "${pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq "${missing[@]}"
fi

# npm packages for the io tests, into build/node_modules (each test is skipped with a message
# when its package cannot be had): the Khronos glTF validator, and three + playwright-core for
# the three.js interop test (playwright-core drives the system chromium; it downloads no browser).
if command -v npm >/dev/null 2>&1; then
  npm_missing=()
  # Pinned: a newer playwright-core may need a newer Chromium than Debian ships.
  for spec in gltf-validator three@0.187 playwright-core@1.66; do
    [ -f "build/node_modules/${spec%@*}/package.json" ] || npm_missing+=("$spec")
  done
  if [ ${#npm_missing[@]} -gt 0 ]; then
    mkdir -p build
    npm install --prefix build --no-audit --no-fund --silent "${npm_missing[@]}" >/dev/null 2>&1 \
      || echo "deps: could not install ${npm_missing[*]}; the tests that need them will be skipped" >&2
  fi
fi
