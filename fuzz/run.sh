#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (-fsanitize=fuzzer,address,undefined) and runs each for a
# fixed number of executions, seeded from ../shared/fixtures. Not part of the normal test run.
#   bash fuzz/run.sh [runs per target]   (default 200000)
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-200000}
out=build-fuzz
mkdir -p "$out"
CXX=${CXX:-clang++}
flags=(-std=c++20 -O1 -g -march=native -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -fopenmp -I.)
core=(core/*.cpp core/ops/*.cpp core/kernels/*.cpp)
pth_io=(io/pth.cpp io/pickle.cpp io/zip_reader.cpp io/inflate.cpp io/crc32.cpp)
shared=../shared/fixtures

build() {  # name sources...
  local name=$1; shift
  echo "building $name"
  "$CXX" "${flags[@]}" "$@" "${core[@]}" -o "$out/$name"
}

build pickle_fuzz fuzz/pickle_fuzz.cpp io/pickle.cpp
build pth_fuzz fuzz/pth_fuzz.cpp "${pth_io[@]}"

seeds=$out/seeds_pth
mkdir -p "$seeds" "$out/corpus_pth" "$out/corpus_pickle"
if [ -d "$shared/torch_pth" ]; then cp -n "$shared"/torch_pth/*.pth "$seeds"/ 2>/dev/null || true; fi
cp -n fuzz/regressions/* "$seeds"/ 2>/dev/null || true

"$out/pth_fuzz" -runs="$runs" -max_len=2000000 -rss_limit_mb=2048 "$out/corpus_pth" "$seeds"
"$out/pickle_fuzz" -runs="$runs" -max_len=65536 "$out/corpus_pickle" fuzz/regressions
