# Table 3 last row "up + no sm + enc 3 + aug" (= final).
base: kitti_final.yaml
name: kitti_ablation_up_nosm_enc3_aug
