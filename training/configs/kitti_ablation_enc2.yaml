# Table 3 "enc 2": ARFlow (bilinear, smoothness) + semantic encoder merged after 2 layer groups.
base: kitti_ablation_arflow.yaml
name: kitti_ablation_enc2
model: {variant: arflow, sem_enc_layers: 2}
