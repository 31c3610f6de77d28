# Pilot variant (b): supervised multi-scale EPE on the generator's flow only.
base: synth_v2_pilot_both.yaml
name: synth_v2_pilot_sup
loss: {photometric: {weight: 0.0}}
ar: {enabled: false}
sem_aug: {enabled: false}
