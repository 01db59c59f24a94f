"""Bhattacharyya confusion, benefits, information gain, ranking and policies (tacticli.explore)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats

import tacticli.explore as ex
from tacticli.beliefs import PairBeliefs
from tacticli.errors import InputError
from tacticli.explore import (
    RankedPair,
    bhattacharyya_coefficient,
    biased_benefit,
    choose_pair,
    confusion_matrix,
    expected_information_gain,
    predicted_uncertainty,
    rank,
    scimeca_eq8,
    unbiased_benefit,
)
from tests.gaussians import bc_loop, information_gain_loop, random_spd

FAST = settings(max_examples=40, deadline=None)


def _rotation(theta: float) -> np.ndarray:
    return np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])


# ---------------------------------------------------------------- BC against integration
@FAST
@given(
    mu=st.tuples(st.floats(-3, 3), st.floats(-3, 3)),
    sd=st.tuples(st.floats(0.2, 3.0), st.floats(0.2, 3.0)),
)
def test_bc_1d_equals_numerical_integral(mu, sd):
    def pdf(x, m, s):
        return np.exp(-0.5 * ((x - m) / s) ** 2) / (s * np.sqrt(2 * np.pi))

    lo, hi = min(mu) - 15 * max(sd), max(mu) + 15 * max(sd)
    ref, _ = integrate.quad(
        lambda x: np.sqrt(pdf(x, mu[0], sd[0]) * pdf(x, mu[1], sd[1])),
        lo,
        hi,
        points=mu,
        epsabs=1e-12,
        limit=200,
    )
    bc = bhattacharyya_coefficient([mu[0]], [[sd[0] ** 2]], [mu[1]], [[sd[1] ** 2]])
    assert abs(float(bc) - ref) < 1e-6


@FAST
@given(
    mu=st.lists(st.floats(-2, 2), min_size=4, max_size=4),
    sd=st.lists(st.floats(0.3, 2.0), min_size=4, max_size=4),
    th=st.tuples(st.floats(0, np.pi), st.floats(0, np.pi)),
)
def test_bc_2d_equals_numerical_integral(mu, sd, th):
    mi, mj = np.array(mu[:2]), np.array(mu[2:])
    Si = _rotation(th[0]) @ np.diag(np.square(sd[:2])) @ _rotation(th[0]).T
    Sj = _rotation(th[1]) @ np.diag(np.square(sd[2:])) @ _rotation(th[1]).T
    # sqrt(p q) decays like a Gaussian: a fine trapezoid grid over a wide box is exact to ~1e-12
    centre, half = 0.5 * (mi + mj), 12 * max(sd) + 0.5 * np.abs(mi - mj).max()
    g = np.linspace(-half, half, 301)
    xx, yy = np.meshgrid(centre[0] + g, centre[1] + g, indexing="ij")
    pts = np.stack([xx, yy], axis=-1)

    def pdf(m, S):
        z = pts - m
        q = np.einsum("...i,ij,...j->...", z, np.linalg.inv(S), z)
        return np.exp(-0.5 * q) / (2 * np.pi * np.sqrt(np.linalg.det(S)))

    f = np.sqrt(pdf(mi, Si) * pdf(mj, Sj))
    ref = integrate.trapezoid(integrate.trapezoid(f, g, axis=1), g)
    assert abs(float(bhattacharyya_coefficient(mi, Si, mj, Sj)) - ref) < 1e-6


@FAST
@given(seed=st.integers(0, 2**32 - 1), d=st.integers(1, 6))
def test_bc_identity_symmetry_range(seed, d):
    rng = np.random.default_rng(seed)
    mi, mj = rng.normal(size=d) * 3, rng.normal(size=d) * 3
    Si, Sj = random_spd(rng, d), random_spd(rng, d)
    assert bhattacharyya_coefficient(mi, Si, mi, Si) == pytest.approx(1.0, abs=1e-12)
    a, b = bhattacharyya_coefficient(mi, Si, mj, Sj), bhattacharyya_coefficient(mj, Sj, mi, Si)
    assert a == pytest.approx(b, rel=1e-12, abs=1e-300)
    assert 0.0 < a <= 1.0
    assert a == pytest.approx(bc_loop(mi, Si, mj, Sj), rel=1e-9)


def test_bc_broadcasts_over_leading_axes():
    rng = np.random.default_rng(1)
    m = rng.normal(size=(4, 3, 2))
    S = random_spd(rng, 2, (4, 3))
    out = bhattacharyya_coefficient(m[:, :, None], S[:, :, None], m[:, None], S[:, None])
    assert out.shape == (4, 3, 3)
    ref = [
        [[bc_loop(m[p, i], S[p, i], m[p, j], S[p, j]) for j in range(3)] for i in range(3)]
        for p in range(4)
    ]
    np.testing.assert_allclose(out, ref, rtol=1e-10)


def test_diag_bc_is_product_of_1d_bcs():
    rng = np.random.default_rng(2)
    d = 5
    mi, mj = rng.normal(size=d), rng.normal(size=d)
    vi, vj = rng.uniform(0.2, 3, d), rng.uniform(0.2, 3, d)
    full = bhattacharyya_coefficient(mi, np.diag(vi), mj, np.diag(vj))
    per_dim = bhattacharyya_coefficient(
        mi[:, None], vi[:, None, None], mj[:, None], vj[:, None, None]
    )
    assert full == pytest.approx(np.prod(per_dim), rel=1e-12)
    # and through the vectorised diagonal path of confusion_matrix
    C = confusion_matrix(np.stack([mi, mj]), np.stack([np.diag(vi), np.diag(vj)]))
    assert C[0, 1] == pytest.approx(np.prod(per_dim), rel=1e-12)


def test_scimeca_eq8_misprint_differs_from_true_bc():
    # Scimeca eq. 8 puts variances where standard deviations belong
    m, v1, v2 = 0.0, 4.0, 1.0
    true = float(bhattacharyya_coefficient([m], [[v1]], [0.7], [[v2]]))
    sd1, sd2 = np.sqrt(v1), np.sqrt(v2)
    closed = np.sqrt(2 * sd1 * sd2 / (v1 + v2)) * np.exp(-(0.7**2) / (4 * (v1 + v2)))
    assert true == pytest.approx(closed, rel=1e-12)
    printed = float(scimeca_eq8(m, v1, 0.7, v2))
    assert abs(printed - true) > 0.1
    # equal variances of 4 and equal means: the printed form gives 2, not an overlap in (0, 1]
    assert float(scimeca_eq8(0.0, 4.0, 0.0, 4.0)) == pytest.approx(2.0)
    # their code sums per-dimension terms: for identical 3-D Gaussians that is 3, the true BC is 1
    per_dim = bhattacharyya_coefficient(
        np.zeros((3, 1)), np.ones((3, 1, 1)), np.zeros((3, 1)), np.ones((3, 1, 1))
    )
    assert per_dim.sum() == pytest.approx(3.0)
    assert bhattacharyya_coefficient(
        np.zeros(3), np.eye(3), np.zeros(3), np.eye(3)
    ) == pytest.approx(1.0)


def test_non_positive_definite_is_an_input_error():
    with pytest.raises(InputError, match="positive definite"):
        bhattacharyya_coefficient([0, 0], [[1, 2], [2, 1]], [0, 0], np.eye(2))
    with pytest.raises(InputError, match="positive definite"):
        confusion_matrix(np.zeros((3, 2)), np.stack([np.eye(2), [[1, 2], [2, 1]], np.eye(2)]))


# ---------------------------------------------------------------- confusion matrix
@pytest.mark.parametrize("kind", ["full", "diag", "shared"])
@pytest.mark.parametrize("d", [1, 2, 3, 8])
def test_confusion_matrix_equals_double_loop(kind, d):
    rng = np.random.default_rng(d)
    P, K = 4, 6
    m = rng.normal(size=(P, K, d))
    S = random_spd(rng, d, (P, K))
    if kind == "diag":
        S = S * np.eye(d)
    elif kind == "shared":
        S = np.broadcast_to(S[:, :1], S.shape).copy()
    C = confusion_matrix(m, S)
    ref = np.array(
        [
            [[bc_loop(m[p, i], S[p, i], m[p, j], S[p, j]) for j in range(K)] for i in range(K)]
            for p in range(P)
        ]
    )
    np.testing.assert_allclose(C, ref, rtol=1e-9, atol=1e-14)
    np.testing.assert_array_equal(np.diagonal(C, axis1=1, axis2=2), 1.0)
    np.testing.assert_array_equal(C, np.swapaxes(C, 1, 2))


@pytest.mark.parametrize("kind", ["full", "diag", "shared"])
def test_confusion_matrix_chunked_paths_agree(monkeypatch, kind):
    rng = np.random.default_rng(5)
    P, K, d = 7, 9, 3
    m = rng.normal(size=(2, P, K, d))  # extra leading axis too
    S = random_spd(rng, d, (2, P, K))
    if kind == "diag":
        S = S * np.eye(d)
    elif kind == "shared":
        S = np.broadcast_to(S[:, :, :1], S.shape).copy()
    ref = np.array(
        [
            [
                [
                    [bc_loop(m[a, p, i], S[a, p, i], m[a, p, j], S[a, p, j]) for j in range(K)]
                    for i in range(K)
                ]
                for p in range(P)
            ]
            for a in range(2)
        ]
    )
    for chunk in (3, 10, 50, 16384):  # pair chunks, row-sliced class blocks, one gathered block
        monkeypatch.setattr(ex, "_CHUNK", chunk)
        C = confusion_matrix(m, S)
        assert C.shape == (2, P, K, K)
        np.testing.assert_allclose(C, ref, rtol=1e-9, atol=1e-14)


def test_confusion_matrix_is_scale_invariant():
    rng = np.random.default_rng(6)
    m = rng.normal(size=(5, 3))
    S = random_spd(rng, 3, (5,))
    A = np.diag([1e-3, 1.0, 1e4]) @ np.array([[1, 0.2, 0], [0, 1, 0.5], [0, 0, 1.0]])
    C1 = confusion_matrix(m, S)
    C2 = confusion_matrix(m @ A.T + 7.0, A @ S @ A.T)
    np.testing.assert_allclose(C1, C2, rtol=1e-8)


# ---------------------------------------------------------------- benefits
def _random_confusion(rng, P, K, d=2):
    m = rng.normal(size=(P, K, d)) * rng.uniform(0.1, 3)
    return confusion_matrix(m, random_spd(rng, d, (P, K)))


def _xu_uncertainty_literal(C: np.ndarray, p: np.ndarray) -> float:
    """Xu 2013 eq. 8 written out term by term."""
    K = len(p)
    total = 0.0
    for i in range(K):
        num = sum(C[i, j] * p[j] for j in range(K) if j != i)
        den = sum(C[i, k] * p[k] for k in range(K))
        total += p[i] * num / den
    return total


@FAST
@given(seed=st.integers(0, 2**32 - 1), K=st.integers(2, 9), uniform=st.booleans())
def test_benefit_range_and_xu_identity(seed, K, uniform):
    rng = np.random.default_rng(seed)
    C = _random_confusion(rng, 3, K)
    prior = None if uniform else rng.dirichlet(np.ones(K))
    b = unbiased_benefit(C, prior)
    assert np.all(b >= 1.0 / K - 1e-12) and np.all(b <= 1.0 + 1e-12)
    u = predicted_uncertainty(C, prior)
    np.testing.assert_allclose(u, 1.0 - b, atol=1e-12)
    p = np.full(K, 1.0 / K) if prior is None else prior
    literal = [_xu_uncertainty_literal(C[i], p) for i in range(3)]
    np.testing.assert_allclose(u, literal, atol=1e-12)


def test_benefit_extremes_and_prior_per_pair():
    K = 4
    assert unbiased_benefit(np.eye(K)) == pytest.approx(1.0)
    assert unbiased_benefit(np.ones((K, K))) == pytest.approx(1.0 / K)
    # a prior that is sure of one class leaves nothing to gain: B̂ = 1 whatever the confusion
    assert unbiased_benefit(np.ones((K, K)), [1, 0, 0, 0]) == pytest.approx(1.0)
    C = np.stack([np.eye(K), np.ones((K, K))])
    np.testing.assert_allclose(unbiased_benefit(C, np.full((2, K), 0.25)), [1.0, 0.25])
    with pytest.raises(InputError):
        unbiased_benefit(np.eye(K), [1, 2, 3])


def test_biased_benefit():
    b = np.array([0.3, 0.6, 0.9])
    np.testing.assert_allclose(biased_benefit(b, 1), b)
    np.testing.assert_allclose(biased_benefit(b, 3), 1 - (1 - b) ** (1 / 3))
    np.testing.assert_array_equal(biased_benefit(b, 0), 1.0)  # never-sampled pairs first
    vals = biased_benefit(0.5, np.arange(1, 10))
    assert np.all(np.diff(vals) < 0)  # repeated sampling discounts a pair
    # broadcasting: one B̂ against several counts, every count 1 included
    np.testing.assert_array_equal(biased_benefit(0.5, [1, 1, 1]), [0.5, 0.5, 0.5])
    assert biased_benefit(b[:, None], np.ones((1, 2))).shape == (3, 2)
    with pytest.raises(InputError):
        biased_benefit(b, -1)


# ---------------------------------------------------------------- beliefs-based functions
def _beliefs_1d(sep: float, n: int = 400, seed: int = 0) -> PairBeliefs:
    rng = np.random.default_rng(seed)
    X = np.concatenate([rng.normal(0, 1, n), rng.normal(sep, 1, n)])[:, None]
    y = np.repeat(["a", "b"], n)
    return PairBeliefs().fit(X, y, "p@none")


def _mi_1d_quad(b: PairBeliefs, pair: str, prior: np.ndarray) -> float:
    """I(C; x) of 1-D beliefs with K classes by adaptive quadrature (scipy.integrate.quad)."""
    m, s = b.mean(pair)[:, 0], np.sqrt(b.covariance_of(pair)[:, 0, 0])

    def integrand(x):
        px = prior * stats.norm.pdf(x, m, s)
        ok = px > 0
        return float(np.sum(px[ok] * np.log(px[ok] / (px.sum() * prior[ok]))))

    lo, hi = (m - 12 * s).min(), (m + 12 * s).max()
    return integrate.quad(integrand, lo, hi, points=sorted(m), limit=400, epsabs=1e-11)[0]


def _mi_2d_quad(b: PairBeliefs, pair: str, prior: np.ndarray) -> float:
    """I(C; x) of 2-D Gaussian beliefs by scipy.integrate.dblquad."""
    m, S = b.mean(pair), b.covariance_of(pair)
    Si = np.linalg.inv(S)
    norm = prior / (2 * np.pi * np.sqrt(np.linalg.det(S)))

    def integrand(x1, x0):
        u = np.array([x0, x1]) - m
        px = norm * np.exp(-0.5 * np.einsum("ki,kij,kj->k", u, Si, u))
        ok = px > 0
        return float(np.sum(px[ok] * np.log(px[ok] / (px.sum() * prior[ok]))))

    sd = np.sqrt(np.diagonal(S, axis1=1, axis2=2)).max(axis=0)
    lo, hi = m.min(axis=0) - 9 * sd, m.max(axis=0) + 9 * sd
    return integrate.dblquad(integrand, lo[0], hi[0], lo[1], hi[1], epsabs=1e-8)[0]


def _fit_classes(rng, K, d, n, spread, covariance="full", pairs=("p@none",), **kw):
    X, y, pp = [], [], []
    for i, pair in enumerate(pairs):
        mu = rng.normal(size=(K, d)) * spread * (i + 1)
        for k in range(K):
            X.append(mu[k] + rng.normal(size=(n, d)) * rng.uniform(0.5, 1.5, d))
            y += [f"c{k}"] * n
            pp += [pair] * n
    return PairBeliefs(covariance=covariance, **kw).fit(np.vstack(X), np.array(y), np.array(pp))


@pytest.mark.parametrize("sep", [0.3, 1.5, 4.0, 12.0])
def test_information_gain_1d_quadrature_equals_scipy_quad(sep):
    rng = np.random.default_rng(1)
    X = np.concatenate([rng.normal(sep * k, 0.5 + 0.4 * k, 60) for k in range(4)])[:, None]
    b = PairBeliefs().fit(X, np.repeat(list("abcd"), 60), "p@none")
    prior = np.array([0.1, 0.2, 0.3, 0.4])
    ig, err = expected_information_gain(b, "p@none", prior, return_error=True)  # no rng needed
    ref = _mi_1d_quad(b, "p@none", prior)
    assert abs(ig[0] - ref) <= err[0] and err[0] < 1e-3
    # the Monte Carlo rule agrees within its own standard error (plus 1e-4: a standard error
    # from 4000 draws cannot see the rare overlaps of well-separated classes)
    mc, se = expected_information_gain(
        b, "p@none", prior, np.random.default_rng(0), 4000, method="mc", return_error=True
    )
    assert abs(mc[0] - ref) <= 4 * se[0] + 1e-4


def test_information_gain_2d_quadrature_equals_scipy_dblquad():
    b = _fit_classes(np.random.default_rng(2), K=3, d=2, n=30, spread=1.2)
    prior = np.array([0.5, 0.3, 0.2])
    ig, err = expected_information_gain(b, "p@none", prior, n_samples=360, return_error=True)
    assert ig == expected_information_gain(b, "p@none", prior, method="quadrature")
    with pytest.raises(InputError, match="Generator"):  # at n = 64 the rule costs more: MC
        expected_information_gain(b, "p@none", prior, n_samples=64)
    ref = _mi_2d_quad(b, "p@none", prior)
    assert abs(ig[0] - ref) <= max(err[0], 1e-6) and err[0] < 2e-3


def test_pooled_beliefs_reduce_to_the_span_of_their_means():
    # 3 pooled classes in 9-D: the problem is exactly 2-D, so the quadrature applies and agrees
    # with today's Monte Carlo loop (which draws in all 9 dimensions) within its error
    b = _fit_classes(np.random.default_rng(3), K=3, d=9, n=20, spread=0.6, covariance="pooled")
    ig, err = expected_information_gain(b, "p@none", method="quadrature", return_error=True)
    ref, se = information_gain_loop(
        b, ["p@none"], None, np.random.default_rng(0), 6000, return_error=True
    )
    assert err[0] < 2e-3
    assert abs(ig[0] - ref[0]) <= 4 * se[0] + err[0]
    with pytest.raises(InputError, match="quadrature"):
        expected_information_gain(
            _fit_classes(np.random.default_rng(3), K=5, d=9, n=20, spread=0.6),
            method="quadrature",
        )


@pytest.mark.parametrize(
    "kw",
    [
        {"covariance": "pooled"},
        {"covariance": "full"},
        {"covariance": "diag"},
        {"covariance": "shrunk"},
        {"covariance": "full", "density": "student"},
    ],
    ids=["pooled", "full", "diag", "shrunk", "student"],
)
def test_information_gain_agrees_with_the_reference_loop(kw):
    """The batched estimator and today's per-pair loop agree within their Monte Carlo errors,
    with and without a posterior-like prior, on several pairs at once."""
    rng = np.random.default_rng(4)
    pairs = ("a@none", "b@none", "c@none")
    b = _fit_classes(rng, K=7, d=5, n=12, spread=0.5, pairs=pairs, **kw)
    for prior in (None, rng.dirichlet(np.full(7, 0.7))):
        ig, err = expected_information_gain(
            b, None, prior, np.random.default_rng(5), 1500, return_error=True
        )
        ref, se = information_gain_loop(
            b, list(pairs), prior, np.random.default_rng(6), 1500, return_error=True
        )
        assert np.all(np.abs(ig - ref) <= 4 * np.hypot(err, se)), (ig, ref, err, se)
        assert np.all(err < 0.03)


def test_information_gain_skips_negligible_classes_within_its_bound():
    from tacticli._infogain import kept_classes, skip_bound

    rng = np.random.default_rng(7)
    X = np.concatenate([rng.normal(1.1 * k, 1.0, 40) for k in range(8)])[:, None]
    b = PairBeliefs().fit(X, np.repeat(np.arange(8), 40), "p@none")
    prior = np.array([0.3, 0.3, 0.2, 0.2 - 3e-3, 1e-3, 1e-3, 1e-3, 0.0])
    prior = prior / prior.sum()
    full = expected_information_gain(b, prior=prior, skip_tol=0.0)[0]
    assert full == pytest.approx(_mi_1d_quad(b, "p@none", prior), abs=1e-4)
    for tol in (1e-4, 0.05):
        keep = kept_classes(prior[None], tol)
        dropped = 1 - prior[keep].sum()
        bound = float(skip_bound(dropped, 8))
        skipped, err = expected_information_gain(b, prior=prior, skip_tol=tol, return_error=True)
        assert bound <= tol and err[0] >= bound
        assert abs(skipped[0] - full) <= bound + 1e-4  # + the quadrature error of both
    assert kept_classes(prior[None], 0.05).tolist() == [0, 1, 2, 3]  # the three 1e-3 dropped
    assert kept_classes(prior[None], 0.0).tolist() == list(range(7))  # only P = 0 is free
    # the bound itself: h2(δ) + δ ln K
    assert float(skip_bound(0.01, 8)) == pytest.approx(
        -0.01 * np.log(0.01) - 0.99 * np.log(0.99) + 0.01 * np.log(8)
    )
    # a prior sure of one class: nothing to gain, exactly
    assert expected_information_gain(b, prior=np.eye(8)[2])[0] == 0.0


def test_information_gain_is_seeded_and_checks_its_arguments():
    b = _fit_classes(np.random.default_rng(8), K=6, d=4, n=10, spread=0.5)
    a = expected_information_gain(b, rng=np.random.default_rng(7), n_samples=50)
    c = expected_information_gain(b, rng=np.random.default_rng(7), n_samples=50)
    np.testing.assert_array_equal(a, c)
    assert not np.array_equal(a, expected_information_gain(b, rng=np.random.default_rng(8)))
    # one draw per class still gives an estimate (and the widest error)
    one, e1 = expected_information_gain(
        b, rng=np.random.default_rng(0), n_samples=1, return_error=True
    )
    assert np.isfinite(one).all() and e1[0] >= 0.5 * np.log(6)
    with pytest.raises(InputError, match="Generator"):
        expected_information_gain(b)  # 4-D: Monte Carlo, which needs a generator
    for bad in ({"n_samples": 0}, {"method": "exact"}, {"skip_tol": -1}, {"pairs": "x@none"}):
        with pytest.raises(InputError):
            expected_information_gain(b, rng=np.random.default_rng(0), **bad)
    b1 = _beliefs_1d(12.0)
    assert expected_information_gain(b1)[0] == pytest.approx(np.log(2), abs=1e-6)


def _three_pair_beliefs() -> PairBeliefs:
    rng = np.random.default_rng(3)
    X, y, pairs = [], [], []
    for pair, sep in (("far@none", 6.0), ("mid@none", 1.5), ("near@none", 0.2)):
        for k, cls in enumerate("abc"):
            X.append(rng.normal(size=(12, 2)) + sep * k)
            y += [cls] * 12
            pairs += [pair] * 12
    return PairBeliefs().fit(np.vstack(X), y, pairs)


def test_rank_orders_by_biased_benefit():
    b = _three_pair_beliefs()
    r = rank(b)
    assert [x.pair for x in r] == ["far@none", "mid@none", "near@none"]
    assert all(isinstance(x, RankedPair) for x in r)
    for x in r:
        C = confusion_matrix(b.mean(x.pair), b.covariance_of(x.pair))
        np.testing.assert_allclose(x.confusion, C)
        assert x.b_hat == pytest.approx(float(unbiased_benefit(C)))
        assert x.u == pytest.approx(1 - x.b_hat)
        assert x.b_biased == pytest.approx(x.b_hat) and x.n == 1
    # sampling the best pair many times lets the discount move it down
    r2 = rank(b, n_sampled={"far@none": 200, "mid@none": 1, "near@none": 1})
    assert r2[0].pair == "mid@none"
    far = next(x for x in r2 if x.pair == "far@none")
    assert far.n == 200 and far.b_hat == pytest.approx(r[0].b_hat)
    assert far.b_biased == pytest.approx(1 - (1 - r[0].b_hat) ** (1 / 200))
    # a never-sampled pair comes first
    assert rank(b, n_sampled=[1, 1, 0])[0].pair == "near@none"
    d = r[0].to_dict()
    assert d["pair"] == "far@none" and np.asarray(d["confusion"]).shape == (3, 3)
    # a subset ranks exactly as in the full ranking; a pair named twice is an error
    sub = rank(b, pairs=["near@none", "far@none"])
    assert [x.pair for x in sub] == ["far@none", "near@none"]
    assert sub[0].b_hat == r[0].b_hat and np.array_equal(sub[1].confusion, r[2].confusion)
    with pytest.raises(InputError, match="near@none"):
        rank(b, pairs=["near@none", "far@none", "near@none"])


def test_rank_prior_durations_and_info_gain():
    b = _three_pair_beliefs()
    # a prior sure of one class: nothing to gain anywhere
    sure = rank(b, prior={"a": 1.0})
    assert all(x.b_hat == pytest.approx(1.0) for x in sure)
    r = rank(
        b,
        durations_s={"far@none": 100.0, "mid@none": 1.0, "near@none": 1.0},
        rng=np.random.default_rng(0),
        n_info_samples=200,
    )
    by = {x.pair: x for x in r}
    for x in r:
        assert x.per_second == pytest.approx((x.b_hat - 1 / 3) / x.duration_s)
        assert x.info_gain is not None and 0 <= x.info_gain <= np.log(3) + 0.05
    assert by["far@none"].info_gain > by["mid@none"].info_gain > by["near@none"].info_gain
    assert choose_pair("per_second", r) == "mid@none"
    assert choose_pair("infogain", r) == "far@none"
    with pytest.raises(InputError):
        rank(b, pairs=["nope@none"])


def test_choose_pair_policies():
    b = _three_pair_beliefs()
    r = rank(b, n_sampled=[1, 1, 1])
    assert choose_pair("bayes", r) == "far@none"
    sweep = [choose_pair("systematic", r, iteration=i) for i in range(4)]
    assert sweep == ["far@none", "mid@none", "near@none", "far@none"]  # sorted ids, wraps
    assert choose_pair("systematic", order=["x", "y"], iteration=3) == "y"
    picks = {choose_pair("random", r, rng=np.random.default_rng(s)) for s in range(40)}
    assert picks == {"far@none", "mid@none", "near@none"}
    a = [choose_pair("random", r, rng=np.random.default_rng(9)) for _ in range(3)]
    assert len(set(a)) == 1  # same seed, same pick
    with pytest.raises(InputError):
        choose_pair("infogain", r)  # ranking without info gain
    with pytest.raises(InputError):
        choose_pair("greedy", r)


# ---------------------------------------------------------------- real data
def test_real_phac2_ranking_agrees_with_held_out_accuracy(datasets):
    """PHAC-2 HOLD trials (6 objects x 10), four 1-D cues as pseudo-movements, Xu-style.

    The pair the confusion ranks first must also classify held-out trials best, and the last
    one worst (leave-one-out accuracy of the same beliefs).
    """
    from scipy.io import loadmat

    files = sorted((datasets / "phac2-hold").glob("*_HOLD.mat"))
    assert len(files) == 60
    X, y, pairs = [], [], []
    for f in files:
        m = loadmat(f)
        obj = "_".join(f.name.split("_")[:2])
        pdc, tdc = m["F0pdc"][0].astype(float), m["F0tdc"][0].astype(float)
        cues = {
            "squeeze@none": 1000 * m["JPos"][0][400:900].mean(),  # gripper closure: compliance
            "pdc@none": pdc[400:900].mean() - pdc[:50].mean(),  # fluid pressure
            "tdc@none": tdc[900:].mean() - tdc[:50].mean(),  # temperature change
            "pac@none": np.log10(m["F0pac"][:, 400:900].astype(float).var() + 1),  # vibration
        }
        for p, v in cues.items():
            X.append([v])
            y.append(obj)
            pairs.append(p)
    X, y, pairs = np.asarray(X), np.asarray(y), np.asarray(pairs)
    ranking = rank(PairBeliefs().fit(X, y, pairs))
    assert all(1 / 6 - 1e-9 <= r.b_hat <= 1 for r in ranking)
    loo = {}
    for p in np.unique(pairs):
        Xp, yp = X[pairs == p], y[pairs == p]
        hits = [
            PairBeliefs().fit(np.delete(Xp, i, 0), np.delete(yp, i), p).predict(Xp[i : i + 1], p)[0]
            == yp[i]
            for i in range(len(yp))
        ]
        loo[p] = float(np.mean(hits))
    assert loo[ranking[0].pair] == max(loo.values()) and loo[ranking[0].pair] > 0.9
    assert loo[ranking[-1].pair] == min(loo.values())
