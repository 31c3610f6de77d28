# Pilot variant (a): the paper's unsupervised passes only (census + fw-bw occlusion, AR,
# semantic augmentation from iteration 0), no supervised term.
base: synth_v2_pilot_both.yaml
name: synth_v2_pilot_unsup
loss: {supervised: {weight: 0.0}}
