# Table 3 "up + no sm + aug": baseline network (no semantic input) + semantic augmentation.
base: base_kitti_release.yaml
name: kitti_ablation_up_nosm_aug
model: {variant: baseline}
sem_aug: {enabled: true}
