#!/usr/bin/env bash
# Equal-budget ablation of paper Table 3 on synthetic scenes: trains the four
# training/configs/synth_ablation_*.yaml runs one after another (resuming any that stopped),
# then scores them on synth-val next to the bundled model.
# Usage: benchmarks/ablation_synth.sh [RUNS_DIR=runs/ablation] [SYNTH_VAL=runs/synth-val]
set -euo pipefail
runs=${1:-runs/ablation}
val=${2:-runs/synth-val}
py=${PYTHON:-python}
variants=(final enc baseline arflow)
if [[ ! -d "$val" ]]; then  # checked first: the scoring comes after hours of training
  echo "synth-val not found at $val: render it first (docs/synthetic_scenes.md)" >&2
  exit 2
fi
for v in "${variants[@]}"; do
  out="$runs/$v"
  if [[ -f "$out/checkpoints/last.pt" ]]; then
    semarflow train --resume "$out"
  else
    semarflow train "training/configs/synth_ablation_$v.yaml" --out "$out"
  fi
done
ckpts=()
for v in "${variants[@]}"; do ckpts+=(--checkpoint "$v=$runs/$v/checkpoints/last.pt"); done
# scored at the training size (128 x 384) and in fp32: the ablation compares training
# recipes, not inference settings
"$py" benchmarks/accuracy_synth_val.py "$val" --methods model "${ckpts[@]}" \
  --input-sizes 128x384 --precisions fp32 --per-class --out "$runs/report.json" \
  --compare "final @128x384 fp32:baseline @128x384 fp32" \
  --compare "enc @128x384 fp32:baseline @128x384 fp32" \
  --compare "final @128x384 fp32:enc @128x384 fp32" \
  --compare "baseline @128x384 fp32:arflow @128x384 fp32"
