# Table 4 "start from 100k": semantic augmentation from iteration 100k instead of 150k.
base: kitti_final.yaml
name: kitti_aug_start100k
sem_aug: {start: 100000}
