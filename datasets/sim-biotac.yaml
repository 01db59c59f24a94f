# Dataset card: tacticli's simulated BioTac rig (read by `tacticli datasets`).
name: sim-biotac
title: Simulated BioTac rig after Xu, Loeb & Fishel 2013 (tacticli acquire sim biotac)
kind: simulated
sensor: biotac
summary: >
  Deterministic (seeded) simulation of a BioTac: 19 electrodes, PDC, TAC, TDC at 100 Hz with
  22 PAC samples per frame; press, slide and static-contact movements with a displacement
  channel; the ten objects of Xu 2013; sessions (days) with drifting baselines.
source:
  generator: tacticli.acquire (issue 3)
  command: tacticli acquire sim biotac -o biotac-sim.mcap --objects xu2013 --trials 5 --sessions 3 --seed 0
license:
  status: generated
  note: Produced by tacticli itself (MIT); no third-party data involved.
channels:
  - {stream: biotac/F0, field: "electrodes (T, 19), pdc, tac, tdc (T,), pac (T, 22)", dtype: uint16, unit: simulated 12-bit ADC counts, rate_hz: 100}
  - {stream: robot/displacement, field: disp_mm, dtype: float64, unit: mm, rate_hz: 100}
labels:
  object: [acrylic, brick, copper, damp_sponge, feather, foam, plush_toy, silicone, soft_foam, wood]
movements:
  kind: [press, slide, static]
  duration_s: {press: 4.6, slide: 2.45, static: 15.8}  # recorded length incl. 0.5 s approach
morphologies:
  none: bare BioTac
trials:
  default: "objects x movements x --trials x --sessions (set by the command)"
import: tacticli acquire sim biotac -o biotac-sim.mcap --objects xu2013 --trials 5 --sessions 3 --seed 0
