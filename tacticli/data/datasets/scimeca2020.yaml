# Dataset card: the Scimeca, Maiolino & Iida 2020 CySkin recordings (read by `tacticli datasets`).
name: scimeca2020
title: CySkin touches of 8 objects under 27 morphology-action pairs (Scimeca, Maiolino & Iida 2020)
kind: recorded
sensor: cyskin
summary: >
  A 7-taxel CySkin patch on a UR5 end-effector touches 8 objects (round/edged x rough/smooth x
  hard/soft) for 2 s with 9 sinusoidal x-y-z movements under 3 swappable elastomer filters
  (0, 3, 5 mm conical protrusions). Each touch keeps 4 tactile images. The paper's own data.
source:
  repository: lucascimeca/morph_action_co-opt
  url: https://github.com/lucascimeca/morph_action_co-opt
  folder: data/
  paper: >
    L. Scimeca, P. Maiolino, F. Iida, "Efficient Bayesian Exploration for Soft
    Morphology-Action Co-Optimization", IEEE RoboSoft 2020.
  local_path: scimeca2020   # under the shared datasets folder (TACTICLI_SHARED/datasets)
license:
  status: none
  note: >
    No license file in the source repository, so no license has been granted: the files are
    public to read, but redistribution and reuse terms are unknown. tacticli never copies them;
    ask the authors before publishing derived datasets.
files:
  layout: "experiment_N/{object}_{action}_{sample}.h5 plus experiment_N/experiment_info.json"
  format: HDF5 (PyTables), one int32 dataset `data` of shape (4, 1, 1, 7) per touch
channels:
  - stream: cyskin/0
    field: taxels
    shape: [T, 7]
    dtype: int32
    unit: raw capacitance counts as stored (not baseline-subtracted)
    frames_per_trial: 4
    rate_hz: 2.0   # inferred: 4 samples over the 2 s touch (the sensor itself runs at 50 Hz)
labels:
  object: [rrh, rrs, rsh, rss, srh, srs, ssh, sss]
  geometry: [round, edged]     # first letter: r = round, s = edged (square)
  texture: [rough, smooth]     # second letter: r = rough, s = smooth
  stiffness: [hard, soft]      # third letter: h = hard, s = soft
movements:
  kind: sinusoid
  ids: [a0, a1, a2, a3, a4, a5, a6, a7, a8]
  params: >
    Ax, Ay, Az in mm and wx, wy, wz in rad/s (position = A cos(w t)). experiment_1:
    Ax, Ay in {-2.5, 0, 2.5} mm, Az = 1 mm, wx = wy = 3, wz = 1 rad/s. experiment_0:
    Ax in {-2.75, -3.5, -4.25}, Ay in {2.75, 3.5, 4.25} mm. Movement ids are per session.
  duration_s: 2.0
morphologies:
  0mm: 2 mm flat elastomer layer (0 mm protrusions)
  3mm: 2 mm elastomer layer with 3 mm conical protrusions at 2 mm pitch
  5mm: 2 mm elastomer layer with 5 mm conical protrusions at 2 mm pitch
trials:
  experiment_0: 1080   # 8 objects x 27 pairs x 5 samples
  experiment_1: 2160   # 8 objects x 27 pairs x 10 samples
pairs_per_session: 27
import: tacticli import scimeca ../shared/datasets/scimeca2020 -o scimeca/
import_examples:
  - tacticli import scimeca ../shared/datasets/scimeca2020/experiment_1 -o scimeca-exp1.mcap
  - tacticli import scimeca ../shared/datasets/scimeca2020 -o scimeca/   # one file per session
notes:
  - >
    experiment_info.json lists actions as [id, frequencies, amplitudes, morphology]: the
    authors' code moves the robot with velocity -alpha*eta*sin(eta*t) where eta is the second
    entry, alpha the third (in m). Action ids 0-26 = morphology block x movement a0-a8.
  - >
    motion_stack is popped from its end by the authors' code, so the recording order is the
    reverse of the stored list (0 mm filter first). Trials are imported in recording order;
    start_ns = recording index x 14 s (2 s touch + 12 s rest; real times were not kept).
  - The authors subtract each touch's first frame when loading; the files hold raw values.
