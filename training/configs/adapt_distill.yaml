# `semarflow adapt` that cannot drift far from the model it starts from (docs/training.md,
# "Adapting to your camera"): adapt.yaml's unsupervised passes, plus distillation from the
# frozen starting model on the pixels the first pass marks occluded (loss.distill, where
# the unsupervised terms give no signal and the plain recipe's erosion of occluded-region
# flow came from), at a third of its learning rate. Measured on the simulated new camera
# of benchmarks/adapt_domain_shift.py with the bundled v3: every checkpoint of an hour
# within -0.1 % and +2.7 % of the start in test EPE (the plain recipe took v2 to +15 %),
# and no gain either; hidden_epe kept the start as best.pt.
#   semarflow adapt BAG ... --out RUN --config training/configs/adapt_distill.yaml
base: adapt.yaml
name: adapt_distill
optim:
  lr:
    - {start: 0, type: constant, lr: 2.0e-5}
    - {start: 10, type: constant, lr: 3.0e-5}
loss:
  distill: {weight: 0.1, region: occluded}
