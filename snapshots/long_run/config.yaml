name: synth_v2
seed: 0
model:
  variant: final
  sem_enc_layers: null
  learned_upsampler: null
  half_res_refiner: null
  init: semarflow_core/weights/semarflow_synth.pt
  train_only: []
data:
  size:
  - 256
  - 832
  hflip: true
  swap: true
  workers: 1
  stages:
  - start: 0
    dataset:
      type: synthetic
      num_pairs: 20000
      seed_offset: 0
      noise: true
      cache_dir: runs/synth_cache
      generator: 3
  val:
  - name: synth_val
    type: synthetic
    num_pairs: 16
    seed_offset: 1000000
    noise: false
    cache_dir: runs/synth_cache
  crop:
  - 192
  - 448
  scale:
  - 0.8
  - 1.25
  blank_semantics: 0.1
  photometric:
    enabled: true
    gain: 1.4
    frame_gain: 1.08
    gamma: 1.25
    colour: 0.08
    vignette: 0.35
    noise: 4.0
    blur_p: 0.25
    jpeg_p: 0.3
    gray_p: 0.15
  small_motion:
    fraction: 0.0
    static: 0.25
    shift_px: 2.0
    zoom: 0.015
    rotate_deg: 0.3
optim:
  iters: 40000
  batch_size: 2
  betas:
  - 0.9
  - 0.999
  weight_decay: 1.0e-06
  grad_clip: 10.0
  eps: 1.0e-08
  decay_biases: true
  reset_at_stage_switch: false
  ema_decay: 0.995
  lr:
  - start: 0
    type: onecycle
    max_lr: 0.0001
    pct_start: 0.02
loss:
  stage1: 0
  level_weights:
  - 1
  - 1
  - 1
  - 1
  - 0
  weights_before:
    l1: 0.15
    ssim: 0.85
    census: 0.0
  weights_after:
    l1: 0.0
    ssim: 0.0
    census: 1.0
  occlusion_before: range
  occlusion_after: fb
  smooth_weight: 0.0
  smooth_alpha: 10.0
  with_backward: true
  occlusion_levels: each
  photometric_masking: maps
  photometric:
    weight: 1.0
    start: 0
    stop: null
  supervised:
    weight: 1.0
    start: 0
    stop: null
    norm: robust
    level_weights:
    - 0.005
    - 0.01
    - 0.02
    - 0.08
    - 0.32
  distill:
    weight: 0.0
    start: 0
    stop: null
    region: occluded
ar:
  enabled: true
  start: 0
  weight: 0.02
  brightness: 0.5
  contrast: 0.0
  saturation: 0.0
  blur_prob: 0.5
  blur_sigma:
  - 0.1
  - 1.5
  noise_std: 0.02
  zoom:
  - 1.0
  - 1.4
  zoom_between:
  - 0.99
  - 1.01
  rotate: 0.01
  rotate_between: 0.01
  translate: 0.04
  translate_between: 0.005
  hflip: true
  flow_l1: sum
  affine_space: pixels
  rotate_between_draw: uniform
  mask_resample: nearest
  label_warp: nearest
  noise_draw: per_image
sem_aug:
  enabled: true
  start: 0
  weight: 0.02
  vehicles: true
  poles: true
  sky: true
  cache_size: 16
  scale_range:
  - 0.8
  - 1.5
  reverse_prob: 0.5
  loss_on_new_occ_only: false
  vehicle_width:
  - 50
  - 300
  vehicle_height:
  - 50
  - 150
  vehicle_fill: 0.6
  pole_window: 200
  pole_fraction: 0.1
  reference_size:
  - 256
  - 832
  background: plain
  vehicles_cached: all
  entry_draw: independent
  frame2_blend: threshold
  sky_only_pass: true
  box_size: count
  new_occ_mask: thresholded
run:
  device: auto
  amp: auto
  threads: 2
  ckpt_every: 100
  keep_every: 1000
  val_every: 500
  val_max_pairs: 0
  val_at_start: false
  val_resize: align_corners
  val_empty_occ: skip
  best_metric: EPE_all
  log_every: 10
  image_every: 500
  tensorboard: true
  progress: true
  deterministic: false
