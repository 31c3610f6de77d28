# Control branch of the generator 3 pilot (synth_v3_pilot_gen3.yaml): the same 350
# iterations from the long run's weights at 3200 on generator 2's frames of the same seeds.
base: synth_v3_pilot_gen3.yaml
name: synth_v3_pilot_gen2
data:
  stages:
    - start: 0
      dataset: {type: synthetic, num_pairs: 1000, seed_offset: 0, noise: true,
                generator: 2, cache_dir: runs/synth_cache}
