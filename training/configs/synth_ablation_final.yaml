# Equal-budget ablation on synthetic scenes (paper Table 3, CPU-sized): "+enc +aug" row.
# All four synth_ablation_*.yaml share synth_cpu.yaml's data, resolution, batch, seed and
# this schedule: 200 iterations from scratch, census + forward-backward occlusion and the AR
# pass from the first iteration (no L1+SSIM warm-up: at this budget it is wasted, see the
# bundled model's curve), semantic augmentation (this row only) from iteration 100.
# Run all four with benchmarks/ablation_synth.sh; evaluate with accuracy_synth_val.py.
base: synth_cpu.yaml
name: synth_ablation_final
seed: 0
model: {variant: final}
optim: {iters: 200}
loss: {stage1: 0}
ar: {start: 0}
sem_aug: {enabled: true, start: 100}
run: {threads: 1, val_every: 100, ckpt_every: 50}
