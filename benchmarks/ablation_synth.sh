#!/usr/bin/env bash
# Equal-budget ablation of paper Table 3 on synthetic scenes: trains the variants'
# <configs>/<prefix>_<variant>.yaml runs one after another (resuming any that stopped),
# then scores them on synth-val (and, with --kitti, on a real KITTI folder) with paired
# differences.
# Usage: benchmarks/ablation_synth.sh [--configs training/configs] [--prefix synth_ablation]
#          [--variants final,enc,baseline,arflow] [--size 128x384] [--kitti DIR]
#          [RUNS_DIR=runs/ablation] [SYNTH_VAL=runs/synth-val]
# The bundled model's recipe at equal budget (docs/history.md, "Ablation at equal budget"):
#   benchmarks/ablation_synth.sh --configs experiments/recipe_ablation \
#     --prefix synth_recipe_ablation --variants final,baseline \
#     --size 256x832 --kitti KITTI/training runs/recipe_ablation
set -euo pipefail
configs=training/configs
prefix=synth_ablation
variants_csv=final,enc,baseline,arflow
size=128x384
kitti=
while [[ $# -gt 0 && $1 == --* ]]; do
  case $1 in
    --configs) configs=${2%/}; shift 2 ;;
    --prefix) prefix=$2; shift 2 ;;
    --variants) variants_csv=$2; shift 2 ;;
    --size) size=$2; shift 2 ;;
    --kitti) kitti=$2; shift 2 ;;
    *) echo "unknown option $1 (see the usage at the top of $0)" >&2; exit 2 ;;
  esac
done
runs=${1:-runs/ablation}
val=${2:-runs/synth-val}
IFS=, read -r -a variants <<< "$variants_csv"
# checked first: the scoring comes after hours of training
if [[ ! -d "$val" ]]; then
  echo "synth-val not found at $val: render it first (docs/synthetic_scenes.md)" >&2
  exit 2
fi
if [[ -n "$kitti" && ! -d "$kitti" ]]; then
  echo "KITTI folder not found at $kitti" >&2
  exit 2
fi
for v in "${variants[@]}"; do
  if [[ ! -f "$configs/${prefix}_$v.yaml" ]]; then
    echo "no config $configs/${prefix}_$v.yaml" >&2
    exit 2
  fi
done
for v in "${variants[@]}"; do
  out="$runs/$v"
  if [[ -f "$out/checkpoints/last.pt" ]]; then
    semarflow train --resume "$out"
  else
    semarflow train "$configs/${prefix}_$v.yaml" --out "$out"
  fi
done
has() { [[ ",$variants_csv," == *",$1,"* ]]; }
row() { echo "$1 @$size fp32"; }
ckpts=()
for v in "${variants[@]}"; do ckpts+=(--checkpoint "$v=$runs/$v/checkpoints/last.pt"); done
compares=()
for v in final enc; do
  if has "$v" && has baseline; then compares+=(--compare "$(row "$v"):$(row baseline)"); fi
done
if has final && has enc; then compares+=(--compare "$(row final):$(row enc)"); fi
if has baseline && has arflow; then compares+=(--compare "$(row baseline):$(row arflow)"); fi
# scored in fp32: the ablation compares training recipes, not inference settings
semarflow eval-synth "$val" --methods model "${ckpts[@]}" \
  --input-sizes "$size" --precisions fp32 --per-class --out "$runs/report.json" --force "${compares[@]}"
if [[ -n "$kitti" ]]; then
  semarflow eval-synth "$kitti" --kitti --methods model "${ckpts[@]}" \
    --input-sizes "$size" --precisions fp32 --out "$runs/report_kitti.json" --force "${compares[@]}"
fi
