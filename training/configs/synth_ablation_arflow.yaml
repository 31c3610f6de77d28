# Equal-budget synthetic ablation, "ARFlow" row (Table 3 row 1): bilinear upsampling,
# 2nd-order edge-aware smoothness (weight 75, alpha 10), no semantics.
# Schedule: synth_ablation_final.yaml.
base: synth_ablation_final.yaml
name: synth_ablation_arflow
model: {variant: arflow}
loss: {smooth_weight: 75.0, smooth_alpha: 10.0}
sem_aug: {enabled: false}
