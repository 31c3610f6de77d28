# Table 6 "Ours (baseline)": learned upsampler, no smoothness, no semantics.
base: base_cityscapes.yaml
name: cityscapes_baseline
model: {variant: baseline}
sem_aug: {enabled: false}
