# Rehearse a live identification (Xu 2013 online) from YAML, with no rig: day 1 of the simulated
# BioTac rig is the memory; on day 2 (drifted) an emulated rig on a pty answers each "perform
# movement" command with an unused recorded trial of the object presented, in the presentation
# order and with the draws of run 0 of `replay identify --seed 0`; `tacticli explore identify`'s own
# loop picks the movements, records the session and claims. Against a real rig, run the same
# loop with `tacticli explore identify PORT --beliefs out/live-rehearsal/memory.beliefs.npz`.
# tacticli run docs/recipes/live-rehearsal.yaml       (about 30 s; not in recipes/: CI runs those)
name: live-rehearsal
output: out/live-rehearsal
steps:
  - acquire: {id: day1, rig: biotac, objects: xu2013, trials: 5, sessions: 1, seed: 0}
  - acquire: {id: days, rig: biotac, objects: xu2013, trials: 5, sessions: 2, seed: 0}
  - encode: {method: biotac, input: day1}
  - fit: {input: encode, task: object, density: student, output: memory.beliefs.npz}
  - explore:
      beliefs: fit
      emulate: days
      session: day2
      per_object: 2
      seed: 0
      policy: bayes
      threshold: 0.98
      budget: 8
      output: day2-live.mcap
