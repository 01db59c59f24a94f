# Xu, Loeb & Fishel 2013 on the simulated BioTac rig: ten objects, press / slide / static
# contact, three days with drift. Train on day 1; on day 3, as in the paper, a few supervised
# presentations first absorb the day's drift (wrong answers corrected, only the chosen movements'
# trials join memory), then a validation without learning on that day's unused trials. Bayesian
# exploration (min U_m) against random, fixed-order and benefit-per-second movement choice; the
# report also gives the validation on the uncorrected memory.
# tacticli run recipes/xu2013-sim.yaml
name: xu2013-sim
output: out/xu2013-sim
rrd: xu2013-sim.rrd
steps:
  - acquire:
      rig: biotac
      objects: xu2013
      trials: 10
      sessions: 3
      seed: 0
      output: biotac-sim.mcap
  - encode:
      method: biotac
      input: acquire
      output: xu.features.parquet
  - fit:
      input: encode
      task: object
      output: xu.beliefs.json
  - rank:
      input: fit
  - replay:
      protocol: identify
      input: encode
      policy: [bayes, random, fixed, per_second]
      train_session: day1
      correct_session: day3
      test_session: day3
      threshold: 0.98
      seeds: 10
      jobs: 2
      output: identify.json
  - view: {}
