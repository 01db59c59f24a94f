"""Edges of tacticli.beliefs that a mutation sample found unpinned (issue 19 part 6;
``MUTATION_SAMPLE=60 bash tests/mutation.sh tacticli/beliefs/``)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import softmax

from tacticli.beliefs import PairBeliefs
from tacticli.errors import InputError


def _beliefs() -> tuple[PairBeliefs, np.ndarray]:
    rng = np.random.default_rng(7)
    X = np.vstack([rng.normal(size=(10, 2)), rng.normal(size=(10, 2)) + 1.0])
    y = ["a"] * 10 + ["b"] * 10
    return PairBeliefs().fit(X, y, "m@none"), X


def test_predict_proba_applies_the_prior_it_is_given():
    b, X = _beliefs()
    log_prior = np.log([0.9, 0.1])
    # Bayes by hand: the uniform-prior posterior reweighted by the prior, renormalised
    want = softmax(np.log(b.predict_proba(X[:5], "m@none")) + log_prior, axis=1)
    got = b.predict_proba(X[:5], "m@none", log_prior=log_prior)
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_removing_trials_of_an_unknown_pair_names_it():
    b, X = _beliefs()
    with pytest.raises(
        InputError, match=r"^pair: cannot remove trials of unknown pair\(s\) \[.*'x@none'.*\]"
    ):
        b.remove(X[:1], ["a"], "x@none")


@pytest.mark.parametrize("covariance", ["auto", "full", "diag", "pooled", "shrunk"])
def test_features_zero_in_most_trials_fit_and_give_finite_posteriors(covariance):
    # 25 of 27 features are 0 except in two trials (electrode deltas of a BioTac that barely
    # touched): cross-validation's downdates left 9e-18 of them, which set the feature's units
    # and made a covariance not positive definite (a LinAlgError traceback in replay identify)
    rng = np.random.default_rng(0)
    y = np.repeat(["box", "cup", "mug"], 5)
    X = np.zeros((15, 27))
    X[:, 0] = rng.normal(0.0, 1.0, 15) + np.repeat([0.0, 3.0, 6.0], 5)
    X[:, 1] = rng.normal(60.0, 3.0, 15)
    X[[4, 9], 2:] = rng.uniform(2.0, 11.0, (2, 25))
    b = PairBeliefs(covariance=covariance).fit(X, y, ["p@none"] * 15)
    p = b.predict_proba(X, "p@none")
    assert np.isfinite(p).all()
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=1e-12)
