# Table 1 "Ours (baseline)", Table 3 row "up + no sm": learned upsampler, no semantics.
base: base_kitti_release.yaml
name: kitti_baseline
model: {variant: baseline}
sem_aug: {enabled: false}
