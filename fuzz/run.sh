#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (-fsanitize=fuzzer,address,undefined) and runs each for a
# fixed number of executions, seeded from ../shared (copied at run time, never committed) and from
# the regression inputs kept in fuzz/regressions/<target>/. Not part of the normal test run.
#   bash fuzz/run.sh [runs per target] [target ...]
# Default runs: the per-target counts below (the closing note of issue #10 reports them); a number
# given overrides them all. A crash stops the script with libFuzzer's report and leaves the input
# in build-fuzz/crash-<target>-*; keep it (minimised) in fuzz/regressions/<target>/ once fixed.
set -euo pipefail
cd "$(dirname "$0")/.."
override=${1:-}
shift || true
out=build-fuzz
obj=$out/obj
mkdir -p "$out" "$obj"
CXX=${CXX:-clang++}
launcher=()
if command -v ccache >/dev/null 2>&1; then launcher=(ccache); fi
san=(-fsanitize=address,undefined -fno-sanitize-recover=undefined)
cflags=(-std=c++20 -O1 -g -march=native "${san[@]}" -fopenmp -I. -I/usr/include/eigen3 -I/usr/include/stb)
shared=../shared

# Executions per target, sized so the whole script takes ~15 min on an idle core; the slow ones
# (whole glTF scenes and pth zips of up to 2 MB, stb image decodes) get fewer.
declare -A runs=(
  [pickle]=500000 [pth]=3000 [safetensors]=20000 [gltf]=10000 [obj]=500000 [ply]=500000
  [stl]=500000 [rig_txt]=500000 [camera_json]=500000 [image]=10000 [npy]=500000 [flo]=500000
)
declare -A maxlen=(
  [pickle]=65536 [pth]=2000000 [safetensors]=300000 [gltf]=600000 [obj]=65536 [ply]=65536
  [stl]=65536 [rig_txt]=65536 [camera_json]=16384 [image]=65536 [npy]=65536 [flo]=65536
)

# The library sources the readers need, compiled once as instrumented objects (libFuzzer's
# coverage in the library, not only in the harness) and archived, so each target links only what
# it uses. tinygltf is the system's shared library, so its own parser is not instrumented.
lib_srcs=(core/*.cpp core/ops/*.cpp core/kernels/*.cpp rig/mesh.cpp rig/skeleton.cpp rig/animation.cpp
  rig/quat.cpp anim/camera.cpp io/*.cpp)
objs=()
pids=()
for s in "${lib_srcs[@]}"; do
  [ -f "$s" ] || continue
  o=$obj/$(echo "$s" | tr / _).o
  objs+=("$o")
  if [ ! -f "$o" ] || [ "$s" -nt "$o" ] || [ -n "${PUP_FUZZ_REBUILD:-}" ]; then
    "${launcher[@]}" "$CXX" "${cflags[@]}" -fsanitize=fuzzer-no-link -c "$s" -o "$o" &
    pids+=($!)
    if [ ${#pids[@]} -ge "${PUP_FUZZ_JOBS:-2}" ]; then wait "${pids[0]}"; pids=("${pids[@]:1}"); fi
  fi
done
for p in "${pids[@]}"; do wait "$p"; done
rm -f "$out/libpup_fuzz.a"
ar rcs "$out/libpup_fuzz.a" "${objs[@]}"

build() {  # target name
  echo "building $1_fuzz"
  "${launcher[@]}" "$CXX" "${cflags[@]}" -fsanitize=fuzzer "fuzz/$1_fuzz.cpp" "$out/libpup_fuzz.a" \
    -ltinygltf -o "$out/$1_fuzz"
}

seed() {  # target files...   copies readable seed files (missing ones are skipped)
  local d=$out/seeds_$1
  shift
  mkdir -p "$d"
  for f in "$@"; do [ -f "$f" ] && cp -n "$f" "$d/" 2>/dev/null || true; done
}

make_seeds() {
  seed pth "$shared"/fixtures/torch_pth/*.pth
  seed pickle fuzz/regressions/pickle/empty_dict.pkl
  seed safetensors $(find "$shared/fixtures" -name '*.safetensors' -size -300k 2>/dev/null)
  seed gltf $(find "$shared/assets" \( -name '*.glb' -o -name '*.gltf' \) -size -600k 2>/dev/null)
  seed obj $(find "$shared" -name '*.obj' -size -64k 2>/dev/null)
  seed rig_txt $(grep -rl '^joints' "$shared/fixtures" --include='*.txt' 2>/dev/null | head -20)
  seed camera_json "$shared"/clips/*/camera.json
  seed image $(find "$shared/assets" -name 'preview.png' -size -64k 2>/dev/null)
  seed npy $(find "$shared" -name '*.npy' -size -64k 2>/dev/null | head -20)
  seed flo $(find "$shared" -name '*.flo' -size -64k 2>/dev/null | head -20)
  # No PLY or STL in ../shared: small ones of each encoding, written here.
  mkdir -p "$out/seeds_ply" "$out/seeds_stl" "$out/seeds_npy" "$out/seeds_flo"
  printf 'ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n1 1 0 0 0 255\n0 1 0 9 9 9\n3 0 1 2\n4 0 1 2 3\n' >"$out/seeds_ply/quad_ascii.ply"
  python3 - "$out" <<'EOF'
import struct, sys
out = sys.argv[1]
v = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 1)]
f = [(0, 1, 2), (0, 2, 3), (0, 1, 3)]
for enc, e in (("binary_little_endian", "<"), ("binary_big_endian", ">")):
    head = ("ply\nformat %s 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
            "property float nx\nproperty float ny\nproperty float nz\nproperty float u\nproperty float v\n"
            "element face 3\nproperty list uchar uint vertex_indices\nend_header\n" % enc).encode()
    body = b"".join(struct.pack(e + "8f", *p, 0, 0, 1, p[0], p[1]) for p in v)
    body += b"".join(struct.pack(e + "B3I", 3, *t) for t in f)
    open("%s/seeds_ply/tet_%s.ply" % (out, enc), "wb").write(head + body)
tri = b"".join(struct.pack("<12fH", 0, 0, 1, *v[a], *v[b], *v[c], 0) for a, b, c in f)
open(out + "/seeds_stl/tet_binary.stl", "wb").write(b"solid tricky header".ljust(80, b" ") + struct.pack("<I", 3) + tri)
txt = "solid t\n" + "".join(
    "facet normal 0 0 1\n outer loop\n" + "".join("  vertex %g %g %g\n" % v[i] for i in t) + " endloop\nendfacet\n"
    for t in f) + "endsolid t\n"
open(out + "/seeds_stl/tet_ascii.stl", "w").write(txt)
# .npy of the dtypes the reader takes (format 1.0 and 2.0 headers), .flo of 3 x 2 pixels.
def npy(name, descr, shape, payload, version=1):
    d = "{'descr': '%s', 'fortran_order': False, 'shape': %s, }" % (descr, shape)
    lenfmt, pre = ("<H", 10) if version == 1 else ("<I", 12)
    pad = (-(pre + len(d) + 1)) % 64
    hdr = d + " " * pad + "\n"
    blob = b"\x93NUMPY" + bytes([version, 0]) + struct.pack(lenfmt, len(hdr)) + hdr.encode() + payload
    open("%s/seeds_npy/%s.npy" % (out, name), "wb").write(blob)
npy("f4", "<f4", "(2, 3)", struct.pack("<6f", *range(6)))
npy("f8", "<f8", "(3,)", struct.pack("<3d", 1, 2, 3), version=2)
npy("i8", "<i8", "(2, 2, 1)", struct.pack("<4q", -1, 0, 1, 2))
npy("b1", "|b1", "(4,)", bytes([0, 1, 1, 0]))
npy("u1_scalar", "|u1", "()", bytes([7]))
open(out + "/seeds_flo/small.flo", "wb").write(struct.pack("<fii", 202021.25, 3, 2) + struct.pack("<12f", *range(12)))
EOF
}

targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  targets=(pickle pth safetensors gltf obj ply stl rig_txt camera_json image)
  # .npy / .flo readers (io/frames.cpp) join once they exist.
  if grep -q "read_npy" io/*.cpp 2>/dev/null; then targets+=(npy); fi
  if grep -q "read_flo" io/*.cpp 2>/dev/null; then targets+=(flo); fi
fi
make_seeds
for t in "${targets[@]}"; do build "$t"; done

summary=$out/summary.txt
: >"$summary"
for t in "${targets[@]}"; do
  n=${override:-${runs[$t]}}
  corpus=$out/corpus_$t
  mkdir -p "$corpus" "fuzz/regressions/$t"
  # Regressions first, on their own: each must pass before the fuzzer spends time elsewhere.
  if compgen -G "fuzz/regressions/$t/*" >/dev/null; then
    "$out/${t}_fuzz" -rss_limit_mb=2048 fuzz/regressions/"$t"/* >"$out/$t.regressions.log" 2>&1 \
      || { cat "$out/$t.regressions.log"; echo "regression input of $t fails"; exit 1; }
  fi
  echo "fuzzing $t for $n executions"
  start=$(date +%s)
  "$out/${t}_fuzz" -runs="$n" -max_len="${maxlen[$t]}" -rss_limit_mb=2048 -timeout=10 \
    -artifact_prefix="$out/crash-$t-" "$corpus" "$out/seeds_$t" fuzz/regressions/"$t" >"$out/$t.log" 2>&1 \
    || { tail -n 60 "$out/$t.log"; echo "fuzz target $t failed"; exit 1; }
  done_line=$(grep -E '^#[0-9]+.*DONE' "$out/$t.log" | tail -n 1 || true)
  echo "$t: $n runs in $(( $(date +%s) - start )) s, corpus $(ls "$corpus" | wc -l) files; $done_line" | tee -a "$summary"
done
