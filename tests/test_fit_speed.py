"""The second pass of issue 14 on ``fit`` against the code it replaced, to the bit.

The previous temperature fit and cross-validation are kept verbatim below as the old path. The
new code computes the same numbers by other means (shared estimates, reused buffers, column-wise
row sums in numpy's own pairwise order), so everything here is compared with ``==``, not a
tolerance: ``tacticli fit`` must write the same beliefs file byte for byte.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tacticli.beliefs import PairBeliefs
from tacticli.beliefs.covariance import estimate, estimate_each
from tacticli.beliefs.densities import _squared_norms, rows_log_density
from tacticli.beliefs.selection import (
    BETA_MIN,
    CANDIDATES,
    _row_max,
    _row_sums,
    cross_validate,
    fit_temperature,
    fold_ids,
    spec,
)
from tacticli.beliefs.statistics import _STATS, _Group, add_rows


def _previous_cross_validate(
    stats: dict[str, np.ndarray],
    Z: np.ndarray,
    r: np.ndarray,
    k: np.ndarray,
    w: np.ndarray,
    params: Any,
    labels: tuple[str, ...],
    n_folds: int,
) -> dict[str, np.ndarray]:
    """cross_validate before the second pass of issue 14 (kept verbatim): an estimate per
    candidate and fold, each its own log densities."""
    R, K, d = stats["S1"].shape
    folds = fold_ids(r, k, n_folds, Z)
    out = {lab: np.zeros((len(Z), K)) for lab in labels}
    for f in range(n_folds):
        te = np.flatnonzero(folds == f)
        if te.size == 0:
            continue
        tmp = _Group(d, K)
        tmp.add_pairs([""] * R)
        for name in _STATS:
            getattr(tmp, name)[:] = stats[name]
        add_rows(tmp, r[te], Z[te], k[te], w[te], -1.0)
        args = [getattr(tmp, name) for name in _STATS]
        for lab in labels:
            est = estimate(spec(params, lab), *args)
            out[lab][te] = rows_log_density(Z[te], r[te], est)
    return out


def _previous_fit_temperature(
    L: np.ndarray, r: np.ndarray, k: np.ndarray, w: np.ndarray, R: int, calibrate: bool
) -> tuple[np.ndarray, np.ndarray]:
    """fit_temperature as on main before the second pass of issue 14 (kept verbatim)."""
    N = len(L)
    Wr = np.bincount(r, weights=w, minlength=R)
    if N == 0:
        return np.ones(R), np.zeros(R)
    # softmax(βL) = softmax(β(L - max L)) for β > 0: shifted once, each pass needs no max
    Lc = L - L.max(axis=1, keepdims=True)
    Lc2 = Lc * Lc
    lk = Lc[np.arange(N), k]
    log_s = np.empty(N)  # log Σ_k exp(β Lc) of each row at its pair's last evaluated β

    def derivatives(beta: np.ndarray, sub: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """First and second derivative in β of each pair row's Σ w log softmax(βL)[k] (rows
        ``sub`` only, all if None); d/dβ = L_k - E_p[L], d²/dβ² = -Var_p[L] <= 0."""
        if sub is None:
            rs, lc, lc2, lks, ws = r, Lc, Lc2, lk, w
        else:
            rs, lc, lc2, lks, ws = r[sub], Lc[sub], Lc2[sub], lk[sub], w[sub]
        e = np.exp(beta[rs][:, None] * lc)
        s = e.sum(axis=1)
        mean = np.einsum("nk,nk->n", e, lc) / s
        var = np.einsum("nk,nk->n", e, lc2) / s - mean * mean
        if sub is None:
            log_s[:] = np.log(s)
        else:
            log_s[sub] = np.log(s)
        g = np.bincount(rs, weights=ws * (lks - mean), minlength=R)
        h = -np.bincount(rs, weights=ws * np.maximum(var, 0.0), minlength=R)
        return g, h

    beta = np.ones(R)
    at = np.ones(R)  # the β of each pair's last evaluation (where log_s holds)
    if calibrate:
        g, h = derivatives(beta, None)
        active = g < 0  # the log-probability still rises as β falls below 1
        # the bracket: g(hi) < 0, known at 1; g(lo) > 0 once known (lo = BETA_MIN until then)
        lo, hi = np.full(R, BETA_MIN), np.ones(R)
        g_lo, h_lo, g_hi, h_hi = np.ones(R), -np.ones(R), g.copy(), h.copy()
        lo_known = np.zeros(R, bool)
        tol = 1e-10
        for _ in range(200):
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                own = at - g / h  # Newton from the last evaluated point
                from_lo = lo - g_lo / h_lo
                from_hi = hi - g_hi / h_hi
                secant = lo + g_lo * (hi - lo) / (g_lo - g_hi)
            inside = (own >= lo) & (own <= hi) & (lo_known | (own > BETA_MIN))
            # converged where a Newton step from a point or a bracket end hardly moves it
            done = inside & (np.abs(own - at) <= tol * at)
            near_lo = lo_known & (from_lo >= lo) & (from_lo <= hi)
            near_lo &= np.abs(from_lo - lo) <= tol * lo
            near_hi = lo_known & (from_hi >= lo) & (from_hi <= hi)
            near_hi &= np.abs(from_hi - hi) <= tol * hi
            # a bracket narrower than the tolerance, where rounding in g sends the steps out
            narrow = lo_known & (hi - lo <= tol * lo)
            # otherwise Newton inside the bracket, the secant of its ends, or first the bound
            nxt = np.where(inside, own, np.where(lo_known, secant, BETA_MIN))
            nxt = np.where(near_hi, from_hi, np.where(near_lo, from_lo, nxt))
            nxt = np.where(narrow & ~(done | near_lo | near_hi), secant, nxt)
            done |= near_lo | near_hi | narrow
            beta = np.where(active & done, nxt, beta)
            active &= ~done
            if not active.any():
                break
            sub = None if active.all() else np.flatnonzero(active[r])
            g_new, h_new = derivatives(nxt, sub)
            g, h = np.where(active, g_new, g), np.where(active, h_new, h)
            at = np.where(active, nxt, at)
            bound = active & (nxt == BETA_MIN) & ~lo_known
            stop = bound & (g <= 0)  # still rising at the bound: T = 1 / BETA_MIN
            beta = np.where(stop, BETA_MIN, beta)
            active &= ~stop
            up = active & (g > 0)
            down = active & ~up
            lo, g_lo, h_lo = (np.where(up, v, o) for v, o in ((at, lo), (g, g_lo), (h, h_lo)))
            hi, g_hi, h_hi = (np.where(down, v, o) for v, o in ((at, hi), (g, g_hi), (h, h_hi)))
            lo_known |= up
    else:
        derivatives(beta, None)
    # the score at the last evaluated β where β moved by at most 1e-10 relative since (the
    # derivative is ~0 there, so the score differs by ~1e-20), else at β itself
    stale = np.abs(at - beta) > 1e-10 * beta
    if stale.any():
        derivatives(beta, np.flatnonzero(stale[r]))
        at = np.where(stale, beta, at)
    lp = at[r] * lk - log_s
    score = np.bincount(r, weights=w * lp, minlength=R) / np.where(Wr > 0, Wr, 1.0)
    return beta, score


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 300), st.integers(0, 2**32 - 1))
def test_row_sums_and_maxima_are_numpys_to_the_bit(K, seed):
    rng = np.random.default_rng(seed)
    a = np.exp(rng.normal(size=(64, K)) * rng.uniform(0.1, 30)) * rng.choice([-1.0, 1.0], (64, K))
    a[0] = -0.0  # the reduction starts from +0.0
    a[1, rng.integers(K)] = np.nan
    a[2, rng.integers(K)] = np.inf
    for got, want in ((_row_sums(a), a.sum(axis=1)), (_row_max(a), a.max(axis=1))):
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(np.signbit(got), np.signbit(want))


@pytest.mark.parametrize("d", [1, 2, 3])
def test_squared_norms_are_einsums_to_the_bit(d):
    rng = np.random.default_rng(d)
    z = rng.normal(size=(4, 8, 33, d)) * 10.0 ** rng.uniform(-160, 160, (4, 8, 33, 1))
    z[0, 0, 0] = -0.0
    z[1, 1, 1, 0], z[1, 1, 2, 0] = np.nan, np.inf
    np.testing.assert_array_equal(_squared_norms(z), np.einsum("ukmi,ukmi->ukm", z, z))


def _held_out(seed: int, R: int, per: int, K: int):
    """Log-likelihoods like cross-validation's: pairs of ``per`` rows, some nearly certain."""
    rng = np.random.default_rng(seed)
    r = np.repeat(np.arange(R), per)
    k = rng.integers(0, K, len(r))
    w = rng.uniform(0.2, 2.0, len(r)) if seed % 2 else np.ones(len(r))
    scale = rng.choice([0.05, 1.0, 5.0, 50.0, 1000.0], size=R)[r]
    L = rng.normal(size=(len(r), K)) * scale[:, None]
    L[np.arange(len(r)), k] += rng.normal(0.5, 1.0, len(r)) * scale
    return L, r, k, w, R


@pytest.mark.parametrize("seed", range(7))
def test_temperature_fit_is_the_previous_one_to_the_bit(seed):
    """Many pairs of many rows, so passes over every row (pairs already converged along at
    their last β) and passes over gathered rows both happen; the last case's passes span
    several blocks of rows."""
    R = 150 if seed < 6 else 2000  # 16,000 rows: two blocks
    case = _held_out(seed, R=R, per=int(8 + 5 * (seed % 6)), K=int(2 + seed % 7))
    for calibrate in (True, False):
        b_new, s_new = fit_temperature(*case, calibrate)
        b_old, s_old = _previous_fit_temperature(*case, calibrate)
        np.testing.assert_array_equal(b_new, b_old)
        np.testing.assert_array_equal(s_new, s_old)


def _stats_of(X, y, pairs, K):
    """(statistics (R, K, ...), features, pair rows, class indices, weights) as fit has them."""
    rows = np.unique(pairs, return_inverse=True)[1]
    classes = np.unique(y, return_inverse=True)[1]
    w = np.ones(len(X))
    grp = _Group(X.shape[1], K)
    grp.add_pairs([str(i) for i in range(rows.max() + 1)])
    add_rows(grp, rows, X, classes, w, 1.0)
    return {name: getattr(grp, name) for name in _STATS}, X, rows, classes, w


@pytest.mark.parametrize(
    ("d", "K", "density"), [(2, 8, "gaussian"), (3, 4, "student"), (1, 3, "gaussian")]
)
def test_cross_validation_is_the_previous_one_to_the_bit(d, K, density):
    """Every candidate's held-out log-likelihoods; also with a class that a fold empties."""
    rng = np.random.default_rng(d * 10 + K)
    R, per = 40, 7
    X = rng.normal(size=(R * K * per, d)) * 10.0 ** rng.uniform(-3, 3, d) + 5.0
    y = np.tile(np.repeat(np.arange(K), per), R)
    pairs = np.repeat(np.arange(R), K * per)
    X, y, pairs = X[3:], y[3:], pairs[3:]  # pair 0's class 0 has 4 trials: a fold holds two
    params = PairBeliefs(covariance="auto", density=density)
    labels = ("student", "student-diag") if density == "student" else CANDIDATES
    stats, Z, r, k, w = _stats_of(X, y, pairs, K)
    new = cross_validate(stats, Z, r, k, w, params, labels, 5)
    old = _previous_cross_validate(stats, Z, r, k, w, params, labels, 5)
    for lab in labels:
        np.testing.assert_array_equal(new[lab], old[lab])


def test_shared_estimates_are_each_estimate_to_the_bit():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(300, 3)) * [1.0, 1e4, 1e-3]
    y = rng.integers(0, 4, 300)
    pairs = rng.integers(0, 9, 300)
    stats, *_ = _stats_of(X, y, pairs, 4)
    args = [stats[name] for name in _STATS]
    for shrinkage in (None, 0.4):
        params = PairBeliefs(covariance="auto", shrinkage=shrinkage)
        labels = ("full", "diag", "pooled", "shrunk", "student", "student-diag")
        specs = [spec(params, lab) for lab in labels]
        for sp, got in zip(specs, estimate_each(specs, *args), strict=True):
            want = estimate(sp, *args)
            assert set(got) == set(want)
            for key in want:
                np.testing.assert_array_equal(got[key], want[key])
