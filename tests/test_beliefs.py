"""Beliefs per pair (tacticli.beliefs), checked against numpy, scipy and scikit-learn."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from sklearn.covariance import LedoitWolf, ledoit_wolf_shrinkage

from tacticli.beliefs import PairBeliefs, session_weights
from tacticli.errors import InputError, NotFittedError

FAST = settings(max_examples=30, deadline=None)
CLASSES = np.array(["hard", "soft", "spongy"])


def _table(seed: int = 0, n: int = 12, dims=(("a1@0mm", 2), ("a2@3mm", 2), ("t@none", 4))):
    """A padded features table: pairs of different dimension, NaN outside their columns."""
    rng = np.random.default_rng(seed)
    D = max(d for _, d in dims)
    X, y, pairs = [], [], []
    for pair, d in dims:
        for k, cls in enumerate(CLASSES):
            A = rng.normal(size=(d, d)) * 0.5 + np.eye(d)
            block = np.full((n, D), np.nan)
            block[:, :d] = rng.normal(size=(n, d)) @ A.T + 3.0 * k + 10.0
            X.append(block)
            y += [cls] * n
            pairs += [pair] * n
    return np.vstack(X), np.asarray(y), np.asarray(pairs)


def _rows(X, y, pairs, pair, cls):
    sel = (pairs == pair) & (y == cls)
    Z = X[sel]
    return Z[:, ~np.all(np.isnan(Z), axis=0)]


# ---------------------------------------------------------------- estimates
def test_full_diag_pooled_match_numpy():
    X, y, pairs = _table()
    for cov in ("full", "diag", "pooled"):
        b = PairBeliefs(covariance=cov, reg=0.0).fit(X, y, pairs)
        for pair in ("a1@0mm", "t@none"):
            blocks = [_rows(X, y, pairs, pair, c) for c in CLASSES]
            np.testing.assert_allclose(b.mean(pair), [z.mean(axis=0) for z in blocks], rtol=1e-12)
            sample = [np.cov(z.T) for z in blocks]
            if cov == "full":
                ref = sample
            elif cov == "diag":
                ref = [np.diag(np.diag(s)) for s in sample]
            else:
                scatter = sum((len(z) - 1) * s for z, s in zip(blocks, sample, strict=True))
                ref = [scatter / (sum(len(z) for z in blocks) - len(blocks))] * 3
            np.testing.assert_allclose(b.covariance_of(pair), ref, rtol=1e-10)
    assert list(b.n_features_) == [2, 2, 4]
    assert b.columns("t@none").tolist() == [0, 1, 2, 3]
    np.testing.assert_array_equal(b.counts_, 12)


def _pooled_variances(X, y, pairs, pair):
    """(d,) the pooled within-class variance of each feature of ``pair``: its units."""
    blocks = [_rows(X, y, pairs, pair, c) for c in CLASSES]
    scatter = sum(((z - z.mean(axis=0)) ** 2).sum(axis=0) for z in blocks)
    return scatter / (sum(len(z) for z in blocks) - len(blocks))


def test_shrunk_matches_sklearn_ledoit_wolf_in_the_pairs_units():
    X, y, pairs = _table(n=7)
    X[:, 1] *= 1e4  # units must not matter: sklearn on the standardised features is the reference
    b = PairBeliefs(covariance="shrunk", reg=0.0).fit(X, y, pairs)
    for pair in ("a1@0mm", "t@none"):
        sd = np.sqrt(_pooled_variances(X, y, pairs, pair))
        for k, cls in enumerate(CLASSES):
            Z = _rows(X, y, pairs, pair, cls)
            n = len(Z)
            lw = LedoitWolf().fit(Z / sd)
            assert lw.shrinkage_ == pytest.approx(ledoit_wolf_shrinkage(Z / sd))
            # sklearn shrinks the MLE covariance; the beliefs shrink the ddof=1 one
            np.testing.assert_allclose(
                b.covariance_of(pair)[k], sd[:, None] * lw.covariance_ * sd * n / (n - 1), rtol=1e-9
            )
    fixed = PairBeliefs(covariance="shrunk", shrinkage=0.3, reg=0.0).fit(X, y, pairs)
    S = np.cov(_rows(X, y, pairs, "t@none", "soft").T)
    v = _pooled_variances(X, y, pairs, "t@none")
    np.testing.assert_allclose(
        fixed.covariance_of("t@none")[1],
        0.7 * S + 0.3 * np.mean(np.diag(S) / v) * np.diag(v),
        rtol=1e-10,
    )


def test_weighted_statistics_match_numpy_aweights():
    X, y, pairs = _table(seed=4)
    w = np.random.default_rng(1).uniform(0.1, 2.0, len(y))
    b = PairBeliefs(reg=0.0).fit(X, y, pairs, sample_weight=w)
    sel = (pairs == "t@none") & (y == "soft")
    Z = X[sel][:, :4]
    np.testing.assert_allclose(
        b.mean("t@none")[1], np.average(Z, axis=0, weights=w[sel]), rtol=1e-12
    )
    np.testing.assert_allclose(
        b.covariance_of("t@none")[1], np.cov(Z.T, aweights=w[sel]), rtol=1e-10
    )
    # reliability weights: scaling every weight changes nothing
    b2 = PairBeliefs(reg=0.0).fit(X, y, pairs, sample_weight=5 * w)
    np.testing.assert_allclose(b2.covariance_of("t@none"), b.covariance_of("t@none"), rtol=1e-10)


def test_log_likelihood_matches_scipy():
    X, y, pairs = _table(seed=2)
    for cov in ("full", "diag", "pooled", "shrunk"):
        b = PairBeliefs(covariance=cov).fit(X, y, pairs)
        ll = b.log_likelihood(X, pairs)  # mixed pairs and padded rows in one call
        for i in range(0, len(y), 17):
            p = pairs[i]
            x = X[i, b.columns(p)]
            ref = [
                stats.multivariate_normal(b.mean(p)[k], b.covariance_of(p)[k]).logpdf(x)
                for k in range(3)
            ]
            np.testing.assert_allclose(ll[i], ref, rtol=1e-10)
        # already-selected (N, d_p) features give the same
        sel = pairs == "a2@3mm"
        np.testing.assert_allclose(b.log_likelihood(X[sel][:, :2], "a2@3mm"), ll[sel], rtol=1e-12)


def _niw_predictive(Z, mu0, kappa0, nu0, psi0):
    """Murphy (2007) NIW posterior predictive, written out from the data."""
    n, d = Z.shape
    xbar = Z.mean(axis=0)
    S = (Z - xbar).T @ (Z - xbar)
    kn, nun = kappa0 + n, nu0 + n
    mun = (kappa0 * mu0 + n * xbar) / kn
    psin = psi0 + S + kappa0 * n / kn * np.outer(xbar - mu0, xbar - mu0)
    dof = nun - d + 1
    return mun, psin * (kn + 1) / (kn * dof), dof


def test_student_density_is_niw_posterior_predictive():
    X, y, pairs = _table(seed=3, n=6)
    b = PairBeliefs(density="student", reg=0.0, prior_kappa=0.5).fit(X, y, pairs)
    pair, d = "t@none", 4
    blocks = [_rows(X, y, pairs, pair, c) for c in CLASSES]
    allz = np.vstack(blocks)
    pooled = sum((len(z) - 1) * np.cov(z.T) for z in blocks) / (len(allz) - 3)
    nu0 = d + 2
    x = X[(pairs == pair)][:5, :4]
    ll = b.log_likelihood(x, pair)
    for k, Z in enumerate(blocks):
        mun, shape, dof = _niw_predictive(Z, allz.mean(axis=0), 0.5, nu0, (nu0 - d - 1) * pooled)
        np.testing.assert_allclose(b.mean(pair)[k], mun, rtol=1e-10)
        np.testing.assert_allclose(b.covariance_of(pair)[k], shape * dof / (dof - 2), rtol=1e-9)
        np.testing.assert_allclose(
            ll[:, k], stats.multivariate_t(mun, shape, df=dof).logpdf(x), rtol=1e-9
        )
    with pytest.raises(InputError):
        PairBeliefs(density="student", covariance="pooled").fit(X, y, pairs)


# ---------------------------------------------------------------- incremental = batch
def _assert_same(a: PairBeliefs, b: PairBeliefs, X, pairs, tol=1e-9):
    assert list(a.pairs_) == list(b.pairs_) or set(a.pairs_) == set(b.pairs_)
    for p in a.pairs_:
        np.testing.assert_allclose(a.mean(p), b.mean(p), rtol=tol, atol=tol)
        np.testing.assert_allclose(a.covariance_of(p), b.covariance_of(p), rtol=tol, atol=tol)
        np.testing.assert_array_equal(a.counts(p), b.counts(p))
    np.testing.assert_allclose(
        a.log_likelihood(X, pairs), b.log_likelihood(X, pairs), rtol=tol, atol=tol
    )


@FAST
@given(
    seed=st.integers(0, 2**32 - 1),
    cov=st.sampled_from(["full", "diag", "pooled", "shrunk"]),
    density=st.sampled_from(["gaussian", "student"]),
    cuts=st.lists(st.floats(0.05, 0.95), min_size=1, max_size=4),
    weighted=st.booleans(),
)
def test_incremental_equals_batch(seed, cov, density, cuts, weighted):
    if density == "student" and cov in ("pooled", "shrunk"):
        cov = "full"
    X, y, pairs = _table(seed=seed % 1000, n=5)
    order = np.random.default_rng(seed).permutation(len(y))
    X, y, pairs = X[order], y[order], pairs[order]
    w = np.random.default_rng(seed + 1).uniform(0.2, 3.0, len(y)) if weighted else np.ones(len(y))
    params = {"covariance": cov, "density": density, "classes": CLASSES}
    batch = PairBeliefs(**params).fit(X, y, pairs, sample_weight=w)
    idx = sorted({int(c * len(y)) for c in cuts})
    inc = PairBeliefs(**params)
    start = 0
    for stop in [*idx, len(y) - 1]:
        inc.partial_fit(
            X[start:stop], y[start:stop], pairs[start:stop], sample_weight=w[start:stop]
        )
        start = stop
    inc.update(X[-1], y[-1], pairs[-1], weight=w[-1])
    _assert_same(batch, inc, X, pairs)


def test_remove_and_decay_are_exact_updates():
    X, y, pairs = _table(seed=5)
    keep = np.arange(len(y)) % 3 != 0
    full = PairBeliefs(classes=CLASSES).fit(X, y, pairs)
    full.remove(X[~keep], y[~keep], pairs[~keep])
    _assert_same(full, PairBeliefs(classes=CLASSES).fit(X[keep], y[keep], pairs[keep]), X, pairs)
    # decay old data by 0.25, then add new data == one weighted fit
    old = np.arange(len(y)) < len(y) // 2
    a = (
        PairBeliefs()
        .fit(X[old], y[old], pairs[old])
        .decay(0.25)
        .partial_fit(X[~old], y[~old], pairs[~old])
    )
    b = PairBeliefs().fit(X, y, pairs, sample_weight=np.where(old, 0.25, 1.0))
    _assert_same(a, b, X, pairs)
    with pytest.raises(InputError):
        PairBeliefs().fit(X[:3], y[:3], pairs[:3]).remove(X[3:9], y[3:9], pairs[3:9])


# ---------------------------------------------------------------- small and missing classes
def test_empty_and_single_sample_classes():
    rng = np.random.default_rng(7)
    X = np.vstack([rng.normal(size=(6, 2)), rng.normal(size=(1, 2)) + 5])
    y = np.array(["hard"] * 6 + ["soft"])
    b = PairBeliefs(classes=CLASSES).fit(X, y, "p@none")
    np.testing.assert_array_equal(b.counts("p@none"), [6, 1, 0])
    covs = b.covariance_of("p@none")
    assert np.all(np.linalg.eigvalsh(covs) > 0)
    # one sample: the pooled covariance (here that of the only class with spread)
    np.testing.assert_allclose(covs[1], covs[0], rtol=1e-12)
    np.testing.assert_allclose(b.mean("p@none")[1], X[6])
    # no sample: the pair's grand mean and total covariance, a broad belief
    np.testing.assert_allclose(b.mean("p@none")[2], X.mean(axis=0), rtol=1e-12)
    # the ridge: 1e-6 of each feature's pooled within-class variance (the one class with spread)
    ridge = 1e-6 * np.diag(np.var(X[:6], axis=0, ddof=1))
    np.testing.assert_allclose(covs[2], np.cov(X.T) + ridge, rtol=1e-12)
    assert np.all(np.isfinite(b.log_likelihood(X, "p@none")))
    # two samples in 2-D: singular sample covariance, the ridge keeps it positive definite
    two = PairBeliefs(covariance="full").fit(X[:2].repeat(1, 0), ["hard", "hard"], "q@none")
    assert np.all(np.linalg.eigvalsh(two.covariance_of("q@none")) > 0)
    # one trial in the whole pair: identity
    one = PairBeliefs().fit(X[:1], ["hard"], "r@none")
    np.testing.assert_allclose(one.covariance_of("r@none")[0], (1 + 1e-6) * np.eye(2))


# ---------------------------------------------------------------- inference
def test_posterior_predict_and_prior():
    X, y, pairs = _table(seed=8)
    b = PairBeliefs(covariance="shrunk").fit(X, y, pairs)
    lp = b.log_posterior(X, pairs)
    np.testing.assert_allclose(np.exp(lp).sum(axis=1), 1.0, rtol=1e-12)
    raw = b.log_likelihood(X, pairs)
    np.testing.assert_allclose(
        b.log_posterior(X, pairs, calibrated=False),
        raw - np.log(np.exp(raw).sum(axis=1, keepdims=True)),
        rtol=1e-9,
        atol=1e-9,
    )
    # calibrated: each pair's log-likelihoods divided by its temperature
    temp = np.asarray([b.temperature_[p] for p in pairs])
    assert np.all(temp >= 1.0)
    ll = b.log_likelihood(X, pairs, calibrated=True)
    np.testing.assert_allclose(ll, raw / temp[:, None], rtol=1e-12)
    np.testing.assert_allclose(
        lp, ll - np.log(np.exp(ll).sum(axis=1, keepdims=True)), rtol=1e-9, atol=1e-9
    )
    assert np.mean(b.predict(X, pairs) == y) > 0.9
    prior = np.log([0.98, 0.01, 0.01])
    shifted = b.log_posterior(X, pairs, prior)
    ref = ll + prior
    np.testing.assert_allclose(
        shifted, ref - np.log(np.exp(ref).sum(axis=1, keepdims=True)), atol=1e-9
    )
    np.testing.assert_allclose(b.predict_proba(X[:4], pairs[:4]), np.exp(lp[:4]))
    # sequential evidence: chaining posteriors equals summing log-likelihoods
    x1, x2 = X[pairs == "a1@0mm"][:1], X[pairs == "t@none"][:1]
    chain = b.log_posterior(x2, "t@none", b.log_posterior(x1, "a1@0mm")[0])
    tot = b.log_likelihood(x1, "a1@0mm", True) + b.log_likelihood(x2, "t@none", True)
    np.testing.assert_allclose(chain, tot - np.log(np.exp(tot).sum()), atol=1e-12)


def test_padded_pairs_match_separate_fits():
    X, y, pairs = _table(seed=9)
    b = PairBeliefs().fit(X, y, pairs)
    for pair in np.unique(pairs):
        sel = pairs == pair
        Z = X[sel][:, b.columns(pair)]
        alone = PairBeliefs().fit(Z, y[sel], pair)
        np.testing.assert_allclose(
            b.log_likelihood(X[sel], pair), alone.log_likelihood(Z, pair), rtol=1e-12
        )
    groups = b.groups()
    assert [g.n_features for g in groups] == [2, 4]
    assert groups[0].pairs == ("a1@0mm", "a2@3mm") and groups[0].means.shape == (2, 3, 2)
    assert groups[1].covariances.shape == (1, 3, 4, 4)


def test_sample_draws_from_the_beliefs():
    X, y, pairs = _table(seed=10, n=30)
    for density in ("gaussian", "student"):
        b = PairBeliefs(density=density).fit(X, y, pairs)
        draws = b.sample("t@none", 20000, np.random.default_rng(0))
        assert draws.shape == (3, 20000, 4)
        np.testing.assert_allclose(draws.mean(axis=1), b.mean("t@none"), atol=0.06)
        emp = np.stack([np.cov(d.T) for d in draws])
        np.testing.assert_allclose(emp, b.covariance_of("t@none"), rtol=0.1, atol=0.05)


def test_round_trip_through_json_is_exact():
    X, y, pairs = _table(seed=11)
    for params in ({"covariance": "shrunk"}, {"density": "student", "covariance": "diag"}):
        b = PairBeliefs(**params).fit(X, y, pairs, sample_weight=np.linspace(0.5, 1, len(y)))
        b2 = PairBeliefs.from_dict(json.loads(json.dumps(b.to_dict(), allow_nan=False)))
        np.testing.assert_array_equal(b2.log_likelihood(X, pairs), b.log_likelihood(X, pairs))
        for p in b.pairs_:
            np.testing.assert_array_equal(b2.covariance_of(p), b.covariance_of(p))
        assert b2.get_params() == b.get_params()
        # keeps learning identically after the round trip
        b.update(X[0], y[0], pairs[0])
        b2.update(X[0], y[0], pairs[0])
        np.testing.assert_array_equal(b2.mean(pairs[0]), b.mean(pairs[0]))


# ---------------------------------------------------------------- errors
def test_errors_name_the_field():
    X, y, pairs = _table()
    with pytest.raises(NotFittedError, match="fit"):
        PairBeliefs().log_likelihood(X, pairs)
    with pytest.raises(InputError, match="covariance"):
        PairBeliefs(covariance="spherical").fit(X, y, pairs)
    bad = X.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="NaN in a used column"):
        PairBeliefs().fit(bad, y, pairs)
    b = PairBeliefs().fit(X, y, pairs)
    with pytest.raises(InputError, match="not among classes"):
        b.partial_fit(X[:1], ["glass"], pairs[:1])
    with pytest.raises(InputError, match="unknown pair"):
        b.mean("nope@none")
    with pytest.raises(InputError, match="columns"):
        b.log_likelihood(X[:, :3], "t@none")
    with pytest.raises(InputError, match="sample_weight"):
        PairBeliefs().fit(X, y, pairs, sample_weight=-np.ones(len(y)))


def test_session_weights():
    w = session_weights(["2", "10", "10", "1"], half_life=1.0)
    np.testing.assert_allclose(w, [0.5, 1.0, 1.0, 0.25])  # numeric order: 1, 2, 10
    w = session_weights(["mon", "tue", "wed"], half_life=2.0, order=["mon", "tue", "wed"])
    np.testing.assert_allclose(w, [0.5, 2**-0.5, 1.0])
    with pytest.raises(InputError):
        session_weights(["a"], half_life=0)


def test_log_likelihood_of_many_pairs_at_once_matches_scipy_and_checks_input():
    rng = np.random.default_rng(11)
    # three pairs, two widths: 'a' and 'c' use columns 0-1, 'b' uses column 2 only
    X = rng.normal(size=(90, 3))
    pairs = np.repeat(["a@none", "b@none", "c@none"], 30)
    X[pairs != "b@none", 2] = np.nan
    X[pairs == "b@none", :2] = np.nan
    y = np.tile(["u", "v", "w"], 30)
    X[y == "v"] += 1.5
    b = PairBeliefs().fit(X, y, pairs)
    test = rng.normal(size=(12, 3))
    tp = np.array(["c@none", "a@none", "b@none"] * 4)
    ll = b.log_likelihood(test, tp)
    for i, (x, p) in enumerate(zip(test, tp, strict=True)):
        cols = [2] if p == "b@none" else [0, 1]
        [g] = [g for g in b.groups() if p in g.pairs]
        r = g.pairs.index(p)
        for k in range(3):
            ref = stats.multivariate_normal(g.means[r, k], g.covariances[r, k]).logpdf(x[cols])
            assert ll[i, k] == pytest.approx(ref, rel=1e-10)
    # the same rows one pair at a time, and with pre-selected columns
    for p in ("a@none", "b@none", "c@none"):
        sel = tp == p
        np.testing.assert_allclose(b.log_likelihood(test[sel], p), ll[sel], rtol=1e-12)
    np.testing.assert_allclose(b.log_likelihood(test[tp == "b@none"][:, 2:], "b@none"),
                               ll[tp == "b@none"], rtol=1e-12)  # fmt: skip
    bad = test.copy()
    bad[5, 0] = np.nan  # row 5 is pair 'b', which does not use column 0: fine
    assert np.isfinite(b.log_likelihood(bad, tp)).all()
    bad[4, 1] = np.inf  # row 4 is pair 'a'
    with pytest.raises(InputError, match=r"'a@none'.*finite"):
        b.log_likelihood(bad, tp)
    first_of_later = test.copy()
    first_of_later[0, 0] = np.nan  # row 0 is the first row of 'c', batched after all of 'a'
    with pytest.raises(InputError, match=r"'c@none'.*finite"):
        b.log_likelihood(first_of_later, tp)
    with pytest.raises(InputError, match=r"'b@none'.*3 \(table\) or 1 \(pair\) columns, got 2"):
        b.log_likelihood(test[:, :2][tp == "b@none"], "b@none")


def test_log_likelihood_in_small_chunks_equals_one_chunk(monkeypatch):
    import tacticli.beliefs.model as tb

    rng = np.random.default_rng(12)
    X = rng.normal(size=(200, 3))
    pairs = np.repeat(["a@none", "b@none"], 100)
    y = np.tile(["u", "v", "w", "x"], 50)
    b = PairBeliefs(density="student").fit(X, y, pairs)
    test, tp = rng.normal(size=(57, 3)), rng.choice(["a@none", "b@none"], 57)
    whole = b.log_likelihood(test, tp)
    monkeypatch.setattr(tb, "_LL_CHUNK", 4 * 3 * 3 * 5)  # 5 rows per chunk
    np.testing.assert_array_equal(b.log_likelihood(test, tp), whole)
