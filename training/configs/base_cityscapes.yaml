# SemARFlow trained on Cityscapes sequences, evaluated on KITTI-2015 train (Table 6).
# Pairs of every other frame of leftImg8bit_sequence/train (83.3k), bottom 25 % cropped,
# resized to 256 x 704. "All other settings as for KITTI", with the release's switches
# (base_kitti_release.yaml); as in the release, with its single dataset the OneCycle schedule
# (max 4e-4, 5 % warm-up from max / 25) spans all 200k iterations (docs/method.md,
# "Schedule", "Release:" (d)).
base: base_kitti_release.yaml
name: cityscapes
data:
  size: [256, 704]
  stages:
    - start: 0
      dataset:
        type: cityscapes
        root: datasets/cityscapes
        split: train
        frame_step: 2
        crop_bottom: 0.25
        semantic_root: datasets/cityscapes_semantic
        label_format: labelid
  val:
    - name: kitti2015
      type: kitti_flow
      year: 2015
      root: datasets/kitti2015/training
      semantic_root: datasets/kitti2015_semantic/training
      label_format: labelid
optim:
  lr:
    - {start: 0, type: onecycle, max_lr: 4.0e-4, pct_start: 0.05}
