from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.stats import multivariate_normal
from sklearn.decomposition import PCA
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import MinMaxScaler

from tacticli.cli.main import cli
from tacticli.encode import PairPCA
from tacticli.encode.base import flatten_trials, trial_frames
from tacticli.errors import InputError
from tacticli.evaluate import best_pair_accuracy, held_out_combinations
from tacticli.features import FeatureTable, write_table
from tacticli.importers.scimeca import read_scimeca
from tacticli.records import Trial
from tacticli.store import write_session
from tests.encode.conftest import cyskin_trials


@pytest.fixture(scope="module")
def scimeca(datasets: Path) -> list[Trial]:
    return list(read_scimeca(datasets / "scimeca2020" / "experiment_1"))


def synthetic_table(rng: np.random.Generator, per_object: int = 6) -> FeatureTable:
    """2 classes x 3 objects, two pairs: 'good' separates the classes, 'poor' barely."""
    rows = []
    for cls, objs in (("soft", ("s0", "s1", "s2")), ("hard", ("h0", "h1", "h2"))):
        for o in objs:
            shift = rng.normal(0, 0.3, 2)  # object-specific offset: what held-out testing exposes
            for pair, sep in (("good", 3.0), ("poor", 0.3)):
                mu = np.array([sep if cls == "hard" else 0.0, 0.0]) + shift
                for _ in range(per_object):
                    rows.append(
                        (o, cls, pair, rng.multivariate_normal(mu, [[1.0, 0.3], [0.3, 0.5]]))
                    )
    return FeatureTable(
        trial_id=[f"t{i}" for i in range(len(rows))],
        object=[r[0] for r in rows],
        movement=[r[2] for r in rows],
        morphology=["none"] * len(rows),
        X=np.array([r[3] for r in rows]),
        labels={"stiffness": [r[1] for r in rows]},
    )


def brute_force(table: FeatureTable, task: str, pair: str) -> list[float]:
    """Independent loop: scipy Gaussians with sample covariances, uniform prior."""
    y, obj = table.y_for(task, pair), table.object[table.rows(pair)]
    X = table.X_for(pair)
    classes = sorted(set(y))
    per_class = [sorted(set(obj[y == c])) for c in classes]
    accs = []
    for held in itertools.product(*per_class):
        test = np.isin(obj, held)
        dens = [
            multivariate_normal(X[~test & (y == c)].mean(0), np.cov(X[~test & (y == c)].T))
            for c in classes
        ]
        pred = np.array(classes)[np.argmax([d.logpdf(X[test]) for d in dens], axis=0)]
        accs.append(float(np.mean(pred == y[test])))
    return accs


def test_combinations_enumerate_one_object_per_class():
    combos, total = held_out_combinations(
        {"a": ["a1", "a2", "a3", "a4"], "b": ["b1", "b2", "b3", "b4"]}
    )
    assert total == len(combos) == 16 and len(set(combos)) == 16
    assert all(c[0].startswith("a") and c[1].startswith("b") for c in combos)
    combos, total = held_out_combinations({"x": ["1", "2"], "y": ["3", "4", "5"], "z": ["6", "7"]})
    assert total == len(combos) == 12
    sub, total = held_out_combinations(
        {"a": ["a1", "a2", "a3"], "b": ["b1", "b2"]}, 4, np.random.default_rng(0)
    )
    assert total == 6 and len(sub) == len(set(sub)) == 4
    again, _ = held_out_combinations(
        {"a": ["a1", "a2", "a3"], "b": ["b1", "b2"]}, 4, np.random.default_rng(0)
    )
    assert sub == again
    with pytest.raises(InputError, match="Generator"):
        held_out_combinations({"a": ["a1", "a2"], "b": ["b1", "b2"]}, 2)


def test_matches_brute_force_gaussian_classifier():
    tab = synthetic_table(np.random.default_rng(0))
    ev = best_pair_accuracy(tab, "stiffness", covariance="full")  # the classifier brute_force is
    assert len(ev.combinations) == ev.n_combinations_total == 9
    by_pair = {s.pair: s for s in ev.scores}
    for pair in ("good@none", "poor@none"):
        ref = brute_force(tab, "stiffness", pair)
        np.testing.assert_allclose(by_pair[pair].per_combination, ref, atol=1e-12)
        assert by_pair[pair].accuracy == pytest.approx(np.mean(ref))
        assert by_pair[pair].n_test == 12 and by_pair[pair].n_train == 24
    assert ev.best.pair == "good@none" and ev.best.accuracy > 0.8
    assert ev.mean_accuracy == pytest.approx(np.mean([s.accuracy for s in ev.scores]))
    assert ev.encoding_saw_test is None  # a table without an encoder: unknown


def test_protocol_errors():
    tab = synthetic_table(np.random.default_rng(1))
    one = tab.subset(~np.isin(tab.object, ["s1", "s2"]))
    with pytest.raises(InputError, match="at least 2 objects per class"):
        best_pair_accuracy(one, "stiffness")
    with pytest.raises(InputError, match="already encoded"):
        best_pair_accuracy(tab, "stiffness", encoder=PairPCA())
    with pytest.raises(InputError, match="no task"):
        best_pair_accuracy(tab, "colour")
    with pytest.raises(InputError, match="need an encoder"):
        best_pair_accuracy(cyskin_trials(np.random.default_rng(0), n=8), "texture")


def test_real_scimeca_pca_inside_each_split(scimeca):
    """Faithful protocol on the paper's data; one pair re-checked by sklearn PCA + scipy."""
    results = {
        task: best_pair_accuracy(scimeca, task, encoder=PairPCA(), covariance="full")
        for task in ("geometry", "texture", "stiffness")
    }
    for task, ev in results.items():
        assert len(ev.scores) == 27 and len(ev.combinations) == 16, task
        assert all(s.n_test == 20 and s.n_train == 60 for s in ev.scores)
        assert ev.encoding_saw_test is False
        assert ev.best.accuracy > ev.mean_accuracy
    assert results["geometry"].best.accuracy >= 0.9
    assert results["stiffness"].best.accuracy >= 0.75
    assert results["texture"].best.accuracy >= 0.55
    # independent recomputation for one pair
    pair = "a4@3mm"
    trials = [t for t in scimeca if t.pair == pair]
    X = flatten_trials([trial_frames(t) for t in trials], 4)
    y = np.array([t.labels["stiffness"] for t in trials])
    obj = np.array([t.object for t in trials])
    hard = sorted(set(obj[y == "hard"]))
    soft = sorted(set(obj[y == "soft"]))
    accs = []
    for held in itertools.product(hard, soft):
        test = np.isin(obj, held)
        enc = make_pipeline(MinMaxScaler(), PCA(2)).fit(X[~test])
        Ztr, Zte = enc.transform(X[~test]), enc.transform(X[test])
        dens = [
            multivariate_normal(Ztr[y[~test] == c].mean(0), np.cov(Ztr[y[~test] == c].T))
            for c in ("hard", "soft")
        ]
        pred = np.array(["hard", "soft"])[np.argmax([d.logpdf(Zte) for d in dens], axis=0)]
        accs.append(np.mean(pred == y[test]))
    score = {s.pair: s for s in results["stiffness"].scores}[pair]
    np.testing.assert_allclose(score.per_combination, accs, atol=1e-12)


def test_table_encoded_on_all_trials_says_so(scimeca):
    tab = PairPCA().fit_transform(scimeca)
    ev = best_pair_accuracy(tab, "texture")
    assert ev.encoding_saw_test is True
    assert any("held-out ones included" in n for n in ev.notes)


def test_cli_evaluate_table_and_trials(tmp_path):
    tab = synthetic_table(np.random.default_rng(2))
    path = write_table(tab, tmp_path / "syn.features.csv")
    runner = CliRunner()
    res = runner.invoke(cli, ["evaluate", str(path), "--task", "stiffness"])
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert lines[1].split()[:2] == ["pair", "accuracy"]
    assert lines[3].startswith("good@none")  # best first
    assert "9 of 9 held-out combinations" in res.stdout
    res = runner.invoke(cli, ["evaluate", str(path), "--json"])
    out = json.loads(res.stdout)
    ev = best_pair_accuracy(tab, "stiffness")
    assert out["tasks"][0]["best_pair"] == "good@none"
    assert out["tasks"][0]["best_accuracy"] == pytest.approx(ev.best.accuracy)
    assert out["tasks"][0]["n_combinations"] == 9
    # trials: re-encoded inside each split
    trials = cyskin_trials(
        np.random.default_rng(3), n=16, frames=20, pairs=(("a0", "0mm"), ("a1", "3mm"))
    )
    write_session(tmp_path / "s.mcap", trials)
    res = runner.invoke(
        cli,
        ["evaluate", str(tmp_path / "s.mcap"), "--encoder", "pca", "--task", "texture", "--json"],
    )
    assert res.exit_code == 0, res.output
    got = json.loads(res.stdout)["tasks"][0]
    ref = best_pair_accuracy(trials, "texture", encoder=PairPCA())
    assert got["encoding_saw_test"] is False and got["n_combinations"] == 4
    assert [p["accuracy"] for p in got["pairs"]] == pytest.approx([s.accuracy for s in ref.scores])
    res = runner.invoke(cli, ["evaluate", str(tmp_path / "s.mcap")])
    assert res.exit_code == 2 and "--encoder" in res.output
