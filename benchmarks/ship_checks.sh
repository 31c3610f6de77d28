#!/usr/bin/env bash
# Every measurement a new bundled model is shipped with (docs/training.md, "Shipping a new
# bundled model"), in two one-thread lanes, each report written as JSON into OUT:
#   lane A: synth-val 200 at 256 x 832 (per class; the report ship_model.py records),
#           semantic input shuffled / blank, refinement (variational, dis), the default
#           inference path against torch fp32, the README's example figure
#   lane B: the same on a real KITTI folder (plain, refined, default path), both
#           benchmarks at 128 x 384, and `semarflow demo` (the sample bag's EPE)
# Usage: benchmarks/ship_checks.sh [--kitti DIR] [--camera image_0] CHECKPOINT NAME OUT
#          [SYNTH_VAL=runs/synth-val]
#   NAME: the row name, e.g. "SemARFlow v9 (bundled)"; rows are "NAME @256x832 fp32" etc.
# The figure and the demo use the bundled weights (semarflow_core/weights), so copy the
# candidate there first. Each lane's log: OUT/laneA.log, OUT/laneB.log; any failure ends
# the script non-zero after both lanes finish.
set -euo pipefail
kitti=
camera=auto
while [[ $# -gt 0 && $1 == --* ]]; do
  case $1 in
    --kitti) kitti=$2; shift 2 ;;
    --camera) camera=$2; shift 2 ;;
    *) echo "unknown option $1 (see the usage at the top of $0)" >&2; exit 2 ;;
  esac
done
if [[ $# -lt 3 ]]; then
  echo "usage: $0 [--kitti DIR] [--camera CAM] CHECKPOINT NAME OUT [SYNTH_VAL]" >&2
  exit 2
fi
ckpt=$1 name=$2 out=$3 val=${4:-runs/synth-val}
py=${PYTHON:-python}
for path in "$ckpt" "$val" ${kitti:+"$kitti"}; do
  if [[ ! -e "$path" ]]; then echo "not found: $path" >&2; exit 2; fi
done
if [[ -e "$out" ]]; then echo "$out exists: give a new folder (nothing is overwritten)" >&2; exit 2; fi
mkdir -p "$out"
export OMP_NUM_THREADS=1
acc=(semarflow eval-synth)
model=(--methods model --checkpoint "$name=$ckpt" --precisions fp32 --engine torch --threads 1)
fast=("$py" benchmarks/accuracy_fast_paths.py --checkpoint "$ckpt" --size 256x832
      --paths "torch fp32,default (auto)" --threads 1)
kitti_args=(--kitti --camera "$camera")

lane_a() {
  set -e
  "${acc[@]}" "$val" "${model[@]}" --input-sizes 256x832 --per-class --out "$out/synth200.json"
  "${acc[@]}" "$val" "${model[@]}" --input-sizes 256x832 --semantics shuffled,blank \
    --out "$out/synth200_sem.json"
  "${acc[@]}" "$val" "${model[@]}" --input-sizes 256x832 --refine variational,dis \
    --out "$out/synth200_refine.json"
  "${fast[@]}" "$val" --out "$out/fast_synth.json"
  "$py" benchmarks/figure_synth_val.py --checkpoint "$ckpt" "$val" "$out/synth_val_examples.png"
}

lane_b() {
  set -e
  if [[ -n "$kitti" ]]; then
    "${acc[@]}" "$kitti" "${kitti_args[@]}" "${model[@]}" --input-sizes 256x832 \
      --refine none,variational,dis --out "$out/kitti.json"
    "${acc[@]}" "$kitti" "${kitti_args[@]}" "${model[@]}" --input-sizes 128x384 \
      --out "$out/kitti_128.json"
    "${fast[@]}" "$kitti" "${kitti_args[@]}" --out "$out/fast_kitti.json"
  fi
  "${acc[@]}" "$val" "${model[@]}" --input-sizes 128x384 --out "$out/synth200_128.json"
  semarflow demo --out "$out/demo" --no-progress
}

lane_a > "$out/laneA.log" 2>&1 & pid_a=$!
lane_b > "$out/laneB.log" 2>&1 & pid_b=$!
status=0
wait "$pid_a" || { echo "lane A failed: $out/laneA.log" >&2; status=1; }
wait "$pid_b" || { echo "lane B failed: $out/laneB.log" >&2; status=1; }
if [[ $status -eq 0 ]]; then echo "all checks written to $out"; fi
exit $status
