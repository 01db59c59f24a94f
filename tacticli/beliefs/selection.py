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

from tacticli.beliefs.covariance import estimate
from tacticli.beliefs.densities import rows_log_density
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
        for lab in labels:
            est = estimate(spec(params, lab), *args)
            out[lab][te] = rows_log_density(Z[te], r[te], est)
    return out


def fit_temperature(
    L: np.ndarray, r: np.ndarray, k: np.ndarray, w: np.ndarray, R: int, calibrate: bool
) -> tuple[np.ndarray, np.ndarray]:
    """(β (R,), score (R,)): per pair row the inverse temperature in [BETA_MIN, 1] maximising
    ``Σ w log softmax(β L)[k]`` over its trials, and that maximum per unit weight."""
    from scipy.special import log_softmax  # on use: scipy.special is slow to import

    N = len(L)
    rows = np.arange(N)
    Wr = np.bincount(r, weights=w, minlength=R)

    def derivatives(beta_rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First and second derivative in β of each row's Σ w log softmax(βL)[k]; one
        softmax pass gives both (d/dβ = L_k - E_p[L], d²/dβ² = -Var_p[L] <= 0: concave)."""
        p = np.exp(log_softmax(beta_rows[:, None] * L, axis=1))
        mean = np.einsum("nk,nk->n", p, L)
        var = np.einsum("nk,nk->n", p, L * L) - mean * mean
        g = np.bincount(r, weights=w * (L[rows, k] - mean), minlength=R)
        h = -np.bincount(r, weights=w * np.maximum(var, 0.0), minlength=R)
        return g, h

    beta = np.ones(R)
    if calibrate and N:
        g, h = derivatives(beta[r])
        soften = g < 0  # the log-probability still rises as β falls below 1
        lo, hi = np.full(R, BETA_MIN), np.ones(R)
        g_lo, _ = derivatives(lo[r])
        at_bound = soften & (g_lo <= 0)  # still rising at the bound: T = 1 / BETA_MIN
        active = soften & ~at_bound
        beta = np.where(at_bound, BETA_MIN, 1.0)
        # Bisection in log β narrows each bracket to a factor of ~1.0017 (12 steps), then
        # Newton on the concave objective, kept inside the bracket (bisection where a step
        # would leave it), finishes to 1e-10 in a few passes: ~16 softmax passes, not 64.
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
