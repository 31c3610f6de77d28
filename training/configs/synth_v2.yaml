# Bundled model v2: one long run on procedural street scenes rendered at the paper's
# 256 x 832 and cut into random 192 x 448 crops (batch 2) after a 0.8-1.25x rescale (the network
# trains at the pixel scale it infers at), with camera-like photometric differences between
# the frames, 10 % of pairs without label maps, and two training signals at once: the
# paper's unsupervised passes (census + forward-backward occlusion, AR pass, semantic
# augmentation) and a supervised multi-scale EPE on the generator's exact flow
# (pre-training on synthetic data; recipe chosen by the pilot in docs/history.md).
# Starts from the v1 bundled weights (unsupervised, 2,350 iterations at 128 x 384), with a
# peak learning rate of 1e-4: at 4e-4 (v1's) the forward-backward visible fraction fell
# from 0.35 to 0.05 within 400 iterations, starving the unsupervised terms (pilot and a
# first start of this run, docs/history.md).
# The long run (snapshots/long_run/) rendered generator-1 scenes until iteration 800 and
# generator-2 scenes since (`--set data.stages.0.dataset.generator=2` at that resume), and
# averages its weights (optim.ema_decay, what it validates and exports) since 1,200: the
# values below are what a new run uses from the start.
# Resume with `semarflow train --resume RUN`; the schedule spans all 40,000 iterations, so
# resuming never restarts the learning rate. Commands: docs/training.md.
# The release switches (docs/method.md) stay at this code's values, which trained at least
# as well here as the release's (docs/history.md, "Release switches on the synthetic and
# adapt recipes").
base: base_kitti.yaml
name: synth_v2
seed: 0
model: {variant: final, init: semarflow_core/weights/semarflow_synth.pt}
data:
  size: [256, 832]
  crop: [192, 448]
  scale: [0.8, 1.25]
  blank_semantics: 0.1
  photometric: {enabled: true}
  workers: 1
  stages:
    - start: 0
      dataset: {type: synthetic, num_pairs: 20000, seed_offset: 0, noise: true,
                generator: 2, cache_dir: runs/synth_cache}
  val:
    - {name: synth_val, type: synthetic, num_pairs: 16, seed_offset: 1000000, noise: false,
       cache_dir: runs/synth_cache}
optim:
  iters: 40000
  batch_size: 2
  ema_decay: 0.995   # export the average of the last ~200 iterations' weights
  lr:
    - {start: 0, type: onecycle, max_lr: 1.0e-4, pct_start: 0.02}
loss:
  stage1: 0
  supervised: {weight: 1.0}
ar: {start: 0}
sem_aug: {start: 0, cache_size: 16}
run:
  threads: 2
  amp: auto
  ckpt_every: 100
  keep_every: 1000
  val_every: 500
  log_every: 10
  image_every: 500
