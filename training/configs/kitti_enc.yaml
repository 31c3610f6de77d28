# Table 1 "Ours (+enc)", Table 3 row "up + no sm + enc 3": no semantic augmentation.
base: base_kitti_release.yaml
name: kitti_enc
model: {variant: final}
sem_aug: {enabled: false}
