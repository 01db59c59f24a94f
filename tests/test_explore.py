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
from tests.gaussians import bc_loop, random_spd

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


def _mutual_information_1d(b: PairBeliefs) -> float:
    """I(C; x) for the fitted two-class 1-D beliefs by quadrature."""
    m, S = b.mean("p@none")[:, 0], np.sqrt(b.covariance_of("p@none")[:, 0, 0])
    pdfs = [stats.norm(m[k], S[k]).pdf for k in range(2)]

    def integrand(x):
        px = [0.5 * f(x) for f in pdfs]
        tot = sum(px)
        return sum(v * np.log(v / (tot * 0.5)) for v in px if v > 0)

    lo, hi = m.min() - 12 * S.max(), m.max() + 12 * S.max()
    return integrate.quad(integrand, lo, hi, points=list(m), limit=200)[0]


def test_expected_information_gain_matches_quadrature_and_is_seeded():
    for sep in (0.0, 1.5, 12.0):
        b = _beliefs_1d(sep)
        ig = expected_information_gain(b, "p@none", rng=np.random.default_rng(0), n_samples=4000)
        assert ig[0] == pytest.approx(_mutual_information_1d(b), abs=0.01)
    b = _beliefs_1d(12.0)
    assert expected_information_gain(b, rng=np.random.default_rng(0), n_samples=500)[
        0
    ] == pytest.approx(np.log(2), abs=1e-3)
    a = expected_information_gain(b, rng=np.random.default_rng(7), n_samples=50)
    c = expected_information_gain(b, rng=np.random.default_rng(7), n_samples=50)
    np.testing.assert_array_equal(a, c)
    with pytest.raises(InputError):
        expected_information_gain(b)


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
