# CPU recipe for the bundled model: SemARFlow (final) trained on procedural street scenes
# rendered on the fly by training.synth (cached under data.stages.0.dataset.cache_dir so
# each pair is rendered once), validated on the first 16 pairs of synth-val rendered at the
# training size. The paper's pass schedule, compressed: L1 + SSIM with
# range-map occlusion first, census + fw-bw occlusion + AR pass from 40 %, semantic
# augmentation from 70 % of 900 iterations (batch 2, 128 x 384). Seconds per iteration on
# 2 CPU cores: see docs/training.md; lengthen with --set optim.iters=N (and move
# loss.stage1, ar.start, sem_aug.start with it) when more CPU time is available.
base: base_kitti.yaml
name: synth_cpu
seed: 0
model: {variant: final}
data:
  size: [128, 384]
  workers: 1
  stages:
    - start: 0
      dataset: {type: synthetic, num_pairs: 800, seed_offset: 0, noise: true,
                cache_dir: runs/synth_cache}
  val:
    - {name: synth_val, type: synthetic, num_pairs: 16, seed_offset: 1000000, noise: false,
       cache_dir: runs/synth_cache}
optim:
  iters: 900
  batch_size: 2
  lr:
    - {start: 0, type: onecycle, max_lr: 4.0e-4, pct_start: 0.05}
loss: {stage1: 360}
ar: {start: 360}
sem_aug: {start: 630, cache_size: 16}
run:
  threads: 2
  ckpt_every: 50
  val_every: 150
  log_every: 10
  image_every: 100
