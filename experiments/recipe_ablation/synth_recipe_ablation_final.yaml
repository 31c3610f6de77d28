# Table 3 at equal budget with the bundled model's recipe: does the semantic input
# help when the network is trained the way the bundled model is? This file: "+enc +aug"
# (the final network); synth_recipe_ablation_baseline.yaml: the same without semantics
# (learned upsampler, no smoothness, no semantic encoder, no semantic augmentation).
# Both start from scratch (no init: the v1 weights were trained with semantics) and share
# everything else: synth_v2.yaml's generator-3 scenes (2,000 training seeds) rendered at
# 256 x 832, cut into 128 x 384 crops (CPU-sized; synth_v2 uses 192 x 448) after the same
# rescale, photometric differences and 10 % blank label maps; the supervised multi-scale EPE
# together with the paper's unsupervised passes; 2,000 iterations of one learning-rate cycle.
# Range-map occlusion for the first 100 iterations (a random network's forward-backward test
# marks every pixel occluded), then forward-backward occlusion, the AR pass and (this row)
# the semantic augmentation. Scored on synth-val 200 and the KITTI 2012 sample at 256 x 832
# (docs/history.md, "Ablation at equal budget").
base: ../../training/configs/synth_v2.yaml
name: synth_recipe_ablation_final
seed: 0
model: {variant: final, init: null}
data:
  crop: [128, 384]
  stages:
    - start: 0
      dataset: {type: synthetic, num_pairs: 2000, seed_offset: 0, noise: true,
                generator: 3, cache_dir: runs/synth_cache}
optim:
  iters: 2000
  lr:
    - {start: 0, type: onecycle, max_lr: 2.0e-4, pct_start: 0.05}
loss:
  stage1: 100
  weights_before: {l1: 0.0, ssim: 0.0, census: 1.0}
ar: {start: 100}
sem_aug: {enabled: true, start: 100}
run: {threads: 1, ckpt_every: 50, keep_every: 0, val_every: 500, image_every: 0}
