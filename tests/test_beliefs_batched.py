"""The batched paths of the beliefs against the per-pair code they replaced (issue 14).

The references below are the previous implementations, kept verbatim as the old path: the
bisection-then-Newton temperature fit, and the per-pair loop of log densities.
The new code must give the same temperatures, scores and log densities to ~1e-12, and both are
checked against a root found by scipy's brentq on the derivative of the held-out objective.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq
from scipy.special import log_softmax, softmax

from tacticli.beliefs.densities import log_density, rows_log_density
from tacticli.beliefs.selection import BETA_MIN, fit_temperature


def _old_fit_temperature(L, r, k, w, R, calibrate):
    """The temperature fit before issue 14 (12 bisections in log β, then Newton)."""
    N = len(L)
    rows = np.arange(N)
    Wr = np.bincount(r, weights=w, minlength=R)

    def derivatives(beta_rows):
        p = np.exp(log_softmax(beta_rows[:, None] * L, axis=1))
        mean = np.einsum("nk,nk->n", p, L)
        var = np.einsum("nk,nk->n", p, L * L) - mean * mean
        g = np.bincount(r, weights=w * (L[rows, k] - mean), minlength=R)
        h = -np.bincount(r, weights=w * np.maximum(var, 0.0), minlength=R)
        return g, h

    beta = np.ones(R)
    if calibrate and N:
        g, h = derivatives(beta[r])
        soften = g < 0
        lo, hi = np.full(R, BETA_MIN), np.ones(R)
        g_lo, _ = derivatives(lo[r])
        at_bound = soften & (g_lo <= 0)
        active = soften & ~at_bound
        beta = np.where(at_bound, BETA_MIN, 1.0)
        llo, lhi = np.log(lo), np.log(hi)
        for _ in range(12):
            mid = 0.5 * (llo + lhi)
            g, _ = derivatives(np.exp(mid)[r])
            llo, lhi = np.where(g > 0, mid, llo), np.where(g > 0, lhi, mid)
        lo, hi = np.exp(llo), np.exp(lhi)
        b = np.where(active, 0.5 * (lo + hi), 1.0)
        for _ in range(60):
            if not active.any():
                break
            g, h = derivatives(b[r])
            lo = np.where(active & (g > 0), b, lo)
            hi = np.where(active & (g <= 0), b, hi)
            with np.errstate(divide="ignore", invalid="ignore"):
                step = b - g / h
            inside = (step >= lo) & (step <= hi) & np.isfinite(step)
            nxt = np.where(inside, step, 0.5 * (lo + hi))
            done = active & (np.abs(nxt - b) <= 1e-10 * b)
            b = np.where(active, nxt, b)
            active &= ~done
        beta = np.where(soften & ~at_bound, b, beta)
    lp = log_softmax(beta[r][:, None] * L, axis=1)[rows, k]
    score = np.bincount(r, weights=w * lp, minlength=R) / np.where(Wr > 0, Wr, 1.0)
    return beta, score


def _case(seed: int):
    """Pairs of very different sizes, class counts and confidence (T from 1 to the bound)."""
    rng = np.random.default_rng(seed)
    R, K = int(rng.integers(1, 40)), int(rng.integers(2, 9))
    n = rng.integers(1, 30, size=R)
    r = np.repeat(np.arange(R), n)
    k = rng.integers(0, K, len(r))
    w = rng.uniform(0.1, 2.0, len(r))
    scale = rng.choice([0.05, 1.0, 5.0, 50.0, 1000.0], size=R)[r]
    L = rng.normal(size=(len(r), K)) * scale[:, None]
    L[np.arange(len(r)), k] += rng.normal(0.5, 1.0, len(r)) * scale
    return L, r, k, w, R


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans())
def test_temperature_fit_matches_the_old_path(seed, calibrate):
    L, r, k, w, R = _case(seed)
    b_new, s_new = fit_temperature(L, r, k, w, R, calibrate)
    b_old, s_old = _old_fit_temperature(L, r, k, w, R, calibrate)
    np.testing.assert_allclose(b_new, b_old, rtol=1e-12, atol=0)
    np.testing.assert_allclose(s_new, s_old, rtol=1e-12, atol=1e-14)


def test_temperature_is_the_root_of_the_held_out_derivative():
    """Independent of both implementations: scipy's brentq on Σ w (L_k - E_softmax(βL)[L])."""
    L, r, k, w, R = _case(7)
    beta, _ = fit_temperature(L, r, k, w, R, True)
    checked = 0
    for j in range(R):
        m = r == j
        Lj, kj, wj = L[m], k[m], w[m]

        def g(b, Lj=Lj, kj=kj, wj=wj):
            p = softmax(b * Lj, axis=1)
            return float(np.sum(wj * (Lj[np.arange(len(kj)), kj] - (p * Lj).sum(axis=1))))

        if g(1.0) >= 0:
            assert beta[j] == 1.0
        elif g(BETA_MIN) <= 0:
            assert beta[j] == BETA_MIN
        else:
            root = brentq(g, BETA_MIN, 1.0, xtol=1e-300, rtol=1e-15, maxiter=500)
            assert beta[j] == pytest.approx(root, rel=1e-13)
            checked += 1
    assert checked >= 5


def _old_rows_log_density(Z, rr, der):
    """The per-pair loop of rows_log_density before issue 14."""
    N, d = Z.shape
    out = np.empty((N, der["logdet"].shape[1]))
    for r in np.unique(rr).tolist():
        sel = np.flatnonzero(rr == r)
        linv = der["linv"][r]
        z = np.matmul(linv, Z[sel].T) - np.einsum("kij,kj->ki", linv, der["means"][r])[..., None]
        maha = np.einsum("kin,kin->nk", z, z)
        out[sel] = log_density(maha, der["logdet"][r][None], d, der["dof"][r][None])
    return out


@pytest.mark.parametrize(
    ("U", "K", "d", "student", "uneven"),
    [
        (300, 8, 2, False, False),
        (40, 5, 3, True, False),
        (3, 12, 9, False, True),
        (50, 4, 1, True, True),
    ],
)
def test_stacked_log_densities_match_the_per_pair_loop(U, K, d, student, uneven):
    rng = np.random.default_rng(U + K + d)
    A = rng.normal(size=(U, K, d, d))
    L = np.linalg.cholesky(A @ np.swapaxes(A, -1, -2) + np.eye(d))
    der = {
        "means": rng.normal(size=(U, K, d)),
        "linv": np.linalg.inv(L),
        "logdet": 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(axis=-1),
        "dof": rng.uniform(3.0, 10.0, (U, K)) if student else np.full((U, K), np.inf),
    }
    n = rng.integers(9, 40, U) if uneven else np.full(U, 16)
    rr = rng.permutation(np.repeat(np.arange(U), n))
    Z = 3.0 * rng.normal(size=(len(rr), d))
    got = rows_log_density(Z, rr, der, chunk=4096)  # small chunks: several passes
    np.testing.assert_allclose(got, _old_rows_log_density(Z, rr, der), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("covariance", ["auto", "full"])
def test_update_fast_path_gives_the_general_paths_numbers_to_the_bit(covariance):
    """partial_fit of rows of fitted pairs (one id, or many ids of one width, labels as an object
    array as replays pass them) against the general path, forced by explicit unit weights."""
    from tacticli.beliefs import PairBeliefs
    from tacticli.beliefs.statistics import _STATS

    rng = np.random.default_rng(5)
    pairs = np.array([f"a{i}@{i % 3}mm" for i in range(6)], dtype=object)
    X = rng.normal(size=(120, 2)) * [1.0, 30.0] + 5.0
    y = np.array(["rough", "smooth", "soft"], dtype=object)[rng.integers(0, 3, 120)]
    p = pairs[rng.integers(0, 6, 120)]
    first = np.arange(120) < 60
    fast = PairBeliefs(covariance=covariance).fit(X[first], y[first], p[first])
    slow = PairBeliefs(covariance=covariance).fit(X[first], y[first], p[first])
    for lo, hi, one in ((60, 80, False), (80, 90, True), (90, 120, False)):
        pp = np.full(hi - lo, pairs[0], dtype=object) if one else p[lo:hi]
        fast.partial_fit(X[lo:hi], y[lo:hi], str(pairs[0]) if one else pp)
        slow.partial_fit(X[lo:hi], y[lo:hi], pp, sample_weight=np.ones(hi - lo))
        np.testing.assert_array_equal(
            fast.log_likelihood(X, p, calibrated=True), slow.log_likelihood(X, p, calibrated=True)
        )
    for a, b in zip(fast.groups(), slow.groups(), strict=True):
        for name in ("means", "covariances", "linv", "logdet", "beta"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for d in fast._groups:
        for name in _STATS:
            np.testing.assert_array_equal(
                getattr(fast._groups[d], name), getattr(slow._groups[d], name)
            )
    # the fast log-likelihood path (one width, same columns) against the per-pair general one
    ll = fast.log_likelihood(X, p)
    for q in pairs.tolist():
        m = p == q
        np.testing.assert_array_equal(ll[m], fast.log_likelihood(X[m][:, fast.columns(q)], q))


def test_a_refit_forgets_the_columns_of_the_last_fit():
    """The fast paths cache each pair's columns; a new fit starts afresh (here a pair moves to
    other columns of the same table)."""
    from tacticli.beliefs import PairBeliefs

    rng = np.random.default_rng(6)
    X = rng.normal(size=(40, 4))
    p = np.array(["a@x", "b@x"] * 20, dtype=object)
    y = np.array(["k", "m"] * 10 + ["m", "k"] * 10)
    wide = X.copy()
    wide[p == "a@x", 2:] = np.nan  # a@x uses columns 0, 1
    wide[p == "b@x", :2] = np.nan  # b@x uses columns 2, 3
    narrow = X.copy()
    narrow[:, 2:] = np.nan  # first fit: both pairs on columns 0, 1
    b = PairBeliefs().fit(narrow, y, p)
    b.log_likelihood(narrow, p)  # remembered as the same columns
    b.fit(wide, y, p)
    got = b.log_likelihood(X, p)  # finite everywhere: each pair must pick its own columns
    for q in ("a@x", "b@x"):
        m = p == q
        np.testing.assert_array_equal(got[m], b.log_likelihood(X[m][:, b.columns(q)], q))
    b.partial_fit(wide[:4], ["m", "k", "k", "m"], p[:4])
    assert b.counts("a@x").sum() == 22 and b.counts("b@x").sum() == 22


def _old_add_rows(st, r, Z, k, w, sign):
    """``statistics.add_rows`` before issue 14's combined sums (one array per moment, one
    indexed add each), on a dict of those arrays; the removal checks left out."""
    N, d = Z.shape
    K = st["n"].shape[1]
    key = r * K + k
    order = np.argsort(key, kind="stable")
    key, Z, w = key[order], Z[order], w[order]
    edge = np.empty(N, bool)
    edge[0] = True
    np.not_equal(key[1:], key[:-1], out=edge[1:])
    starts = np.flatnonzero(edge)
    cnt = np.diff(np.append(starts, N))
    rr, cls = np.divmod(key[starts], K)
    new = st["n"][rr, cls] == 0
    if new.any():
        mean = np.add.reduceat(Z, starts, axis=0)[new] / cnt[new, None]
        st["shift"][rr[new], cls[new]] = mean
    u = Z - np.repeat(st["shift"][rr, cls], cnt, axis=0)
    uu = u * u
    sw = sign * w
    dd = d * d
    M = np.empty((N, 2 + d + 3 * dd))
    M[:, 0] = sw
    np.multiply(sw, w, out=M[:, 1])
    wu = M[:, 2 : 2 + d]
    np.multiply(sw[:, None], u, out=wu)
    o = 2 + d
    np.multiply(wu[:, :, None], u[:, None, :], out=M[:, o : o + dd].reshape(N, d, d))
    wuu = sw[:, None] * uu
    np.multiply(wuu[:, :, None], u[:, None, :], out=M[:, o + dd : o + 2 * dd].reshape(N, d, d))
    np.multiply(wuu[:, :, None], uu[:, None, :], out=M[:, o + 2 * dd :].reshape(N, d, d))
    T = np.add.reduceat(M, starts, axis=0)
    G = len(starts)
    st["n"][rr, cls] += (sign * cnt).astype(np.int64)
    st["W"][rr, cls] += T[:, 0]
    st["W2"][rr, cls] += T[:, 1]
    st["S1"][rr, cls] += T[:, 2:o]
    st["S2"][rr, cls] += T[:, o : o + dd].reshape(G, d, d)
    st["Q3"][rr, cls] += T[:, o + dd : o + 2 * dd].reshape(G, d, d)
    st["Q4"][rr, cls] += T[:, o + 2 * dd :].reshape(G, d, d)
    rows = rr[np.append(True, rr[1:] != rr[:-1])]
    empty = st["n"][rows] == 0
    if empty.any():
        er, ec = np.nonzero(empty)
        for name in ("shift", "W", "W2", "S1", "S2", "Q3", "Q4"):
            st[name][rows[er], ec] = 0.0


@pytest.mark.parametrize("seed", range(4))
def test_add_rows_gives_the_old_sums_to_the_bit(seed):
    """Batches added and removed again (weighted, unit weights as None, one int row for a pair's
    rows, classes emptied), then new pairs: every statistic, the sign of its zeros included,
    equals the old per-moment implementation's."""
    from tacticli.beliefs.statistics import _STATS, _Group, add_rows

    rng = np.random.default_rng(seed)
    for _ in range(12):
        d, K = int(rng.integers(1, 5)), int(rng.integers(1, 5))
        P = int(rng.integers(1, 5))
        grp = _Group(d, K)
        grp.add_pairs([f"p{i}" for i in range(P)])
        old = {name: getattr(grp, name).copy() for name in _STATS}
        added = []
        for _ in range(8):
            N = int(rng.integers(1, 30))
            one = rng.random() < 0.4
            r = np.full(N, int(rng.integers(0, P))) if one else rng.integers(0, P, N)
            k = rng.integers(0, K, N)
            Z = rng.normal(size=(N, d)) * 10.0 ** rng.uniform(-3, 3, d) + rng.normal(size=d)
            w = np.ones(N) if rng.random() < 0.5 else rng.uniform(0, 2, N)
            unit = (w == 1).all()
            add_rows(grp, int(r[0]) if one else r, Z, k, None if unit else w, 1.0)
            _old_add_rows(old, r, Z, k, w, 1.0)
            added.append((r, Z, k, w))
            if rng.random() < 0.5:
                r, Z, k, w = added.pop(int(rng.integers(0, len(added))))
                add_rows(grp, r, Z, k, None if (w == 1).all() else w, -1.0)
                _old_add_rows(old, r, Z, k, w, -1.0)
            if rng.random() < 0.2:
                grp.add_pairs(["new"])
                for name in _STATS:
                    a = old[name]
                    old[name] = np.concatenate([a, np.zeros((1, *a.shape[1:]), a.dtype)])
                P += 1
        for name in _STATS:
            got = getattr(grp, name)
            np.testing.assert_array_equal(got, old[name])
            assert (np.signbit(got) == np.signbit(old[name])).all(), name


@pytest.mark.parametrize("classes", [None, ["soft", "rough", "smooth"]])
def test_update_fast_path_finds_the_class_of_each_label_in_any_class_order(classes):
    """The fast path maps labels to classes_ positions by a sorted search: with classes_ in
    the given (unsorted) order too, every class's statistics equal the general path's, and a
    label outside classes_ is still the general path's error."""
    from tacticli.beliefs import PairBeliefs
    from tacticli.errors import InputError

    rng = np.random.default_rng(8)
    y = np.array(["rough", "smooth", "soft"])[rng.integers(0, 3, 90)]
    X = rng.normal(size=(90, 2)) + (y == "soft")[:, None] * 4.0
    fast = PairBeliefs(classes=classes).fit(X[:30], y[:30], "a@x")
    slow = PairBeliefs(classes=classes).fit(X[:30], y[:30], "a@x")
    fast.partial_fit(X[30:], y[30:], "a@x")
    slow.partial_fit(X[30:], y[30:], "a@x", sample_weight=np.ones(60))
    for c, label in enumerate(fast.classes_):
        assert fast.counts("a@x")[c] == (y == label).sum()
    np.testing.assert_array_equal(fast.counts("a@x"), slow.counts("a@x"))
    np.testing.assert_array_equal(fast.mean("a@x"), slow.mean("a@x"))
    np.testing.assert_array_equal(fast.covariance_of("a@x"), slow.covariance_of("a@x"))
    with pytest.raises(InputError, match="not among classes"):
        fast.partial_fit(X[:2], ["rough", "hard"], "a@x")


def test_update_fast_path_leaves_rows_it_cannot_take_to_the_general_paths_errors():
    """Rows of a fitted pair with inf in a used or an unused column, or NaN in a used one,
    raise what the general path raises, and the statistics are left as they were."""
    from tacticli.beliefs import PairBeliefs
    from tacticli.errors import InputError

    rng = np.random.default_rng(9)
    X = np.c_[rng.normal(size=(20, 2)), np.full(20, np.nan)]  # a@x uses columns 0 and 1
    y = np.array(["k", "m"] * 10)
    b = PairBeliefs().fit(X, y, "a@x")
    before = b.counts("a@x").copy()
    for col, value, message in ((0, np.inf, "must be finite"), (2, np.inf, "must be finite"),
                                (1, np.nan, "NaN in a used column")):  # fmt: skip
        bad = X[:4].copy()
        bad[2, col] = value
        with pytest.raises(InputError, match=message):
            b.partial_fit(bad, y[:4], "a@x")
        np.testing.assert_array_equal(b.counts("a@x"), before)
    b.partial_fit(X[:4], y[:4], "a@x")  # the same rows without the bad value: the fast path
    np.testing.assert_array_equal(b.counts("a@x"), before + np.array([2, 2]))
