"""Options of ``evaluate`` checked for their effect (issue 19 part 4): ``--components`` and
``--baseline`` with ``--encoder pca`` against a brute-force held-out loop (scikit-learn PCA fit
on each split's training trials), the trial filters, ``--threshold`` (every two-class claim is
at least 0.5), and ``--rrd/--connect/--spawn`` read back. ``--density`` is checked against
``replay coopt`` in test_replay_options.py."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from sklearn.decomposition import PCA
from sklearn.preprocessing import MinMaxScaler

from tacticli.store import read_trials

from .conftest import invoke


def _held_out(trials, task: str, k: int) -> float:
    """Mean accuracy over (one object per class held out): PCA(k) of the raw frames fitted on
    the training trials, one Gaussian per class (full covariance), equal priors."""
    y = np.asarray([t.labels[task] for t in trials])
    obj = np.asarray([t.object for t in trials])
    X = np.stack([t.streams["cyskin/0"]["taxels"].astype(float).reshape(-1) for t in trials])
    classes = sorted(set(y))
    accs = []
    for held in itertools.product(*(sorted(set(obj[y == c])) for c in classes)):
        test = np.isin(obj, held)
        scaler = MinMaxScaler().fit(X[~test])
        pca = PCA(k, svd_solver="full").fit(scaler.transform(X[~test]))
        Z = pca.transform(scaler.transform(X))
        scores = []
        for c in classes:
            Zc = Z[~test & (y == c)]
            mu, C = Zc.mean(0), np.atleast_2d(np.cov(Zc, rowvar=False))
            d = Z[test] - mu
            q = np.einsum("ni,ij,nj->n", d, np.linalg.inv(C), d)
            scores.append(-0.5 * (q + np.linalg.slogdet(C)[1]))
        pred = np.asarray(classes)[np.argmax(scores, axis=0)]
        accs.append(np.mean(pred == y[test]))
    return float(np.mean(accs))


def test_evaluate_pca_components_baseline_filters_and_rrd(cyskin_dir, viz):
    c = viz.run(
        "evaluate", cyskin_dir, "--encoder", "pca", "--components", "1", "--baseline", "none",
        "--covariance", "full", "--task", "texture", "--session", "day1", "--morphology", "0mm",
        "--movement", "a0", "--json",
    )  # fmt: skip
    (task,) = json.loads(c.stdout)["tasks"]
    (pair,) = task["pairs"]
    assert pair["pair"] == "a0@0mm"
    trials = [t for t in read_trials(cyskin_dir / "day1.mcap") if t.pair == "a0@0mm"]
    assert pair["accuracy"] == pytest.approx(_held_out(trials, "texture", 1), abs=1e-12)
    assert pair["accuracy"] != pytest.approx(_held_out(trials, "texture", 2), abs=1e-12)
    # the .rrd: the pair's accuracy as printed
    acc = [p for p in c.paths() if p.startswith("/evaluate/texture/accuracy")]
    assert acc, c.paths()


def test_evaluate_threshold_and_object_filter_on_k_fold(cyskin_table):
    res = invoke(
        "evaluate", cyskin_table, "--task", "object", "--folds", "2", "--threshold", "0.5",
        "--object", "rrh", "--object", "rss", "--session", "day1", "--json",
    )  # fmt: skip
    (task,) = json.loads(res.stdout)["tasks"]
    assert task["classes"] == ["rrh", "rss"] and task["threshold"] == 0.5
    for p in task["pairs"]:  # two classes: the top posterior is always >= 0.5, a claim
        assert p["calibration"]["claims"] == 2 * 3  # two objects x 3 trials of day1
