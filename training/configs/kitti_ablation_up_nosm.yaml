# Table 3 "up + no sm" (= the baseline of Table 1).
base: kitti_baseline.yaml
name: kitti_ablation_up_nosm
