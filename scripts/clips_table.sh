#!/usr/bin/env bash
# The evidence table of issue #8: `puppeteer animate --ground-truth` on every case of
# ../shared/clips, from the rest pose, with masks and the built-in tracker only (no RGB term), as a
# markdown table of 2D joint reprojection error (pixels at the clips' 512^2) and 3D per-vertex
# error (normalised units, longest side 1), ours against holding the rest pose.
#
#   scripts/clips_table.sh [--bin build/puppeteer] [--clips ../shared/clips] [--iters 120]
#                          [--size 128] [--threads 2] [--out DIR] [--cases "A B"]
# Each case's JSON report and animated GLB go to --out (default a temporary folder).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="$here/build/puppeteer"
clips="$here/../shared/clips"
iters=120
size=128
threads=2
out=""
cases=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --bin) bin="$2"; shift 2 ;;
    --clips) clips="$2"; shift 2 ;;
    --iters) iters="$2"; shift 2 ;;
    --size) size="$2"; shift 2 ;;
    --threads) threads="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --cases) cases="$2"; shift 2 ;;
    -h|--help) sed -n '2,10p' "$0"; exit 0 ;;
    *) echo "clips_table.sh: unknown option '$1'" >&2; exit 1 ;;
  esac
done
[[ -x "$bin" ]] || { echo "clips_table.sh: no puppeteer binary at '$bin' (--bin)" >&2; exit 1; }
[[ -d "$clips" ]] || { echo "clips_table.sh: no clips folder at '$clips' (--clips)" >&2; exit 1; }
[[ -n "$out" ]] || out="$(mktemp -d)"
mkdir -p "$out"
shared="$(cd "$clips/.." && pwd)"

# Value of "key": in the text after the first occurrence of "section": (whole text when empty).
field() {
  local text="$1" section="$2" key="$3"
  if [[ -n "$section" ]]; then text="${text#*\"$section\":}"; fi
  sed -n "s/^[^}]*\"$key\":\\([^,}]*\\).*/\\1/p" <<<"$text" | head -1 | tr -d '"'
}
fmt() { LC_ALL=C printf "$1" "$2"; }

if [[ -z "$cases" ]]; then
  cases="$(for d in "$clips"/*/; do [[ -f "$d/gt.json" ]] && basename "$d"; done)"
fi

echo "| case | T | V | J | iters | time (s) | 2D joint err px: ours / rest | 3D vertex err: ours / rest |"
echo "|---|---|---|---|---|---|---|---|"
sum_ours2d=0; sum_rest2d=0; sum_oursv=0; sum_restv=0; n=0
for c in $cases; do
  d="$clips/$c"
  asset="$(tr -d '\n' <"$d/gt.json" | sed -n 's/.*"asset_file": *"\([^"]*\)".*/\1/p')"
  asset="$shared/${asset#shared/}"
  if ! report="$("$bin" animate "$asset" --video "$d/frames" --masks "$d/masks" --ground-truth "$d" --no-rgb \
      --size "$size" --iters "$iters" --threads "$threads" --json -o "$out/$c.glb" 2>"$out/$c.err")"; then
    echo "| $c | failed: $(tail -1 "$out/$c.err") | | | | | | |"
    continue
  fi
  echo "$report" >"$out/$c.json"
  T="$(field "$report" "" frames)"; V="$(field "$report" "" vertices)"; J="$(field "$report" "" joints)"
  it="$(field "$report" "" iters)"; secs="$(field "$report" seconds total)"
  o2="$(field "$report" ours joint_2d_px)"; r2="$(field "$report" rest joint_2d_px)"
  ov="$(field "$report" ours vertex)"; rv="$(field "$report" rest vertex)"
  echo "| $c | $T | $V | $J | $it | $(fmt %.0f "$secs") | $(fmt %.2f "$o2") / $(fmt %.2f "$r2") | $(fmt %.4f "$ov") / $(fmt %.4f "$rv") |"
  sum_ours2d="$(awk -v a="$sum_ours2d" -v b="$o2" 'BEGIN{print a+b}')"
  sum_rest2d="$(awk -v a="$sum_rest2d" -v b="$r2" 'BEGIN{print a+b}')"
  sum_oursv="$(awk -v a="$sum_oursv" -v b="$ov" 'BEGIN{print a+b}')"
  sum_restv="$(awk -v a="$sum_restv" -v b="$rv" 'BEGIN{print a+b}')"
  n=$((n + 1))
done
if [[ $n -gt 0 ]]; then
  avg() { awk -v s="$1" -v n="$n" -v f="$2" 'BEGIN{printf f, s/n}'; }
  echo "| mean ($n cases) | | | | | | $(avg "$sum_ours2d" %.2f) / $(avg "$sum_rest2d" %.2f) | $(avg "$sum_oursv" %.4f) / $(avg "$sum_restv" %.4f) |"
fi
echo
echo "settings: --no-rgb --size $size --iters $iters --threads $threads, masks + built-in LK tracks, from the rest pose;"
echo "errors averaged over frames 1..T-1; 2D in pixels at the clips' 512^2, 3D in normalised units. Reports: $out"
# Times mean little without the machine's load (shared 2-core VMs).
echo "load average at the end: $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo unknown)"
