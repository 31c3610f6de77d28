# Equal-budget ablation on synthetic scenes (paper Table 3, CPU-sized): "+enc +aug" row.
# All four synth_ablation_*.yaml share synth_cpu.yaml's data, resolution, batch, seed and
# this schedule: 200 iterations from scratch with the census loss throughout (the L1+SSIM
# warm-up taught the bundled model little, see its curve); range-map occlusion for the first
# 50 iterations (a random network's forward-backward test marks every pixel occluded),
# forward-backward occlusion and the AR pass from 50, semantic augmentation (this row only)
# from 100.
# Run all four with benchmarks/ablation_synth.sh; evaluate with accuracy_synth_val.py.
base: synth_cpu.yaml
name: synth_ablation_final
seed: 0
model: {variant: final}
optim: {iters: 200}
loss:
  stage1: 50
  weights_before: {l1: 0.0, ssim: 0.0, census: 1.0}
ar: {start: 50}
sem_aug: {enabled: true, start: 100}
run: {threads: 1, val_every: 100, ckpt_every: 50}
