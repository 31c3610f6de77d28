# Table 3 "enc 4": ARFlow (bilinear, smoothness) + semantic encoder merged after 4 layer groups.
base: kitti_ablation_arflow.yaml
name: kitti_ablation_enc4
model: {variant: arflow, sem_enc_layers: 4}
