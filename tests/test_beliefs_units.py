"""Units never matter: a per-feature affine change of units leaves every belief output unchanged."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tacticli.beliefs import PairBeliefs
from tacticli.explore import rank
from tacticli.features import FeatureTable
from tacticli.replay import prepare_identify, replay_identify

KINDS = [
    {"covariance": "full"},
    {"covariance": "diag"},
    {"covariance": "pooled"},
    {"covariance": "shrunk"},
    {"covariance": "full", "density": "student"},
    {"covariance": "diag", "density": "student"},
    {"covariance": "auto"},
]


def _data(seed: int, n: int = 6, d: int = 4, K: int = 3):
    """Two pairs (widths d and 2, padded with NaN), K overlapping classes, correlated features."""
    rng = np.random.default_rng(seed)
    X, y, pairs = [], [], []
    for pair, dp in (("a@none", d), ("b@none", 2)):
        A = rng.normal(size=(dp, dp)) * 0.6 + np.eye(dp)
        for k in range(K):
            block = np.full((n, d), np.nan)
            block[:, :dp] = rng.normal(size=(n, dp)) @ A.T + 1.2 * k * rng.normal(size=dp)
            X.append(block)
            y += [f"c{k}"] * n
            pairs += [pair] * n
    return np.vstack(X), np.asarray(y), np.asarray(pairs)


def _rescale(X, scale, shift):
    return X * scale + shift  # NaN padding stays NaN


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    kind=st.sampled_from(KINDS),
    log_scale=st.lists(st.floats(-6, 6), min_size=4, max_size=4),
    log_shift=st.lists(st.floats(-6, 3), min_size=4, max_size=4),
    signs=st.lists(st.sampled_from([-1.0, 1.0]), min_size=4, max_size=4),
)
def test_posteriors_rankings_and_choices_ignore_units(seed, kind, log_scale, log_shift, signs):
    X, y, pairs = _data(seed)
    scale = 10.0 ** np.asarray(log_scale)  # > 0: a reflection would mirror the Monte Carlo draws
    # shifts in the column's new units: a shift of 1e6 spreads would round away 6 of the data's
    # own 16 digits before any model saw them
    shift = np.asarray(signs) * scale * 10.0 ** np.asarray(log_shift)
    Xs = _rescale(X, scale, shift)
    a = PairBeliefs(**kind).fit(X, y, pairs)
    b = PairBeliefs(**kind).fit(Xs, y, pairs)
    assert a.choice_ == b.choice_
    for p in a.pairs_:
        np.testing.assert_allclose(b.temperature_[p], a.temperature_[p], rtol=1e-9)
        for cand, score in a.cv_scores_[p].items():
            # a "full" fold fit from 4 trials in 4-D is singular up to its ridge (condition
            # ~1e6), so its score carries rounding of ~1e-10 relative times that
            np.testing.assert_allclose(b.cv_scores_[p][cand], score, rtol=1e-6)
    # fresh trials in the same two unit systems
    Xt, _, pt = _data(seed + 1)
    pa, pb = a.predict_proba(Xt, pt), b.predict_proba(_rescale(Xt, scale, shift), pt)
    np.testing.assert_allclose(pb, pa, rtol=1e-9, atol=1e-12)
    raw_a = a.log_posterior(Xt, pt, calibrated=False)
    raw_b = b.log_posterior(_rescale(Xt, scale, shift), pt, calibrated=False)
    np.testing.assert_allclose(raw_b, raw_a, rtol=1e-9, atol=1e-9)
    # Bhattacharyya benefit B̂, Xu's predicted uncertainty U and the expected information gain
    prior = np.array([0.5, 0.3, 0.2])
    ra = rank(a, prior=prior, rng=np.random.default_rng(3), n_info_samples=8)
    rb = rank(b, prior=prior, rng=np.random.default_rng(3), n_info_samples=8)
    assert [r.pair for r in ra] == [r.pair for r in rb]
    for x, z in zip(ra, rb, strict=True):
        np.testing.assert_allclose(z.b_hat, x.b_hat, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(z.u, x.u, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(z.info_gain, x.info_gain, rtol=1e-7, atol=1e-9)


def _identify_table(X: np.ndarray) -> FeatureTable:
    """6 objects x 2 movements x 2 sessions x 4 trials; features ``X`` (96, 3)."""
    obj = np.repeat([f"o{i}" for i in range(6)], 16)
    mov = np.tile(np.repeat(["m1", "m2"], 8), 6)
    ses = np.tile(np.repeat(["1", "2"], 4), 12)
    return FeatureTable(
        trial_id=[f"t{i}" for i in range(len(obj))],
        object=obj.tolist(),
        movement=mov.tolist(),
        morphology=["none"] * len(obj),
        X=X,
        labels={},
        session=ses.tolist(),
    )


def test_identification_replays_ignore_units():
    rng = np.random.default_rng(5)
    centres = rng.normal(size=(6, 2, 3)) * 1.5
    X = np.concatenate([centres[i, j] + rng.normal(size=(8, 3)) for i in range(6) for j in (0, 1)])
    scale = np.array([1e-5, 3.0, 2e5])
    shift = scale * np.array([700.0, -1e-3, 40.0])
    out = []
    for t in (_identify_table(X), _identify_table(X * scale + shift)):
        data = prepare_identify(t, sessions=["1", "2"], covariance="auto")
        res = replay_identify(data, ["bayes"], n_seeds=2, train_session="1", test_session="2")
        out.append(res.presentation_rows())
    assert len(out[0]) > 0
    for a, b in zip(*out, strict=True):
        assert a.keys() == b.keys()
        for key, v in a.items():
            if isinstance(v, float):
                np.testing.assert_allclose(b[key], v, rtol=1e-9, err_msg=key)
            else:
                assert b[key] == v, key
