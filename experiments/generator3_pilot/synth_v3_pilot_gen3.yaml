# Pilot: do generator 3's frames (real-camera texture contrast and tone, camera_detail.py;
# docs/training.md "Generator version 3") teach a precision that transfers to real frames
# better than generator 2's? Two branches of the long run at equal budget: 350 iterations
# from its moving-average weights at iteration 3200 (runs/synth_v2/checkpoints/last.pt then,
# copied to the path below), the long run's
# recipe and learning rate (9e-5 after a 25-iteration warm-up of the fresh optimiser),
# the same 1,000 training seeds; generator 3 and generator 2 render the same streets with
# the same flow, so the two branches differ in appearance only. This file: generator 3;
# synth_v3_pilot_gen2.yaml: the control. Scored on synth-val 200 and the KITTI 2012 sample
# (docs/history.md, "Generator 3 pilot").
base: ../../training/configs/synth_v2.yaml
name: synth_v3_pilot_gen3
model: {variant: final, init: runs/pilot3/init_ema_3200.pt}
data:
  stages:
    - start: 0
      dataset: {type: synthetic, num_pairs: 1000, seed_offset: 0, noise: true,
                generator: 3, cache_dir: runs/synth_cache}
optim:
  iters: 350
  lr:
    - {start: 0, type: constant, lr: 3.0e-5}
    - {start: 25, type: constant, lr: 9.0e-5}
run: {threads: 1, ckpt_every: 50, keep_every: 0, val_every: 175, image_every: 0}
