# Adapt a trained model to your own camera without labels (`semarflow adapt`, see
# docs/training.md "Adapting to your camera"). Fine-tunes the bundled model (model.init)
# on converted bags with the paper's unsupervised passes from the first iteration: census
# loss with forward-backward occlusion, the AR pass and semantic augmentation. Validation
# needs no ground truth: the census error of the warped second frame on pixels passing the
# forward-backward check, the passing fraction, and the flow change where the match is
# hidden (training/nogt_validation.py) on held-out bags; the last picks best.pt.
#
# `semarflow adapt BAG ... --out RUN` fills in the paths below (RUN/data/train,
# RUN/data/val, the checkpoint); to run the same recipe with `semarflow train`, point them
# at sequences written by `semarflow bag2dataset`:
#   semarflow train training/configs/adapt.yaml --out runs/adapt \
#     --set data.stages.0.dataset.root=DATA_TRAIN --set data.val.0.root=DATA_VAL
# Constant learning rate after a short warm-up, so every checkpoint along the way is a
# usable model (stop whenever the score stops improving), and the checkpoints hold the
# moving average of the weights (optim.ema_decay: a window of about 50 iterations), which
# calms the checkpoint-to-checkpoint swings of a high constant rate; lengthen with
# --set optim.iters=N. Frames at the bundled model's 256 x 832, trained on random
# 128 x 384 crops (the pixel scale it infers at, a quarter of the cost per iteration);
# validated and exported at 256 x 832.
# The release switches (docs/method.md) stay at this code's values, which trained at least
# as well here as the release's (docs/history.md, "Release switches on the synthetic and
# adapt recipes").
base: base_kitti.yaml
name: adapt
seed: 0
model: {variant: final, init: semarflow_core/weights/semarflow_synth.pt}
data:
  size: [256, 832]   # the bundled model's size: validation and the exported input_size
  crop: [128, 384]   # training crops of it
  workers: 1
  stages:
    - start: 0
      dataset: {type: sequences, root: runs/adapt/data/train, split: all}
  val:
    - {name: own_val, type: sequences_nogt, root: runs/adapt/data/val, split: all}
optim:
  iters: 300
  batch_size: 2
  ema_decay: 0.98
  lr:
    - {start: 0, type: constant, lr: 2.0e-5}
    - {start: 10, type: constant, lr: 1.0e-4}
loss:
  stage1: 0
  weights_before: {l1: 0.0, ssim: 0.0, census: 1.0}
ar: {start: 0}
sem_aug: {start: 0, cache_size: 16}
run:
  amp: auto          # bf16 on CPUs with AMX / AVX512-BF16, fp32 elsewhere (bf16 on CUDA:
                     # --set run.amp=bf16)
  threads: 0
  ckpt_every: 25
  val_every: 25
  val_max_pairs: 16
  val_at_start: true # score the starting model too: best.pt is never worse by the score
  best_metric: hidden_epe  # within 0-2.4 % of the best checkpoint by test EPE in all three
                          # benchmark runs, census_fb 7.6-12.5 % (docs/training.md)
  log_every: 5
  image_every: 50
