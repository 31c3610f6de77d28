# Small-motion remedy 1 (docs/results.md, "Precision on small motions"): the long run's
# moving average at 9,595 with the half-resolution refiner added (zero-initialised, so the
# start is exactly that model), only the refiner trained, the long run's data, recipe and
# signal otherwise. Compared at equal iterations with the long run continued from the same
# weights. Make the init checkpoint from the long-run snapshot first:
#   python -m training.run_snapshot restore snapshots/long_run runs/snap9595   (or any copy)
#   and save its weights as a checkpoint at the path below (experiments/small_motion/README.md).
base: ../../training/configs/synth_v2.yaml
name: synth_v2_refined
model: {variant: final_refined, init: runs/refined/init_ema9595.pt,
        train_only: [half_res_refiner]}
optim:
  iters: 3000
  lr:
    - {start: 0, type: onecycle, max_lr: 2.0e-4, pct_start: 0.03}
run: {threads: 2, ckpt_every: 50, keep_every: 200, val_every: 200, image_every: 0}
