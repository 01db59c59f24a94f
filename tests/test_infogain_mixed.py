"""Information gain when `fit --covariance auto` chose a Gaussian for one pair and a Student-t
for another (the default fit does this): finite, and each pair as it is alone."""

from __future__ import annotations

import numpy as np

from tacticli.beliefs import PairBeliefs
from tacticli.explore import expected_information_gain


def _mixed_beliefs() -> PairBeliefs:
    rng = np.random.default_rng(4)
    X, y, pair = [], [], []
    for k in range(4):
        X.append(rng.normal(size=(12, 2)) + 1.5 * k)
        X.append(rng.standard_t(1.5, size=(12, 2)) + 1.5 * k)
        y += [f"c{k}"] * 24
        pair += ["g@none"] * 12 + ["t@none"] * 12
    return PairBeliefs(covariance="auto").fit(np.vstack(X), np.array(y), np.array(pair))


def test_mixed_densities_give_finite_gain_equal_to_each_pair_alone():
    b = _mixed_beliefs()
    assert b.choice_ == {"g@none": "shrunk", "t@none": "student"}  # full kind, two densities
    gain, err = expected_information_gain(
        b, rng=np.random.default_rng(1), n_samples=512, return_error=True
    )
    assert np.isfinite(gain).all() and np.isfinite(err).all()
    for i, p in enumerate(b.pairs_):
        alone, e = expected_information_gain(
            b, pairs=[p], rng=np.random.default_rng(2), n_samples=512, return_error=True
        )
        assert abs(gain[i] - alone[0]) <= 4 * np.hypot(err[i], e[0])
