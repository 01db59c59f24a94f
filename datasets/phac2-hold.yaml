# Dataset card: a HOLD slice of the Penn Haptic Adjective Corpus 2 (read by `tacticli datasets`).
name: phac2-hold
title: BioTac HOLD trials of 6 objects, 10 each (a slice of the Penn Haptic Adjective Corpus 2)
kind: recorded
sensor: biotac
summary: >
  Two BioTac fingertips on a PR2 gripper hold an object for 10 s (the HOLD exploratory
  procedure of PHAC-2); 100 Hz frames with 19 electrodes, PDC, TAC, TDC and 22 PAC samples per
  frame (2.2 kHz), plus the gripper's position and effort.
source:
  repository: arahosu/cvpr_imperial2
  url: https://github.com/arahosu/cvpr_imperial2
  folder: data/
  corpus: >
    Penn Haptic Adjective Corpus 2 (PHAC-2), University of Pennsylvania GRASP Lab; see
    V. Chu et al., "Robotic learning of haptic adjectives through physical interaction",
    Robotics and Autonomous Systems 63, 2015.
  local_path: phac2-hold
license:
  status: none
  note: >
    No license file in the source repository (a re-upload of part of PHAC-2); the full corpus
    is published by the University of Pennsylvania under its own terms. Reuse terms for these
    files are unknown; tacticli never copies them.
files:
  layout: "{object}_{id}_{trial}_HOLD.mat"
  format: MAT v5 (scipy.io.loadmat)
channels:
  - {stream: biotac/F0, field: electrodes, shape: [T, 19], dtype: uint16, unit: ADC counts, rate_hz: 100}
  - {stream: biotac/F0, field: pdc, shape: [T], dtype: uint16, unit: ADC counts, rate_hz: 100}
  - {stream: biotac/F0, field: tac, shape: [T], dtype: uint16, unit: ADC counts, rate_hz: 100}
  - {stream: biotac/F0, field: tdc, shape: [T], dtype: uint16, unit: ADC counts, rate_hz: 100}
  - {stream: biotac/F0, field: pac, shape: [T, 22], dtype: uint16, unit: ADC counts, rate_hz: 100}
  - {stream: biotac/F1, field: "electrodes, pdc, tac, tdc, pac", shape: as F0, dtype: uint16, unit: ADC counts, rate_hz: 100}
  - {stream: robot/displacement, field: disp_m, shape: [T, 1], dtype: float64, unit: m (gripper JPos), rate_hz: 100}
  - {stream: robot/displacement, field: effort, shape: [T, 1], dtype: float64, unit: gripper JEff as stored, rate_hz: 100}
labels:
  object: [acrylic_211, black_foam_110, car_sponge_101, flour_sack_410, kitchen_sponge_114, steel_vase_702]
  name: [acrylic, black_foam, car_sponge, flour_sack, kitchen_sponge, steel_vase]
  object_id: ["211", "110", "101", "410", "114", "702"]
  compliance: [rigid, soft]   # ours: acrylic, steel_vase rigid; foams, sponges, flour sack soft
movements:
  kind: hold
  ids: [hold]
  duration_s: 10.0
morphologies:
  none: bare BioTac
trials:
  phac2-hold: 60   # 6 objects x 10 trials, 1000 frames each
import: tacticli import phac ../shared/datasets/phac2-hold -o phac2-hold.mcap
notes:
  - JVel (gripper velocity) is in the files but not imported (the Displacement schema has no velocity).
  - The recording order and dates are not in the files; trials are imported by file name, 1 s apart.
