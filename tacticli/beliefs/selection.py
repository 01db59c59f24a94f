"""Per-pair choice of the density (``covariance="auto"``) and its calibration temperature.

Both are fitted on the training trials of the pair only, by stratified k-fold cross-validation
within each class: trial j of class k (ranked by its features, so that the order of the rows
does not matter) goes to fold ``j mod F``. For each fold
the pair's sufficient statistics lose that fold's trials (an exact downdate), every candidate
density is estimated from what is left, and the held-out trials are scored under every class.
That gives, per candidate, cross-validated log-likelihoods ``L`` (N, K) of the training trials.

Temperature. The posterior a candidate would claim for a held-out trial is ``softmax(β L_n)``;
``β = 1/T`` is chosen per pair by maximising the weighted cross-validated log-probability of the
true classes, ``Σ_n w_n log softmax(β L_n)[y_n]`` (concave in β), over β in [1e-3, 1]: the
temperature only ever softens (T ≥ 1), since a model fitted on (F-1)/F of the trials cannot
show that the full model could be sharper. ``calibration="none"`` keeps β = 1.

Score and choice. A candidate's score is that mean log-probability of the true class per trial
at its own β (the cross-validated log-loss of the calibrated posterior, negated); ``auto`` picks
the best score, ties going to the simpler model (pooled, shrunk, diag, student, full).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tacticli.beliefs.covariance import estimate_each
from tacticli.beliefs.densities import rows_log_densities
from tacticli.beliefs.statistics import _STATS, _Group, add_rows
from tacticli.choices import CALIBRATIONS  # noqa: F401 (defined there, importable without numpy)

CANDIDATES = ("full", "diag", "pooled", "shrunk", "student")
STUDENT_CANDIDATES = ("student", "student-diag")
_PREFERENCE = ("pooled", "shrunk", "diag", "student-diag", "student", "full")
_SPEC = {
    "full": ("full", "gaussian"),
    "diag": ("diag", "gaussian"),
    "pooled": ("pooled", "gaussian"),
    "shrunk": ("shrunk", "gaussian"),
    "student": ("full", "student"),
    "student-diag": ("diag", "student"),
}
BETA_MIN = 1e-3


@dataclass(frozen=True)
class Spec:
    """One concrete density: what :func:`tacticli.beliefs.covariance.estimate` reads."""

    covariance: str
    density: str
    shrinkage: float | None
    reg: float
    prior_kappa: float
    prior_dof: float | None


def label_of(covariance: str, density: str) -> str:
    """The candidate name of a concrete (covariance, density)."""
    if density == "student":
        return "student" if covariance == "full" else "student-diag"
    return covariance


def spec(params: Any, label: str) -> Spec:
    cov, dens = _SPEC[label]
    return Spec(cov, dens, params.shrinkage, params.reg, params.prior_kappa, params.prior_dof)


def candidates(params: Any) -> tuple[str, ...]:
    """The candidates ``params`` allow: all for ``auto``, else the one it names."""
    if params.covariance == "auto":
        return STUDENT_CANDIDATES if params.density == "student" else CANDIDATES
    return (label_of(params.covariance, params.density),)


def fold_ids(r: np.ndarray, k: np.ndarray, n_folds: int, Z: np.ndarray | None = None) -> np.ndarray:
    """(N,) fold of each trial: its rank within its (pair row ``r``, class ``k``), mod
    ``n_folds``; ranked by the trial's features ``Z`` (N, d) when given (lexicographically), so
    the folds, hence the choice and the temperature, do not depend on the order of the rows."""
    key = r.astype(np.int64) * (int(k.max(initial=0)) + 1) + k
    order = np.argsort(key, kind="stable") if Z is None else np.lexsort((*Z.T[::-1], key))
    ks = key[order]
    start = np.r_[0, np.flatnonzero(np.diff(ks)) + 1]
    rank = np.arange(len(ks)) - np.repeat(start, np.diff(np.r_[start, len(ks)]))
    out = np.empty(len(key), np.int64)
    out[order] = rank % n_folds
    return out


def cross_validate(
    stats: dict[str, np.ndarray],
    Z: np.ndarray,
    r: np.ndarray,
    k: np.ndarray,
    w: np.ndarray,
    params: Any,
    labels: tuple[str, ...],
    n_folds: int,
) -> dict[str, np.ndarray]:
    """Cross-validated log-likelihoods ``{label: (N, K)}`` of trials ``Z`` (N, d).

    ``stats``: the statistics of R pairs (arrays (R, K, ...)) that include exactly these trials;
    ``r`` (N,) a trial's pair row, ``k`` its class index, ``w`` its weight.
    """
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
        ests = estimate_each([spec(params, lab) for lab in labels], *args)
        rows_log_densities(Z[te], r[te], ests, [out[lab] for lab in labels], te)
    return out


def fit_temperature(
    L: np.ndarray, r: np.ndarray, k: np.ndarray, w: np.ndarray, R: int, calibrate: bool
) -> tuple[np.ndarray, np.ndarray]:
    """(β (R,), score (R,)): per pair row the inverse temperature in [BETA_MIN, 1] maximising
    ``Σ w log softmax(β L)[k]`` over its trials, and that maximum per unit weight.

    Safeguarded Newton on every pair row at once: the objective is concave in β, so each
    evaluation's sign of the derivative narrows a bracket, and a Newton step that would leave
    it becomes a bisection (in log β). One pass over the rows of the pairs still moving gives
    both derivatives; the bound β = BETA_MIN is evaluated only where the steps head for it.
    """
    N = len(L)
    Wr = np.bincount(r, weights=w, minlength=R)
    if N == 0:
        return np.ones(R), np.zeros(R)
    # softmax(βL) = softmax(β(L - max L)) for β > 0: shifted once, each pass needs no max
    Lc = L - _row_max(L)[:, None]
    Lc2 = Lc * Lc
    lk = Lc[np.arange(N), k]
    log_s = np.empty(N)  # log Σ_k exp(β Lc) of each row at its pair's last evaluated β
    # passes go through the rows in blocks whose (B, K) arrays stay in cache from the exponent
    # to the sums (each row's numbers are its own: the blocks change none of them)
    B = 8192
    E, mean, var = np.empty((min(N, B), L.shape[1])), np.empty(N), np.empty(N)

    def derivatives(beta: np.ndarray, sub: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """First and second derivative in β of each pair row's Σ w log softmax(βL)[k] (rows
        ``sub`` only, all if None); d/dβ = L_k - E_p[L], d²/dβ² = -Var_p[L] <= 0. Each row's
        numbers depend on its own β only: a pair not in ``sub`` may be evaluated along (at the
        β of its last evaluation, which gives its log_s again) where that is cheaper than
        gathering the rows of the others."""
        n = N if sub is None else len(sub)
        rs = r if sub is None else r[sub]
        b_rows = beta[rs]
        for b0 in range(0, n, B):
            b1 = min(n, b0 + B)
            if sub is None:
                lc, lc2 = Lc[b0:b1], Lc2[b0:b1]
            else:
                idx = sub[b0:b1]
                lc, lc2 = Lc[idx], Lc2[idx]
            e = E[: b1 - b0]
            np.multiply(lc, b_rows[b0:b1, None], out=e)
            np.exp(e, out=e)
            s = _row_sums(e)
            mn = mean[b0:b1]
            np.divide(np.einsum("nk,nk->n", e, lc, out=mn), s, out=mn)
            vr = var[b0:b1]
            np.einsum("nk,nk->n", e, lc2, out=vr)
            vr /= s
            vr -= mn * mn
            if sub is None:
                np.log(s, out=log_s[b0:b1])
            else:
                log_s[idx] = np.log(s)
        lks, ws = (lk, w) if sub is None else (lk[sub], w[sub])
        g = np.bincount(rs, weights=ws * (lks - mean[:n]), minlength=R)
        h = -np.bincount(rs, weights=ws * np.maximum(var[:n], 0.0), minlength=R)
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
            moving = active[r]
            n_moving = int(np.count_nonzero(moving))
            # most rows still moving: every row, the others at their last β (no gathering)
            sub = None if 2 * n_moving > N else np.flatnonzero(moving)
            g_new, h_new = derivatives(np.where(active, nxt, at) if sub is None else nxt, sub)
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


def _row_max(a: np.ndarray) -> np.ndarray:
    """``a.max(axis=1)`` of ``a`` (N, K) by K column maxima (a reduction along a short last
    axis runs its loop once per row); NaN propagates as there."""
    m = a[:, 0].copy()
    for j in range(1, a.shape[1]):
        np.maximum(m, a[:, j], out=m)
    return m


def _row_sums(a: np.ndarray) -> np.ndarray:
    """``a.sum(axis=1)`` of ``a`` (N, K), the same numbers by column additions: numpy sums a
    row pairwise (fewer than 8 terms in order; up to 128 in 8 interleaved partial sums added
    as a tree; more halved at a multiple of 8), and a reduction along a short last axis runs
    its loop once per row, several times slower than these K additions of columns."""
    return _pairwise(a, 0, a.shape[1]) + 0.0  # the reduction starts from +0.0


def _pairwise(a: np.ndarray, lo: int, n: int) -> np.ndarray:
    if n < 8:
        res = a[:, lo] + 0.0
        for i in range(1, n):
            res += a[:, lo + i]
        return res
    if n <= 128:
        r = [a[:, lo + j] for j in range(8)]
        i = 8
        while i < n - n % 8:
            r = [r[j] + a[:, lo + i + j] for j in range(8)]
            i += 8
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for j in range(i, n):
            res += a[:, lo + j]
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise(a, lo, n2) + _pairwise(a, lo + n2, n - n2)


def select(
    stats: dict[str, np.ndarray],
    Z: np.ndarray,
    r: np.ndarray,
    k: np.ndarray,
    w: np.ndarray,
    params: Any,
) -> tuple[list[str], np.ndarray, list[dict[str, float]]]:
    """Per pair row: (chosen label, β, {label: score}) from its training trials (module doc)."""
    R = stats["S1"].shape[0]
    labels = candidates(params)
    calibrate = params.calibration == "temperature"
    if len(labels) == 1 and not calibrate:
        return [labels[0]] * R, np.ones(R), [{} for _ in range(R)]
    L = cross_validate(stats, Z, r, k, w, params, labels, int(params.cv_folds))
    fitted = {lab: fit_temperature(L[lab], r, k, w, R, calibrate) for lab in labels}
    order = [lab for lab in _PREFERENCE if lab in labels]
    scores = np.stack([fitted[lab][1] for lab in order])  # (C, R)
    best = np.argmax(scores, axis=0)  # first maximum: the simpler model on ties
    chosen = [order[int(i)] for i in best]
    beta = np.asarray([fitted[c][0][j] for j, c in enumerate(chosen)])
    table = [{lab: float(fitted[lab][1][j]) for lab in labels} for j in range(R)]
    return chosen, beta, table
