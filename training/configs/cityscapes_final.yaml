# Table 6 "Ours (+enc +aug)".
base: base_cityscapes.yaml
name: cityscapes_final
model: {variant: final}
