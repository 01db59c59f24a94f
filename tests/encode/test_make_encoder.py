"""make_encoder: the options of `tacticli encode METHOD` (and of recipe encode steps)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.encode import BioTacFeatures, PairLDA, PairPCA, PairStandardizer, make_encoder
from tacticli.errors import InputError
from tacticli.features import read_table
from tacticli.recipes import load_recipe, run_recipe


def test_options_map_to_estimator_parameters():
    pca = make_encoder("pca", components=3, baseline="none", length="120")
    assert pca.get_params() == PairPCA(n_components=3, baseline="none", length=120).get_params()
    lda = make_encoder("lda", task="texture", components=None, length="resample")
    assert lda.get_params() == PairLDA(task="texture", length="resample").get_params()
    assert isinstance(make_encoder("standard"), PairStandardizer)
    bio = make_encoder("biotac", electrodes="E7,e8", onset_threshold=5.0, avg_s=0.25)
    assert (
        bio.get_params()
        == BioTacFeatures(electrodes=(7, 8), onset_threshold=5.0, avg_s=0.25).get_params()
    )
    assert make_encoder("biotac", electrodes="all").electrodes == "all"
    assert make_encoder("biotac", electrodes="18").electrodes == (18,)


def test_bad_options_are_input_errors():
    with pytest.raises(InputError, match=r"electrodes.*E7,E8"):
        make_encoder("biotac", electrodes="left")
    with pytest.raises(InputError, match=r"method.*'pcb'"):
        make_encoder("pcb")


def test_recipe_encode_step_takes_every_biotac_option(tmp_path: Path):
    out = tmp_path / "out"
    recipe = tmp_path / "r.yaml"
    recipe.write_text(
        f"""\
name: bio
output: {out}
steps:
  - acquire:
      rig: biotac
      trials: 1
      sessions: 1
      movements: [press]
      output: b.mcap
  - encode:
      method: biotac
      input: acquire
      electrodes: E7,E8
      onset_threshold: 5
      avg_s: 0.25
      output: b.features.csv
"""
    )
    run_recipe(load_recipe(recipe), echo=lambda _m: None)
    from_recipe = read_table(out / "b.features.csv")
    for electrodes, same in (("E7,E8", True), ("18", False)):
        cli_out = tmp_path / f"cli-{electrodes}.csv"
        args = ["encode", "biotac", str(out / "b.mcap"), "-o", str(cli_out)]
        args += ["--electrodes", electrodes, "--onset-threshold", "5", "--avg-s", "0.25"]
        assert CliRunner().invoke(cli, args).exit_code == 0
        assert np.array_equal(read_table(cli_out).X, from_recipe.X) is same
