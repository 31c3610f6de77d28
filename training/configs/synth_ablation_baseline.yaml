# Equal-budget synthetic ablation, "baseline" row (Table 3 "up + no sm"): learned upsampler,
# no smoothness, no semantics. Schedule: synth_ablation_final.yaml.
base: synth_ablation_final.yaml
name: synth_ablation_baseline
model: {variant: baseline}
sem_aug: {enabled: false}
