# Table 6 "Ours (+enc)": semantic encoder (k = 3), no semantic augmentation.
base: base_cityscapes.yaml
name: cityscapes_enc
model: {variant: final}
sem_aug: {enabled: false}
