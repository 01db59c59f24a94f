"""A small simulated recipe (2 morphologies, 1 movement, 3 repeats: 48 trials) for fast tests."""

from __future__ import annotations

from pathlib import Path

SMALL = """\
name: small
output: {out}
steps:
  - acquire:
      rig: cyskin
      repeats: 3
      seed: 1
      morphologies: [0mm, 3mm]
      Ax: [2.5]
      Ay: [0]
      output: sim.mcap
  - encode:
      method: pca
      input: acquire
      output: sim.features.csv
  - fit:
      input: encode
      task: texture
  - rank:
      input: fit
"""


def write(tmp_path: Path, text: str, name: str = "r.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def quiet(_msg: str) -> None:
    pass
