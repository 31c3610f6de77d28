# Table 3 "enc 1": ARFlow (bilinear, smoothness) + semantic encoder merged after 1 layer groups.
base: kitti_ablation_arflow.yaml
name: kitti_ablation_enc1
model: {variant: arflow, sem_enc_layers: 1}
