# The README's main job: a simulated CySkin study, end to end, in well under a minute.
# tacticli run recipes/quickstart.yaml
name: quickstart
description: >
  Simulated CySkin rig (8 objects x 27 morphology-action pairs), per-pair PCA, Gaussian beliefs
  for the texture task, the benefit ranking, and Bayesian vs systematic co-optimisation replays.
output: out/quickstart
rrd: quickstart.rrd
steps:
  - acquire:
      rig: cyskin
      repeats: 5
      seed: 0
      output: cyskin-sim.mcap
  - encode:
      method: pca
      input: acquire
      components: 2
      output: cyskin.features.parquet
  - fit:
      input: encode
      task: texture
      output: texture.beliefs.json
  - rank:
      input: fit
  - evaluate:
      input: encode
      task: [geometry, texture, stiffness]
  - replay:
      protocol: coopt
      input: encode
      task: texture
      policy: [bayes, systematic, random]
      seeds: 10
      iterations: 54          # two sweeps of the 27 pairs
      output: coopt.json
  - view: {}
