# Table 1 / 3 "Ours (+enc +aug)" = final: learned upsampler, no smoothness, enc 3, sem. aug.
base: base_kitti_release.yaml
name: kitti_final
model: {variant: final}
