"""Calibration metrics (tacticli.beliefs.calibration) against scikit-learn, scipy and loops."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import beta
from sklearn.calibration import calibration_curve
from sklearn.metrics import brier_score_loss

from tacticli.beliefs.calibration import (
    brier_score,
    calibration_summary,
    expected_calibration_error,
    format_rate,
    reliability,
    wrong_claim_rate,
)


def _sample(seed: int, n: int = 300, K: int = 4):
    rng = np.random.default_rng(seed)
    logits = rng.normal(size=(n, K)) * rng.uniform(0.5, 6.0)
    P = np.exp(logits - logits.max(axis=1, keepdims=True))
    P /= P.sum(axis=1, keepdims=True)
    truth = np.array([rng.choice(K, p=p) for p in P])  # calibrated by construction
    return P, truth


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n_bins=st.integers(2, 15))
def test_reliability_and_ece_match_sklearn_and_a_loop(seed, n_bins):
    P, truth = _sample(seed)
    conf = P.max(axis=1)
    correct = P.argmax(axis=1) == truth
    r = reliability(conf, correct, n_bins)
    prob_true, prob_pred = calibration_curve(correct, conf, n_bins=n_bins, strategy="uniform")
    np.testing.assert_allclose(r["accuracy"], prob_true, rtol=1e-12)
    np.testing.assert_allclose(r["confidence"], prob_pred, rtol=1e-12)
    ece = 0.0
    edges = np.linspace(0, 1, n_bins + 1)
    for lo, hi in itertools.pairwise(edges):
        sel = (conf > lo) & (conf <= hi) if lo > 0 else (conf >= lo) & (conf <= hi)
        if sel.any():
            ece += sel.sum() / len(conf) * abs(correct[sel].mean() - conf[sel].mean())
    assert expected_calibration_error(conf, correct, n_bins) == pytest.approx(ece, rel=1e-12)


def test_brier_is_the_sum_of_sklearn_one_vs_rest_losses():
    P, truth = _sample(1)
    ref = sum(brier_score_loss(truth == k, P[:, k]) for k in range(P.shape[1]))
    assert brier_score(P, truth) == pytest.approx(ref, rel=1e-12)
    assert brier_score(np.eye(3), [0, 1, 2]) == 0.0
    assert brier_score(np.eye(3), [1, 2, 0]) == 2.0


def test_wrong_claim_rate_is_clopper_pearson():
    conf = np.r_[np.full(200, 0.99), np.full(50, 0.5)]
    correct = np.r_[np.arange(200) >= 7, np.zeros(50, bool)]  # 7 of 200 confident claims wrong
    w = wrong_claim_rate(conf, correct, 0.98)
    assert (w["claims"], w["wrong"], w["rate"]) == (200, 7, 7 / 200)
    assert w["ci_low"] == pytest.approx(beta.ppf(0.025, 7, 194), rel=1e-9)
    assert w["ci_high"] == pytest.approx(beta.ppf(0.975, 8, 193), rel=1e-9)
    none = wrong_claim_rate(conf[200:], correct[200:], 0.98)
    assert none["claims"] == 0 and none["rate"] is None
    s = calibration_summary(conf, correct)
    assert s["claims"] == 200 and s["accuracy"] == pytest.approx(193 / 250)
    assert format_rate(s).startswith("3.5 % [1.4, 7.1] of 200")
    assert format_rate(calibration_summary(conf[200:], correct[200:])) == "no claim >= 0.98"


def test_evaluate_reports_the_calibration_of_its_held_out_posteriors():
    from tacticli.beliefs import PairBeliefs
    from tacticli.evaluate import best_pair_accuracy
    from tests.test_evaluate import synthetic_table

    tab = synthetic_table(np.random.default_rng(0))
    ev = best_pair_accuracy(tab, "stiffness")  # defaults: auto, temperature
    y = tab.y_for("stiffness")
    for s in ev.scores:
        conf, ok, post, truth = [], [], [], []
        for combo in ev.combinations:  # brute force: one fit per held-out combination
            test = np.isin(tab.object, combo)
            b = PairBeliefs(covariance="auto", classes=list(ev.classes))
            b.fit(tab.X[~test], y[~test], tab.pair[~test])
            m = test & (tab.pair == s.pair)
            p = b.predict_proba(tab.X[m], tab.pair[m])
            post.append(p)
            conf.append(p.max(axis=1))
            ok.append(b.classes_[p.argmax(axis=1)] == y[m])
            truth.append(np.searchsorted(b.classes_, y[m]))
        ref = calibration_summary(
            np.concatenate(conf),
            np.concatenate(ok),
            posterior=np.concatenate(post),
            truth=np.concatenate(truth),
        )
        got = dict(s.calibration)
        assert got.pop("reliability") == ref.pop("reliability")
        assert got.keys() == ref.keys()
        for key, v in ref.items():
            assert got[key] == (v if v is None else pytest.approx(v, rel=1e-12)), key


def test_recipe_reports_put_calibration_beside_accuracy():
    from tacticli.evaluate import best_pair_accuracy
    from tacticli.recipes.steps import Evaluations
    from tests.test_evaluate import synthetic_table

    ev = best_pair_accuracy(synthetic_table(np.random.default_rng(0)), "stiffness")
    summary = Evaluations((ev,)).summary()
    row = summary["results"][0]
    assert row["wrong@0.98 [95% CI]"] == format_rate(ev.best.calibration)
    assert row["ece"] == round(ev.best.calibration["ece"], 4)
    rel = summary["tables"][f"reliability of {ev.best.pair} (stiffness)"]
    assert [r["trials"] for r in rel] == ev.best.calibration["reliability"]["count"]
