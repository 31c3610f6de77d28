# Equal-budget synthetic ablation, "+enc" row: semantic encoder (layers 1-3), learned
# upsampler, no smoothness, no semantic augmentation. Schedule: synth_ablation_final.yaml.
base: synth_ablation_final.yaml
name: synth_ablation_enc
sem_aug: {enabled: false}
