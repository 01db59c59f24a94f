"""Recipe steps take the options of the commands they are named after: fit's calibration,
shrinkage and reg; evaluate's k-fold protocol (the object task), density, seed and threshold."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tacticli.beliefs import fit_table, read_beliefs
from tacticli.evaluate import kfold_accuracy
from tacticli.features import read_table
from tacticli.recipes import load_recipe, run_recipe
from tests.recipes.helpers import write

RECIPE = """\
name: options
output: {out}
steps:
  - acquire:
      rig: cyskin
      repeats: 5
      seed: 2
      morphologies: [3mm]
      Ax: [2.5]
      Ay: [0]
      output: sim.mcap
  - encode:
      method: pca
      input: acquire
      output: sim.features.parquet
  - fit:
      input: encode
      task: texture
      calibration: none
      reg: 0.01
      output: t.beliefs.npz
  - evaluate:
      input: encode
      task: [object]
      folds: 4
      seed: 3
      threshold: 0.9
"""


def test_fit_and_evaluate_steps_take_the_commands_options(tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_recipe(load_recipe(write(tmp_path, RECIPE.format(out=out))), echo=lambda _m: None)
    table = read_table(out / "sim.features.parquet")
    beliefs, _meta = read_beliefs(out / "t.beliefs.npz")
    ref = fit_table(table, "texture", covariance="auto", calibration="none", reg=0.01)
    assert list(beliefs.pairs_) == list(ref.pairs_)
    for got, want in zip(beliefs.covariances_, ref.covariances_, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12)
    assert all(t == 1.0 for t in beliefs.temperature_.values())  # calibration: none
    report = json.loads((out / "report.json").read_text())
    (ev,) = [s for s in report["steps"] if s["id"] == "evaluate"]
    want = kfold_accuracy(table, "object", folds=4, seed=3, threshold=0.9, covariance="auto")
    (row,) = ev["summary"]["results"]
    assert (row["task"], row["protocol"]) == ("object", "4-fold over trials")
    assert row["best_accuracy"] == round(want.best.accuracy, 4)
    assert "wrong@0.9 [95% CI]" in row  # the step's threshold, not the default
