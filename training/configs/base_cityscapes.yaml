# SemARFlow trained on Cityscapes sequences, evaluated on KITTI-2015 train (Table 6).
# Pairs of every other frame of leftImg8bit_sequence/train (83.3k), bottom 25 % cropped,
# resized to 256 x 704. "All other settings as for KITTI": the same 200k-iteration schedule
# (fixed lr 2e-4, OneCycle 4e-4 over the second half), on the one dataset.
base: base_kitti.yaml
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
