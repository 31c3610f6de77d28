# Table 3 at equal budget with the bundled model's recipe, "baseline" row ("up + no sm"):
# learned upsampler, no smoothness, no semantic input or augmentation. Everything else:
# synth_recipe_ablation_final.yaml.
base: synth_recipe_ablation_final.yaml
name: synth_recipe_ablation_baseline
model: {variant: baseline, init: null}
sem_aug: {enabled: false}
