"""A recipe's identification replay by k-fold over trials (issue 12 part 4)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tacticli.errors import RecipeError
from tacticli.recipes import load_recipe, run_recipe
from tests.recipes.helpers import write

RECIPE = """\
name: folds
output: {out}
steps:
  - acquire:
      rig: cyskin
      repeats: 5
      seed: 1
      morphologies: [3mm]
      Ax: [2.5]
      Ay: [0]
      output: sim.mcap
  - encode:
      method: pca
      input: acquire
      output: sim.features.csv
  - replay:
      protocol: identify
      input: encode
      policy: [bayes]
      seeds: 2
{extra}
"""


def test_replay_identify_by_folds_in_a_recipe(tmp_path: Path) -> None:
    out = tmp_path / "out"
    p = write(tmp_path, RECIPE.format(out=out, extra="      folds: 5\n      output: id.json"))
    run_recipe(load_recipe(p), echo=lambda _m: None)
    (res,) = json.loads((out / "id.json").read_text())
    assert res["options"]["folds"] == 5
    (row,) = res["summary"]
    assert row["seeds"] == 10 and row["presentations"] == 10 * 8  # 8 objects, 1 test trial each
    assert {"wrong_confident_lo", "ece", "brier"} <= set(row)
    # report.md/json carry the reliability bins beside the accuracy (issue 12 part 3): the bins
    # hold every test presentation and their counts weigh back to the row's accuracy
    report = json.loads((out / "report.json").read_text())
    (step,) = [s for s in report["steps"] if s["id"] == "replay"]
    bins = step["summary"]["tables"]["identify: object, reliability of bayes (trained)"]
    n = sum(b["trials"] for b in bins)
    assert n == row["presentations"]
    assert sum(b["trials"] * b["accuracy"] for b in bins) / n == pytest.approx(
        row["accuracy"], abs=1e-3
    )
    assert "reliability of bayes (trained)" in (out / "report.md").read_text()


def test_a_recipe_without_sessions_or_folds_says_which_to_give(tmp_path: Path) -> None:
    p = write(tmp_path, RECIPE.format(out=tmp_path / "o", extra=""))
    with pytest.raises(RecipeError, match="train_session and test_session, or folds"):
        run_recipe(load_recipe(p), echo=lambda _m: None)
