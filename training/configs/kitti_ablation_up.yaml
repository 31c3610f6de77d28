# Table 3 "up": ARFlow + learned upsampler, smoothness still on.
base: kitti_ablation_arflow.yaml
name: kitti_ablation_up
model: {variant: baseline}
