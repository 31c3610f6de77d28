# Table 3 "up + no sm + enc 3" (= "+enc" of Table 1).
base: kitti_enc.yaml
name: kitti_ablation_up_nosm_enc3
