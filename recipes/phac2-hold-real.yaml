# BioTac features on the real PHAC-2 slice (6 objects x 10 HOLD trials, two fingers): compliance
# and thermal features, their separation of rigid from soft objects, and per-object beliefs.
# tacticli run recipes/phac2-hold-real.yaml
name: phac2-hold-real
output: out/phac2-hold-real
rrd: phac2-hold-real.rrd
steps:
  - import:
      format: phac
      input: ${shared}/datasets/phac2-hold
      output: phac2-hold.mcap
  - encode:
      method: biotac
      input: import
      features: compliance,thermal
      output: phac.features.parquet
  # leave-objects-out: train on all but one object per class, test on the held-out ones
  - evaluate:
      input: encode
      task: [compliance]
  - fit:
      input: encode
      task: object
      output: phac.beliefs.json
  - rank:
      input: fit
  - view: {}
