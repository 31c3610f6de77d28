# `semarflow adapt` with a synthetic anchor (docs/training.md, "Adapting to your camera"):
# adapt.yaml's unsupervised passes on your bags, mixed half and half with generator scenes
# that carry exact flow, on which the supervised multi-scale EPE of the bundled model's
# pre-training keeps acting. Measured on the simulated new camera of
# benchmarks/adapt_domain_shift.py: the unsupervised passes alone sharpen flow where both
# frames see the scene but erode it in occluded regions, which they get no signal for;
# the anchor keeps that part of what the bundled model learned (docs/training.md).
#   semarflow adapt BAG ... --out RUN --config training/configs/adapt_anchored.yaml
# Your bags are the `sequences` part (adapt fills in its root); the synthetic pairs are
# rendered on the fly into $XDG_CACHE_HOME/semarflow/synth (about a second per pair, in
# the data-loader worker) unless a cache_dir is given.
base: adapt.yaml
name: adapt_anchored
data:
  stages:
    - start: 0
      dataset:
        type: concat
        fractions: [0.5, 0.5]   # your frames, synthetic anchor
        datasets:
          - {type: sequences, root: runs/adapt/data/train, split: all}
          - {type: synthetic, generator: 2, num_pairs: 5000, seed_offset: 0}
loss:
  supervised: {weight: 1.0}   # robust multi-scale EPE, PWC-Net level weights (base_kitti)
