# Table 6 "ARFlow (our impl.)": bilinear upsampling, smoothness 75 / alpha 10, no semantics.
base: base_cityscapes.yaml
name: cityscapes_arflow
model: {variant: arflow}
loss: {smooth_weight: 75.0, smooth_alpha: 10.0}
sem_aug: {enabled: false}
