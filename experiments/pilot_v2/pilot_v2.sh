#!/usr/bin/env bash
# Pilot of the bundled model v2 recipe at equal budget (docs/history.md, "Choosing the v2
# recipe"): trains (or resumes) the experiments/pilot_v2/synth_v2_pilot_*.yaml variants one
# after another, then scores each final checkpoint next to the v1 bundled model and OpenCV
# DIS on the first 50 synth-val pairs and on a real KITTI flow folder, at 256 x 832.
# Usage: experiments/pilot_v2/pilot_v2.sh [RUNS=runs/pilot_v2] [SYNTH_VAL=runs/synth-val] [KITTI_DIR]
#        VARIANTS="sup both unsup sup_then_unsup" to choose and order the variants.
set -euo pipefail
runs=${1:-runs/pilot_v2}
val=${2:-runs/synth-val}
kitti=${3:-../shared/data/kitti2012_flow_sample/training}
read -r -a variants <<< "${VARIANTS:-sup both unsup sup_then_unsup}"
for d in "$val" "$kitti"; do  # checked first: the scoring comes after hours of training
  if [[ ! -d "$d" ]]; then echo "benchmark not found: $d" >&2; exit 2; fi
done
for v in "${variants[@]}"; do
  out="$runs/$v"
  if [[ -f "$out/config.yaml" ]]; then
    semarflow train --resume "$out"
  else
    semarflow train "experiments/pilot_v2/synth_v2_pilot_$v.yaml" --out "$out"
  fi
done
ckpts=(--checkpoint "v1=semarflow_core/weights/semarflow_synth.pt")
for v in "${variants[@]}"; do ckpts+=(--checkpoint "$v=$runs/$v/checkpoints/last.pt"); done
semarflow eval-synth "$val" --limit 50 --methods dis_medium,model \
  "${ckpts[@]}" --input-sizes 256x832 --precisions bf16 --out "$runs/synth_val50.json" --force
semarflow eval-synth "$kitti" --kitti --methods zero,dis_medium,model \
  "${ckpts[@]}" --input-sizes 256x832 --precisions bf16 --out "$runs/kitti.json" --force
