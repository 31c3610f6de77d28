# Pilot of the v2 recipe at equal budget (docs/history.md, "Choosing the v2 recipe"):
# 400 iterations from the v1 weights, 128 x 384 crops of 256 x 832 frames, batch 2, bf16,
# 1,000 training scenes; this variant: supervised EPE and the unsupervised passes together.
# The other three variants change only the loss terms (synth_v2_pilot_*.yaml).
base: ../../training/configs/synth_v2.yaml
name: synth_v2_pilot_both
data:
  crop: [128, 384]
  stages:
    - start: 0
      dataset: {type: synthetic, num_pairs: 1000, seed_offset: 0, noise: true,
                cache_dir: runs/synth_cache}
optim:
  iters: 400
  batch_size: 2
  lr:
    - {start: 0, type: onecycle, max_lr: 4.0e-4, pct_start: 0.05}
run: {threads: 1, ckpt_every: 50, keep_every: 0, val_every: 100}
