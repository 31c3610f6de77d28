# Learning-rate cool-down branch of the long run (docs/history.md, "Cool-down branch"):
# does annealing the rate to zero give what more iterations at the long run's still-high
# rate (8e-5 of its 1e-4 peak at 9,595) no longer do? Starts from the long run's moving
# average (copy its checkpoints/last.pt to the path below), the long run's data, recipe and
# signal (generator 3, supervised + unsupervised passes), a fresh optimiser warmed up over
# the first 5 % and then a linear anneal to zero. The long run itself is not touched.
base: ../../training/configs/synth_v2.yaml
name: synth_v2_cooldown
model: {variant: final, init: runs/cooldown/init_ema.pt}
data:
  stages:
    - start: 0
      dataset: {type: synthetic, num_pairs: 20000, seed_offset: 0, noise: true,
                generator: 3, cache_dir: runs/synth_cache}
optim:
  iters: 300
  lr:
    - {start: 0, type: onecycle, max_lr: 8.0e-5, pct_start: 0.05}
run: {threads: 2, ckpt_every: 50, keep_every: 0, val_every: 300, image_every: 0}
