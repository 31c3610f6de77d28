# The KITTI schedule as the release trains it: base_kitti.yaml with every switch of
# docs/method.md's "Release:" paragraphs at the release's value (training/release_switches.py)
# and the release's stage-B data (the multi-view frames of KITTI-2015 *training* and
# KITTI-2012 *training*, about 6.0k + 5.8k pairs). Every paper row (Tables 1, 3, 4, 6) bases
# on this file; the synthetic and adapt recipes base on base_kitti.yaml (this code's values).
base: base_kitti.yaml
name: kitti
data:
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
        type: concat
        datasets:
          - type: kitti_multiview
            year: 2015
            root: datasets/kitti2015_multiview
            semantic_root: datasets/kitti2015_multiview_semantic
            splits: [training]
            label_format: labelid
          - type: kitti_multiview
            year: 2012
            root: datasets/kitti2012_multiview
            semantic_root: datasets/kitti2012_multiview_semantic
            splits: [training]
            label_format: labelid
optim:
  eps: 1.0e-7
  decay_biases: false
  reset_at_stage_switch: true
loss:
  occlusion_levels: finest_downsampled
  photometric_masking: images
ar:
  flow_l1: mean
  affine_space: normalised
  rotate_between_draw: fixed_min
  noise_std: 0.04
  noise_draw: per_batch
  mask_resample: bilinear
  label_warp: bilinear_onehot
sem_aug:
  background: jittered
  vehicles_cached: one_random
  entry_draw: distinct
  frame2_blend: soft
  sky_only_pass: false
  box_size: extent
  new_occ_mask: soft
run:
  val_resize: half_pixel
  val_empty_occ: zero
