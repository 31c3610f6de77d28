# Table 3 row 1: ARFlow (bilinear upsampling, 2nd-order smoothness 75 / alpha 10, no semantics).
base: base_kitti_release.yaml
name: kitti_ablation_arflow
model: {variant: arflow}
loss: {smooth_weight: 75.0, smooth_alpha: 10.0}
sem_aug: {enabled: false}
