# Small-motion remedy 2 (docs/results.md, "Precision on small motions"): as remedy 1 (the
# half-resolution refiner on the long run's moving average at 9,595, only the refiner
# trained), but taught by the exact ground truth alone: no photometric, AR or semantic-
# augmentation term. Does the unsupervised signal limit sub-pixel precision?
base: synth_v2_refined.yaml
name: synth_v2_refined_sup
loss:
  photometric: {weight: 0.0}
ar: {enabled: false}
sem_aug: {enabled: false}
