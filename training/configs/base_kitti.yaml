# SemARFlow on KITTI (paper / release schedule). Paths are placeholders: point them at your
# copies with --set, e.g. --set data.stages.0.dataset.root=/data/kitti_raw
# Stage A: KITTI raw, 100k iterations, lr 2e-4; stage B: KITTI-2015 multi-view extension,
# 100k iterations, OneCycleLR (max 4e-4, 5 % warm-up, linear). Census + AR pass from 50k,
# semantic augmentation from 150k. Semantic maps: parallel trees of Cityscapes labelIds.
name: kitti
seed: 0
model: {variant: final}
data:
  size: [256, 832]
  hflip: true
  swap: true
  workers: 4
  stages:
    - start: 0
      dataset:
        type: kitti_raw
        root: datasets/kitti_raw
        list_file: datasets/kitti_train_2f_sv.txt
        semantic_root: datasets/kitti_raw_semantic
        label_format: labelid
    - start: 100000
      dataset:
        type: kitti_multiview
        year: 2015
        root: datasets/kitti2015_multiview
        semantic_root: datasets/kitti2015_multiview_semantic
        splits: [training, testing]
        label_format: labelid
  val:
    - name: kitti2015
      type: kitti_flow
      year: 2015
      root: datasets/kitti2015/training
      semantic_root: datasets/kitti2015_semantic/training
      label_format: labelid
    - name: kitti2012
      type: kitti_flow
      year: 2012
      root: datasets/kitti2012/training
      semantic_root: datasets/kitti2012_semantic/training
      label_format: labelid
optim:
  iters: 200000
  batch_size: 4
  betas: [0.9, 0.999]
  weight_decay: 1.0e-6
  grad_clip: 10.0
  lr:
    - {start: 0, type: constant, lr: 2.0e-4}
    - {start: 100000, type: onecycle, max_lr: 4.0e-4, pct_start: 0.05}
loss:
  stage1: 50000
  level_weights: [1, 1, 1, 1, 0]
  weights_before: {l1: 0.15, ssim: 0.85, census: 0.0}
  weights_after: {l1: 0.0, ssim: 0.0, census: 1.0}
  occlusion_before: range
  occlusion_after: fb
  smooth_weight: 0.0
ar: {enabled: true, start: 50000, weight: 0.02}
sem_aug: {enabled: true, start: 150000, weight: 0.02, cache_size: 100}
run:
  ckpt_every: 5000
  val_every: 5000
  best_metric: EPE_all
  log_every: 50
  image_every: 1000
