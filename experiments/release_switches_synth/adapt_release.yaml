# semarflow adapt's recipe with the release's behaviour: training/configs/adapt.yaml with every
# training switch of training/release_switches.py at the release's value (as
# synth_v2_cooldown_release.yaml beside it); scored by benchmarks/adapt_domain_shift.py.
base: ../../training/configs/adapt.yaml
name: adapt_release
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
