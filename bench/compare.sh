#!/usr/bin/env bash
# Runs our benches and the available peers on the same shapes in one go and prints
#   ratio <case> <threads> <ours_per_s>/<peer_per_s> = <value>      (> 1: we are faster)
#   roofline <case> <threads> <roofline_ms>/<measured_ms> = <value>   (1 = at the read bandwidth)
# Builds nothing: the bench binaries must exist in BUILD_DIR (cmake --build <dir> --target
# bench_gemm bench_gemm_lowp bench_skinning). Peers: Eigen (inside bench_gemm, always), OpenBLAS
# (dlopen'ed by bench_gemm_lowp when libopenblas is installed), PyTorch CPU (bench/peers/*.py when
# /usr/bin/python3 can import torch).
#
#   bench/compare.sh [BUILD_DIR]        THREADS="1 2" by default; QUICK=1 skips the slow model cases
# CLOCK=cpu rates everything by CPU time instead of wall time (ours: the benchmark's main-thread CPU
# time, decoder: process CPU time; peers: process CPU time). On a machine shared with other
# processes it is the fairer clock at 1 thread; at 2 threads keep the wall clock.
# OMP_WAIT_POLICY defaults to PASSIVE here (what the CLI uses), since the machine may be shared.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
build="${1:-$here/../build}"
threads="${THREADS:-1 2}"
quick="${QUICK:-0}"
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
# OUT_DIR keeps the raw JSON there; REPORT_ONLY=1 re-prints the ratios from an OUT_DIR of an
# earlier run (e.g. once per clock) without running anything.
if [[ -n "${OUT_DIR:-}" ]]; then
  out="$OUT_DIR"
  mkdir -p "$out"
else
  out="$(mktemp -d)"
  trap 'rm -rf "$out"' EXIT
fi
report_only="${REPORT_ONLY:-0}"

need() { [[ -x "$build/$1" ]] || { echo "missing $build/$1 (build it first)" >&2; exit 1; }; }
py=/usr/bin/python3
if [[ $report_only != 1 ]]; then
need bench_gemm_lowp
need bench_gemm

have_torch=0
if [[ -x $py ]] && $py -c "import torch" 2>/dev/null; then have_torch=1; fi

echo "loadavg before: $(cut -d' ' -f1-3 /proc/loadavg) on $(nproc) cores (other processes distort wall times)"
for t in $threads; do
  export OMP_NUM_THREADS=$t
  echo "# threads $t: bench_gemm_lowp" >&2
  lowp_filter='lowp/.*'
  [[ $quick == 1 ]] || lowp_filter='lowp/.*|decoder/.*'
  "$build/bench_gemm_lowp" --benchmark_filter="$lowp_filter" --benchmark_min_time=0.3 \
    --benchmark_format=json --benchmark_out="$out/lowp_$t.json" --benchmark_out_format=json >/dev/null
  echo "# threads $t: bench_gemm (Eigen)" >&2
  "$build/bench_gemm" --benchmark_filter='gemm/(ours_avx512|eigen)/(prefill_257x1024x4096_Wt|decode_1x1024x4096_Wt|decode_1x4096x1024_Wt)' \
    --benchmark_min_time=0.3 --benchmark_format=json --benchmark_out="$out/gemm_$t.json" --benchmark_out_format=json >/dev/null
  if [[ $quick != 1 && -x "$build/bench_skinning" ]]; then
    echo "# threads $t: bench_skinning" >&2
    "$build/bench_skinning" --benchmark_filter='BM_skinning_net/1' --benchmark_format=json \
      --benchmark_out="$out/skin_$t.json" --benchmark_out_format=json >/dev/null || true
  fi
  if [[ $have_torch == 1 ]]; then
    echo "# threads $t: torch peers" >&2
    $py "$here/peers/torch_gemm.py" --threads "$t" >"$out/torch_gemm_$t.json" || true
    $py "$here/peers/torch_decoder.py" --threads "$t" --gemv --runs 2 >"$out/torch_dec_$t.json" || true
    $py "$here/peers/torch_decoder.py" --threads "$t" --gemv --runs 1 --decode 8 --dtype bf16 >"$out/torch_dec_bf16_$t.json" || true
    [[ $quick == 1 ]] || $py "$here/peers/torch_skin.py" --threads "$t" --runs 2 >"$out/torch_skin_$t.json" || true
  fi
done

echo "loadavg after: $(cut -d' ' -f1-3 /proc/loadavg)"
fi
CLOCK="${CLOCK:-wall}" $py - "$out" $threads <<'EOF'
import json, os, re, sys

out, threads = sys.argv[1], sys.argv[2:]
cpu_clock = os.environ.get("CLOCK") == "cpu"
print(f"clock {'cpu' if cpu_clock else 'wall'}")
scale = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}


def bench(path):
    r = {}
    if not os.path.exists(path):
        return r
    for b in json.load(open(path))["benchmarks"]:
        if b.get("error_occurred"):
            continue
        name = re.sub(r"/(real_time|iterations:\d+|min_time:[\d.]+)", "", b["name"])
        b["sec"] = (b["cpu_time"] if cpu_clock else b["real_time"]) * scale[b["time_unit"]]
        # Rates from the benchmark are per wall second; re-based on the chosen clock.
        f = b["real_time"] / b["cpu_time"] if cpu_clock and b["cpu_time"] > 0 else 1.0
        for c in ("W_bytes/s", "bytes/s", "FLOPS"):
            if c in b:
                b[c] *= f
        if cpu_clock and "cpu_ms_per_token" in b:
            b["ms_per_token"], b["prefill_ms"] = b["cpu_ms_per_token"], b["prefill_cpu_ms"]
        r[name] = b
    return r


def peer(path):
    try:
        p = json.loads(open(path).read().strip().splitlines()[-1])
    except Exception:
        return None
    if cpu_clock:
        for wall, cpu in (("ms_per_token", "cpu_ms_per_token"), ("prefill_ms", "prefill_cpu_ms"), ("fwd_ms", "fwd_cpu_ms"),
                          ("f32_ms", "f32_cpu_ms"), ("bf16_ms", "bf16_cpu_ms")):
            if cpu in p:
                p[wall] = p[cpu]
    return p


def ratio(case, t, ours_s, peer_s):
    if ours_s and peer_s:
        print(f"ratio {case} {t} {1 / ours_s:.4g}/{1 / peer_s:.4g} = {peer_s / ours_s:.3f}")


def roof(case, t, roof_ms, ms):
    if roof_ms and ms:
        print(f"roofline {case} {t} {roof_ms:.4g}/{ms:.4g} = {roof_ms / ms:.3f}")


for t in threads:
    lo, ge, sk = bench(f"{out}/lowp_{t}.json"), bench(f"{out}/gemm_{t}.json"), bench(f"{out}/skin_{t}.json")
    sec = lambda d, k: d[k]["sec"] if k in d else None
    bw = lo.get("lowp/stream_read_512MB", {}).get("bytes/s")
    if bw:
        print(f"stream_read {t} {bw / 1e9:.2f} GB/s")
    # GEMM, prefill shape, f32: ours vs Eigen and OpenBLAS.
    ratio("gemm_257x1024x4096_f32_vs_eigen", t, sec(ge, "gemm/ours_avx512/prefill_257x1024x4096_Wt"),
          sec(ge, "gemm/eigen/prefill_257x1024x4096_Wt"))
    ratio("gemm_257x1024x4096_f32_vs_openblas", t, sec(lo, "lowp/f32_ours/prefill_257x1024x4096"),
          sec(lo, "lowp/openblas_sgemm/prefill_257x1024x4096"))
    for fmt in ("bf16_avx512", "int8_avx512"):
        ratio(f"gemm_257x1024x4096_{fmt}_vs_openblas_f32", t, sec(lo, f"lowp/{fmt}/prefill_257x1024x4096"),
              sec(lo, "lowp/openblas_sgemm/prefill_257x1024x4096"))
    # bf16 prefill GEMM (x W^T, 257x1024x4096) on dpbf16ps: the default x view (PUP_LOWP_X), then
    # x rounded to bf16 (one dpbf16ps per pair) and x split hi + lo (two).
    for case, fmt in (("prefill_bf16", "bf16_avx512bf16"), ("prefill_bf16_round", "bf16_avx512bf16_round"),
                      ("prefill_bf16_split", "bf16_avx512bf16_split")):
        ours = sec(lo, f"lowp/{fmt}/prefill_257x1024x4096")
        peer_s = sec(lo, "lowp/openblas_sgemm/prefill_257x1024x4096")
        if ours and peer_s:
            print(f"ratio {case} {t} ours/openblas_f32 = {peer_s / ours:.3f}")
        ratio(f"{case}_vs_ours_f32", t, ours, sec(lo, "lowp/f32_ours/prefill_257x1024x4096"))
        tg = peer(f"{out}/torch_gemm_{t}.json")
        if tg:
            ratio(f"{case}_vs_torch_bf16", t, ours, tg["bf16_ms"] / 1e3)
            ratio(f"{case}_vs_torch_f32", t, ours, tg["f32_ms"] / 1e3)
    # GEMV (decode shapes): ours per precision vs OpenBLAS sgemv / sgemm and Eigen; bandwidth share.
    for shp in ("decode_1x1024x1024", "decode_1x4096x1024", "decode_1x1024x4096"):
        eig = sec(ge, f"gemm/eigen/{shp}_Wt")
        for fmt in ("f32_ours", "bf16_avx512", "bf16_avx512bf16", "bf16_avx512bf16_round", "bf16_avx512bf16_split",
                    "int8_avx512"):
            k = f"lowp/{fmt}/{shp}"
            if k not in lo:
                continue
            ratio(f"gemv_{shp[7:]}_{fmt}_vs_openblas_sgemv", t, sec(lo, k), sec(lo, f"lowp/openblas_sgemv/{shp}"))
            if fmt == "f32_ours":
                ratio(f"gemv_{shp[7:]}_f32_vs_openblas_sgemm", t, sec(lo, k), sec(lo, f"lowp/openblas_sgemm/{shp}"))
                ratio(f"gemv_{shp[7:]}_f32_vs_eigen", t, sec(lo, k), eig)
            if bw:
                wb = lo[k]["W_bytes/s"]
                print(f"bandwidth gemv_{shp[7:]}_{fmt} {t} {wb / 1e9:.2f}/{bw / 1e9:.2f} = {wb / bw:.3f}")
    # Decoder at full size: ms per token against the roofline and the torch peer.
    tp = peer(f"{out}/torch_dec_{t}.json")
    tpb = peer(f"{out}/torch_dec_bf16_{t}.json")
    for prec, key in (("f32", "decoder/f32_fast"), ("f32_ref", "decoder/f32_reference"),
                      ("bf16_ref", "decoder/bf16_reference"), ("int8_ref", "decoder/int8_reference"),
                      ("bf16", "decoder/bf16_fast"), ("int8", "decoder/int8_fast")):
        d = lo.get(key)
        if not d:
            continue
        ms = d["ms_per_token"]
        extra = f"  prefill {d['prefill_ms']:.0f} ms" + (f"  agree {d['agree_pct']:.1f} %" if "agree_pct" in d else "")
        print(f"decode {prec} {t} {ms:.2f} ms/token{extra}")
        if bw:
            roof(f"decode_{prec}", t, d["bytes_per_token"] / bw * 1e3, ms)
        if tp:
            ratio(f"decode_{prec}_vs_torch_fp32_gemv", t, ms / 1e3, tp["ms_per_token"] / 1e3)
        if tpb and prec == "bf16":
            ratio("decode_bf16_vs_torch_bf16", t, ms / 1e3, tpb["ms_per_token"] / 1e3)
        if prec == "f32" and tp:
            ratio("prefill_f32_vs_torch_fp32", t, d["prefill_ms"] / 1e3, tp["prefill_ms"] / 1e3)
        if prec == "bf16_ref" and tp:
            ratio("prefill_bf16_vs_torch_fp32", t, d["prefill_ms"] / 1e3, tp["prefill_ms"] / 1e3)
        if prec == "bf16_ref" and tpb and "prefill_ms" in tpb:
            ratio("prefill_bf16_vs_torch_bf16", t, d["prefill_ms"] / 1e3, tpb["prefill_ms"] / 1e3)
    ts = peer(f"{out}/torch_skin_{t}.json")
    skin = sk.get("BM_skinning_net/1")
    if skin and ts:
        ratio("skinning_net_depth1_8192x70_vs_torch", t, skin["sec"], ts["fwd_ms"] / 1e3)
EOF
