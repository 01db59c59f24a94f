"""covariance="auto" and the calibration temperature (tacticli.beliefs.selection)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.special import log_softmax

from tacticli.beliefs import PairBeliefs, read_beliefs, write_beliefs
from tacticli.beliefs.selection import fit_temperature, fold_ids
from tacticli.errors import FormatError


def _many_features(rng, K=60, n=5, d=47, sep=0.9):
    """K classes, n trials each, d features with raw units spanning 0.1..1e5 and correlations."""
    units = 10.0 ** rng.uniform(-1, 5, d)
    A = np.eye(d) + 0.3 * rng.normal(size=(d, d)) / np.sqrt(d)
    centres = sep * rng.normal(size=(K, d))

    def draw(m):
        Z = centres[:, None, :] + rng.normal(size=(K, m, d)) @ A.T
        return (Z * units).reshape(K * m, d), np.repeat([f"o{k:02d}" for k in range(K)], m)

    return draw(n), draw(n)


def test_auto_on_47_features_5_trials_60_classes_is_sound():
    rng = np.random.default_rng(0)
    (X, y), (Xt, yt) = _many_features(rng)
    auto = PairBeliefs(covariance="auto").fit(X, y, "m@none")
    assert auto.choice_["m@none"] in ("pooled", "shrunk", "diag")  # full cannot be, from 5 trials
    scores = auto.cv_scores_["m@none"]
    assert set(scores) == {"full", "diag", "pooled", "shrunk", "student"}
    assert scores[auto.choice_["m@none"]] == max(scores.values())
    acc = {}
    for cov in ("full", "diag", "pooled", "shrunk"):
        b = PairBeliefs(covariance=cov, calibration="none").fit(X, y, "m@none")
        acc[cov] = np.mean(b.predict(Xt, "m@none") == yt)
    acc_auto = np.mean(auto.predict(Xt, "m@none") == yt)
    assert acc_auto >= max(acc.values()) - 0.05 and acc_auto > 0.8
    assert acc["full"] < acc_auto
    # calibrated: claims at >= 0.98 are rarely wrong on fresh trials; uncalibrated ones often are
    p = auto.predict_proba(Xt, "m@none")
    claim = p.max(axis=1) >= 0.98
    wrong = auto.classes_[p.argmax(axis=1)] != yt
    assert claim.sum() > 0.3 * len(yt)
    assert wrong[claim].mean() <= 0.05
    raw = PairBeliefs(covariance=auto.choice_["m@none"], calibration="none").fit(X, y, "m@none")
    pr = raw.predict_proba(Xt, "m@none")
    claim_raw = pr.max(axis=1) >= 0.98
    assert wrong[claim_raw].mean() > wrong[claim].mean()


def test_cross_validated_scores_are_brute_force_refits_without_each_fold():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(36, 3)) + np.repeat(np.eye(3) * 2.0, 12, axis=0)
    y = np.repeat(["a", "b", "c"], 12)
    b = PairBeliefs(covariance="auto", cv_folds=4, calibration="none").fit(X, y, "p@none")
    folds = fold_ids(np.zeros(36, int), np.repeat([0, 1, 2], 12), 4, X)
    assert np.bincount(folds).tolist() == [9, 9, 9, 9]
    for cand in ("full", "diag", "pooled", "shrunk"):
        lp = np.empty(36)
        for f in range(4):
            te = folds == f
            ref = PairBeliefs(covariance=cand, calibration="none", classes=["a", "b", "c"])
            ref.fit(X[~te], y[~te], "p@none")  # only the other folds' trials
            post = ref.log_posterior(X[te], "p@none")
            lp[te] = post[np.arange(te.sum()), np.searchsorted(ref.classes_, y[te])]
        assert b.cv_scores_["p@none"][cand] == pytest.approx(lp.mean(), rel=1e-9)


def test_temperature_maximises_the_held_out_log_probability():
    rng = np.random.default_rng(2)
    L = rng.normal(size=(50, 4)) * 8.0  # overconfident log-likelihoods
    k = rng.integers(0, 4, 50)
    w = rng.uniform(0.5, 2.0, 50)
    beta, score = fit_temperature(L, np.zeros(50, int), k, w, 1, True)

    def nll(b):
        return -(w * log_softmax(b * L, axis=1)[np.arange(50), k]).sum()

    ref = minimize_scalar(nll, bounds=(1e-3, 1.0), method="bounded", options={"xatol": 1e-10})
    assert beta[0] == pytest.approx(ref.x, rel=1e-6)
    assert score[0] == pytest.approx(-ref.fun / w.sum(), rel=1e-9)
    # a well-separated, correct model keeps T = 1 (calibration never sharpens)
    good = np.where(np.arange(4) == k[:, None], 0.0, -3.0)
    assert fit_temperature(good, np.zeros(50, int), k, w, 1, True)[0][0] == 1.0


def test_choice_is_fixed_by_the_training_trials_only():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(30, 2)) + np.repeat([[0, 0], [3, 0], [0, 3]], 10, axis=0)
    y = np.repeat(["a", "b", "c"], 10)
    a = PairBeliefs(covariance="auto").fit(X, y, "p@none")
    learned = (a.choice_, a.temperature_, a.cv_scores_)
    # trials added later (say, a test session's corrections) do not re-open the choice
    a.partial_fit(rng.normal(size=(30, 2)) * 50, y, "p@none")
    assert (a.choice_, a.temperature_, a.cv_scores_) == learned
    # a pair that arrives in a later call is chosen from its own trials in that call
    a.partial_fit(X, y, "q@none")
    b = PairBeliefs(covariance="auto").fit(X, y, "q@none")
    assert a.choice_["q@none"] == b.choice_["q@none"]
    assert a.temperature_["q@none"] == pytest.approx(b.temperature_["q@none"], rel=1e-12)
    # the same trials in another order: the same folds, choice and temperature
    perm = rng.permutation(len(y))
    c = PairBeliefs(covariance="auto").fit(X[perm], y[perm], "q@none")
    assert c.choice_ == b.choice_
    assert c.temperature_["q@none"] == pytest.approx(b.temperature_["q@none"], rel=1e-9)


@pytest.mark.parametrize("ext", ["json", "npz"])
def test_choice_and_temperature_round_trip(tmp_path, ext):
    rng = np.random.default_rng(4)
    X = rng.normal(size=(40, 3)) * [1e-3, 1.0, 1e4] + np.repeat(np.eye(3)[:2] * 2, 20, axis=0)
    y = np.repeat(["a", "b"], 20)
    b = PairBeliefs(covariance="auto").fit(X, y, np.tile(["p@none", "q@none"], 20))
    write_beliefs(tmp_path / f"b.{ext}", b, task="t")
    r, _ = read_beliefs(tmp_path / f"b.{ext}")
    assert r.choice_ == b.choice_ and r.temperature_ == b.temperature_
    assert r.cv_scores_ == b.cv_scores_
    pairs = np.tile(["p@none", "q@none"], 20)
    np.testing.assert_array_equal(r.log_posterior(X, pairs), b.log_posterior(X, pairs))


def test_version_1_files_are_read(tmp_path):
    rng = np.random.default_rng(5)
    X = rng.normal(size=(20, 2)) + np.repeat([[0, 0], [2, 2]], 10, axis=0)
    y = np.repeat(["a", "b"], 10)
    for cov, readable in (("full", True), ("pooled", True), ("shrunk", False)):
        b = PairBeliefs(covariance=cov, calibration="none").fit(X, y, "p@none")
        doc = {"format": "tacticli.beliefs", "meta": {}, "beliefs": b.to_dict()}
        old = doc["beliefs"]
        old["version"] = 1
        for key in ("calibration", "cv_folds"):
            del old["params"][key]
        for e in old["pairs"]:
            for key in ("Q3", "Q4", "choice", "temperature", "cv_scores"):
                del e[key]
            e["T3"], e["T4"] = [[0.0, 0.0]] * 2, [0.0, 0.0]
        path = tmp_path / f"{cov}.json"
        path.write_text(json.dumps(doc))
        if readable:
            r, _ = read_beliefs(path)
            assert r.choice_ == {"p@none": cov} and r.temperature_ == {"p@none": 1.0}
            np.testing.assert_allclose(r.log_likelihood(X, "p@none"), b.log_likelihood(X, "p@none"))
        else:
            with pytest.raises(FormatError, match="version 1 with Ledoit-Wolf"):
                read_beliefs(path)
