# Dataset card: tacticli's simulated CySkin rig (read by `tacticli datasets`).
name: sim-cyskin
title: Simulated CySkin rig after Scimeca 2020 (tacticli acquire sim cyskin)
kind: simulated
sensor: cyskin
summary: >
  Deterministic (seeded) simulation of the Scimeca 2020 rig: 7 taxels at 50 Hz, 2 s touches,
  8 objects (round/edged x rough/smooth x soft/stiff), sinusoidal movements and 0/3/5 mm
  conical filters. Generated on demand, nothing to download.
source:
  generator: tacticli.acquire (issue 3)
  command: tacticli acquire sim cyskin -o cyskin-sim.mcap --repeats 10 --seed 0
license:
  status: generated
  note: Produced by tacticli itself (MIT); no third-party data involved.
channels:
  - {stream: cyskin/0, field: taxels, shape: [T, 7], dtype: int32, unit: simulated capacitance counts, rate_hz: 50}
labels:
  object: [rrh, rrs, rsh, rss, srh, srs, ssh, sss]
  geometry: [round, edged]
  texture: [rough, smooth]
  stiffness: [hard, soft]
movements:
  kind: sinusoid
  ids: the paper's 9-movement grid by default; any grid can be given
morphologies:
  0mm: flat filter
  3mm: 3 mm conical protrusions
  5mm: 5 mm conical protrusions
trials:
  default: 2160   # 8 objects x 27 pairs x --repeats 10
import: tacticli acquire sim cyskin -o cyskin-sim.mcap --repeats 10 --seed 0
