# The Scimeca, Maiolino & Iida 2020 study on the paper's own CySkin recordings (experiment_1:
# 8 objects x 27 morphology-action pairs x 10 touches).
# tacticli run recipes/scimeca2020-real.yaml            (TACTICLI_SHARED locates ../shared)
name: scimeca2020-real
output: out/scimeca2020-real
rrd: scimeca2020-real.rrd
steps:
  - import:
      format: scimeca
      input: ${shared}/datasets/scimeca2020/experiment_1
      output: scimeca-exp1.mcap
  - encode:
      method: pca
      input: import
      components: 2
      output: scimeca.features.parquet
  # Table I protocol: every held-out combination (one object per class), all 27 pairs
  - evaluate:
      input: encode
      task: [geometry, texture, stiffness]
  - fit:
      input: encode
      task: texture
      output: texture.beliefs.json
  - rank:
      input: fit
  # Fig. 7: Bayesian exploration vs systematic search, 50 seeds per policy and task
  - replay:
      protocol: coopt
      input: encode
      task: [geometry, texture, stiffness]
      policy: [bayes, systematic, random]
      seeds: 50
      iterations: 60        # > 2 sweeps of the 27 pairs: systematic has seen every pair
      jobs: 2
      output: coopt.json
  - view: {}
