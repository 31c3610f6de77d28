# Pilot variant (c): supervised for the first half (200 iterations), then the unsupervised passes only.
base: synth_v2_pilot_both.yaml
name: synth_v2_pilot_sup_then_unsup
loss:
  photometric: {start: 200}
  supervised: {stop: 200}
ar: {start: 200}
sem_aug: {start: 200}
