# Pilot: does generator version 2 (docs/training.md, "Generator version 2": natural-image
# textures, thin structures, people, camera roll / bounce / pitch, sun and overcast light)
# transfer better to real frames than version 1? Same as synth_v2_pilot_both.yaml (400
# iterations from the v1 weights, supervised + unsupervised passes, 128 x 384 crops of
# 256 x 832 frames, batch 2, 1,000 training scenes, same seeds) with the training scenes
# rendered by version 2; validation stays on version-1 synth-val. Scored like the other
# pilots (experiments/pilot_v2/pilot_v2.sh, VARIANTS=gen2; docs/history.md "Choosing the v2 recipe").
base: synth_v2_pilot_both.yaml
name: synth_v2_pilot_gen2
data:
  stages:
    - start: 0
      dataset: {type: synthetic, num_pairs: 1000, seed_offset: 0, noise: true, generator: 2,
                cache_dir: runs/synth_cache}
