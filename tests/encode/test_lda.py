from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis

from tacticli.cli.main import cli
from tacticli.encode import PairLDA, encoder_from_dict
from tacticli.encode.base import flatten_trials, trial_frames
from tacticli.errors import InputError, NotFittedError
from tacticli.features import FeatureTable, read_table, write_table
from tests.encode.conftest import cyskin_trials


def _table(rng: np.random.Generator, n: int = 40) -> FeatureTable:
    y = np.array(["a", "b", "c", "d"] * (n // 4))
    means = {"a": [0, 0, 0], "b": [3, 0, 1], "c": [0, 3, -1], "d": [2, 2, 2]}
    X = np.array([means[v] for v in y]) + rng.normal(0, 1, (n, 3))
    return FeatureTable(
        trial_id=[f"t{i}" for i in range(n)],
        object=[f"{v}{i % 2}" for i, v in enumerate(y)],
        movement=["press"] * n,
        morphology=["none"] * n,
        X=X,
        labels={"kind": y},
    )


def test_matches_sklearn_lda_on_a_table():
    tab = _table(np.random.default_rng(0))
    enc = PairLDA(task="kind").fit(tab)
    out = enc.transform(tab)
    ref = LinearDiscriminantAnalysis(n_components=3).fit(tab.X, tab.labels["kind"]).transform(tab.X)
    np.testing.assert_allclose(out.X_for("press@none"), ref, rtol=1e-9, atol=1e-9)
    assert out.names_for("press@none") == ["ld1", "ld2", "ld3"]
    two = PairLDA(task="kind", n_components=2).fit_transform(tab)
    np.testing.assert_allclose(two.X_for("press@none"), ref[:, :2], rtol=1e-9, atol=1e-9)


def test_on_trials_uses_baseline_subtracted_frames_and_skips_unlabelled():
    rng = np.random.default_rng(1)
    trials = cyskin_trials(rng, n=16, frames=10)
    # one unlabelled trial: left out of the fit, still encoded
    from tacticli.records import Trial

    trials[0] = Trial(**{**trials[0].__dict__, "labels": {}})
    enc = PairLDA(task="texture", solver="eigen", shrinkage="auto").fit(trials)
    assert enc.maps_["a0@3mm"].n_train == 15
    tab = enc.transform(trials)
    assert tab.X_for("a0@3mm").shape == (16, 1)
    X = flatten_trials([trial_frames(t) for t in trials], 10)
    y = np.array([t.labels.get("texture", "") for t in trials])
    ref = LinearDiscriminantAnalysis(solver="eigen", shrinkage="auto", n_components=1).fit(
        X[1:], y[1:]
    )
    np.testing.assert_allclose(tab.X_for("a0@3mm"), ref.transform(X), rtol=1e-7, atol=1e-7)


def test_supervision_errors():
    tab = _table(np.random.default_rng(2))
    with pytest.raises(InputError, match="supervised"):
        PairLDA().fit(tab)
    with pytest.raises(InputError, match="at most 3"):
        PairLDA(task="kind", n_components=5).fit(tab)
    one = tab.subset(tab.labels["kind"] == "a")
    with pytest.raises(InputError, match="at least 2 classes"):
        PairLDA(task="kind").fit(one)
    with pytest.raises(InputError, match="lsqr"):
        PairLDA(task="kind", solver="lsqr").fit(tab)
    with pytest.raises(NotFittedError):
        PairLDA(task="kind").transform(tab)
    with pytest.raises(InputError, match="fit on table"):
        PairLDA(task="kind").fit(tab).transform(cyskin_trials(np.random.default_rng(0), n=4))


def test_saved_with_the_table_and_cli(tmp_path):
    tab = _table(np.random.default_rng(3))
    src = write_table(tab, tmp_path / "in.features.csv")
    out = tmp_path / "lda.features.parquet"
    runner = CliRunner()
    res = runner.invoke(cli, ["encode", "lda", str(src), "-o", str(out), "--task", "kind"])
    assert res.exit_code == 0, res.output
    got = read_table(out)
    np.testing.assert_allclose(
        got.X, PairLDA(task="kind").fit_transform(tab).X, rtol=1e-9, atol=1e-9
    )
    assert got.encoder["params"]["task"] == "kind"
    again = encoder_from_dict(got.encoder).transform(read_table(src))
    np.testing.assert_allclose(again.X, got.X, rtol=1e-12, atol=1e-12)
    res = runner.invoke(cli, ["encode", "lda", str(src), "-o", str(out)])
    assert res.exit_code == 2 and "--task" in res.output
