#!/usr/bin/env bash
# Fast AddressSanitizer + UndefinedBehaviorSanitizer stage for CI: a Debug -DPUP_SANITIZE=ON build
# of the file readers' tests, the core engine's and the reliability area's (hostile and
# degenerate input, interrupted writes), run through ctest. The slow reliability cases (2 million
# faces, the crow twice, the write-window race) are left to the normal Release run.
#   bash scripts/asan_subset.sh            (build dir: build-asan, or $PUP_ASAN_DIR)
set -euo pipefail
cd "$(dirname "$0")/.."
b=${PUP_ASAN_DIR:-build-asan}
jobs=${PUP_JOBS:-2}
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=0:strict_string_checks=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}

targets=(
  test_io_safetensors test_io_pickle test_io_pth test_io_zip test_io_obj test_io_ply_stl test_io_mesh
  test_io_rig_txt test_io_gltf_read test_io_atomic_file test_io_image
  test_core_tensor test_core_autograd test_core_elementwise test_core_reduce test_core_index test_core_linalg
  test_reliability_limits test_reliability_rig_txt test_reliability_interrupt test_reliability_degenerate
)
start=$(date +%s)
cmake -S . -B "$b" -DCMAKE_BUILD_TYPE=Debug -DPUP_SANITIZE=ON -DPUP_BUILD_BENCH=OFF >/dev/null
# Targets that do not exist in this checkout are skipped rather than failing the stage.
known=$(cmake --build "$b" --target help)
have=()
for t in "${targets[@]}"; do
  if grep -qx "\.\.\. $t" <<<"$known"; then have+=("$t"); fi
done
cmake --build "$b" -j"$jobs" --target puppeteer "${have[@]}"
built=$(date +%s)
ctest --test-dir "$b" --output-on-failure -j"$jobs" -R '^(io|core|reliability)\.' \
  -E 'reliability\.(slow|determinism)|while the GLB is being written'
echo "asan_subset: build $((built - start)) s, tests $(( $(date +%s) - built )) s"
