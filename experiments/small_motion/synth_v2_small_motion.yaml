# Small-motion remedy 2 (docs/results.md, "Precision on small motions"): the cool-down
# branch of the long run (experiments/cooldown: 300 iterations from the moving average at
# 9,595, fresh optimiser, OneCycle 8e-5, 5 % warm-up) with a quarter of the training pairs
# replaced by small-motion pairs (training/small_motion_pairs.py): frame 2 = frame 1 under
# a small known motion, a quarter of them none at all. The whole network trains; the
# cool-down branch itself is the baseline at equal budget.
base: ../cooldown/synth_v2_cooldown.yaml
name: synth_v2_small_motion
model: {variant: final, init: runs/refined/init_ema9595.pt}
data:
  small_motion: {fraction: 0.25, static: 0.25, shift_px: 2.0, zoom: 0.015, rotate_deg: 0.3}
