# Table 3 "enc 3": ARFlow (bilinear, smoothness) + semantic encoder merged after 3 layer groups.
base: kitti_ablation_arflow.yaml
name: kitti_ablation_enc3
model: {variant: arflow, sem_enc_layers: 3}
