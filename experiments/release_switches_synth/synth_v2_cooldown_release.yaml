# The synthetic recipe with the release's behaviour (docs/method.md, the "Release:"
# paragraphs): the cool-down branch of the long run (../cooldown/) with every training
# switch of training/release_switches.py at the release's value. Same starting weights,
# schedule and training pairs as the plain cool-down branch; the evaluation switches
# (run.val_*) stay as they are so both branches are scored alike.
base: ../cooldown/synth_v2_cooldown.yaml
name: synth_v2_cooldown_release
ar:
  label_warp: bilinear_onehot
  flow_l1: mean
  affine_space: normalised
  rotate_between_draw: fixed_min
  noise_std: 0.04
  noise_draw: per_batch
  mask_resample: bilinear
loss:
  occlusion_levels: finest_downsampled
  photometric_masking: images
sem_aug:
  background: jittered
  vehicles_cached: one_random
  entry_draw: distinct
  frame2_blend: soft
  sky_only_pass: false
  box_size: extent
  new_occ_mask: soft
optim:
  reset_at_stage_switch: true
  decay_biases: false
  eps: 1.0e-7
