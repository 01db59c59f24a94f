# Xu, Loeb & Fishel 2013 on the simulated BioTac rig: ten objects, press / slide / static
# contact, three days with drift. Memory from day 1 (5 trials per object and movement); on day 2
# three supervised presentations per object absorb drift (wrong answers corrected, only the
# chosen movements' trials join memory); day 3 is the validation without learning. Bayesian
# exploration (min U_m) against random, fixed order, information gain and benefit per second;
# the report also gives the day-3 validation on the uncorrected memory. With five training
# trials a plug-in Gaussian is overconfident under drift: the Student-t posterior predictive
# (density: student) is the calibrated choice.
# tacticli run recipes/xu2013-sim.yaml
name: xu2013-sim
output: out/xu2013-sim
rrd: xu2013-sim.rrd
steps:
  - acquire:
      rig: biotac
      objects: xu2013
      trials: 20
      sessions: 3
      seed: 0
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
      policy: [bayes, random, fixed, infogain, per_second]
      train_session: day1
      correct_session: day2
      test_session: day3
      correct_presentations: 3
      threshold: 0.98
      density: student
      seeds: 20
      jobs: 2
      output: identify.json
  - view: {}
