"""``evaluate`` by k-fold over trials (issue 12 parts 4 and 7): the task ``object``, and any task
with --folds; checked against an independent scipy loop."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.special import softmax
from scipy.stats import multivariate_normal

from tacticli.beliefs import PairBeliefs
from tacticli.cli.main import cli
from tacticli.encode import PairPCA
from tacticli.errors import InputError
from tacticli.evaluate import KFOLD_PROTOCOL, assign_kfold, kfold_accuracy
from tacticli.features import write_table
from tacticli.replay import claim_calibration
from tacticli.store import write_session
from tests.encode.conftest import cyskin_trials
from tests.test_evaluate import synthetic_table


def brute_force(table, task, pair, fold, folds):
    """Per fold: scipy Gaussians with the training folds' sample means and covariances."""
    m = table.rows(pair)
    X, y, fo = table.X_for(pair), table.y_for(task, pair), fold[m]
    classes = sorted(set(y))
    accs, post = [], np.zeros((len(y), len(classes)))
    for f in range(folds):
        tr, te = fo != f, fo == f
        dens = [multivariate_normal(X[tr & (y == c)].mean(0), np.cov(X[tr & (y == c)].T))
                for c in classes]  # fmt: skip
        ll = np.array([d.logpdf(X[te]) for d in dens]).T
        post[te] = softmax(ll, axis=1)
        accs.append(float(np.mean(np.array(classes)[ll.argmax(1)] == y[te])))
    return accs, post, np.array([classes.index(v) for v in y])


def test_object_task_matches_an_independent_loop():
    tab = synthetic_table(np.random.default_rng(1), per_object=10)
    ev = kfold_accuracy(tab, "object", folds=5, seed=2, covariance="full")
    fold = assign_kfold(tab.pair, np.asarray(tab.object, object), 5, 2, "object")
    assert ev.protocol == KFOLD_PROTOCOL and ev.folds == 5 and ev.combinations == ()
    assert len(ev.classes) == 6
    for s in ev.scores:
        ref, post, truth = brute_force(tab, "object", s.pair, fold, 5)
        np.testing.assert_allclose(s.per_combination, ref, atol=1e-12)
        assert s.n_test == 12 and s.n_train == 48  # 6 objects x 10 trials, 2 per fold
        # calibration pools each fold's posteriors of the beliefs fitted on the other folds
        # (the metrics themselves are checked by brute force in tests/test_replay_folds.py)
        m = tab.rows(s.pair)
        X, y = tab.X_for(s.pair), np.asarray(tab.object[m], object)
        mine = np.zeros_like(post)
        for f in range(5):
            b = PairBeliefs(classes=sorted(set(y))).fit(X[fold[m] != f], y[fold[m] != f], s.pair)
            mine[fold[m] == f] = b.predict_proba(X[fold[m] == f], s.pair)
        want = claim_calibration(mine, truth, 0.98)
        for key, value in want.items():
            assert s.calibration[key] == pytest.approx(value, nan_ok=True, abs=1e-12), key
        assert np.array_equal(mine.argmax(1), post.argmax(1))  # the scipy loop's claims


def test_folds_are_stratified_by_pair_and_class_and_fixed_by_the_seed():
    tab = synthetic_table(np.random.default_rng(1), per_object=7)
    y = np.asarray(tab.object, object)
    fold = assign_kfold(tab.pair, y, 3, 0, "object")
    assert np.array_equal(fold, assign_kfold(tab.pair, y, 3, 0, "object"))
    for p in tab.pairs:
        for o in tab.objects:
            r = (tab.pair == p) & (y == o)
            assert sorted(np.bincount(fold[r], minlength=3).tolist()) == [2, 2, 3]
    with pytest.raises(InputError, match="8 folds need at least 8"):
        kfold_accuracy(tab, "object", folds=8)


def test_other_tasks_by_folds_say_what_they_measure():
    tab = synthetic_table(np.random.default_rng(1), per_object=10)
    ev = kfold_accuracy(tab, "stiffness", folds=5)
    assert ev.best.pair == "good@none" and any("known objects" in n for n in ev.notes)


def test_trials_refit_the_encoder_inside_each_fold(tmp_path):
    trials = cyskin_trials(np.random.default_rng(0), n=20)
    ev = kfold_accuracy(trials, "object", folds=5, encoder=PairPCA(n_components=2))
    assert "fit inside each fold" in ev.encoding
    assert ev.best.accuracy > 0.9  # o0..o3 differ by their press depth
    write_session(tmp_path / "c.mcap", trials)
    args = ["evaluate", str(tmp_path / "c.mcap"), "--encoder", "pca", "--task", "object"]
    r = CliRunner().invoke(cli, [*args, "--json"])
    assert r.exit_code == 0, r.output
    (task,) = json.loads(r.stdout)["tasks"]
    assert task["folds"] == 5 and task["best_accuracy"] == pytest.approx(ev.best.accuracy)


def test_cli_object_task_uses_folds_with_calibration(tmp_path):
    path = tmp_path / "t.features.parquet"
    write_table(synthetic_table(np.random.default_rng(1), per_object=10), path)
    r = CliRunner().invoke(cli, ["evaluate", str(path), "--task", "object", "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["protocol"] == KFOLD_PROTOCOL
    (task,) = out["tasks"]
    assert task["folds"] == 5 and task["threshold"] == 0.98
    cal = task["pairs"][0]["calibration"]
    assert {"wrong_claim_rate", "wrong_claim_lo", "wrong_claim_hi", "ece", "brier"} <= set(cal)
    r = CliRunner().invoke(cli, ["evaluate", str(path), "--task", "object", "--folds", "3"])
    assert r.exit_code == 0 and "3-fold over trials" in r.output and "wrong >= 0.98" in r.output
    # the other tasks keep the best-pair protocol unless --folds is given
    r = CliRunner().invoke(cli, ["evaluate", str(path), "--task", "stiffness"])
    assert r.exit_code == 0 and "held-out combinations" in r.output
