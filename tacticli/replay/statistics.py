"""Interval estimates and calibration metrics for replay and evaluation summaries.

Intervals: 95 % percentile bootstrap of the mean over seeds (``scipy.stats.bootstrap``, 9999
resamples, fixed seed); ratios of means use the paired bootstrap over seeds. Proportions (the
wrong-claim rate at the threshold): the 95 % Wilson score interval.

Calibration (DESIGN §5): of the claims at max posterior >= τ, the share that were wrong (a
calibrated model keeps it at or below 1 - τ); the expected calibration error over 10 bins of the
max posterior; the Brier score of the posterior vector.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import stats

from tacticli.errors import InputError


def mean_interval(
    values: Any, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(mean, low, high): percentile bootstrap interval of the mean (NaNs dropped)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan"), float("nan")
    m = float(v.mean())
    if v.size == 1 or np.all(v == v[0]):
        return m, m, m
    res = stats.bootstrap(
        (v,),
        np.mean,
        confidence_level=confidence,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return m, float(res.confidence_interval.low), float(res.confidence_interval.high)


def ratio_interval(
    num: Any, den: Any, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(mean(num)/mean(den), low, high): paired percentile bootstrap over seeds."""
    a, b = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if a.shape != b.shape:
        raise InputError(
            f"paired values need equal lengths, got {a.shape} and {b.shape}", field="seeds"
        )
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    if a.size == 0 or b.mean() == 0:
        return float("nan"), float("nan"), float("nan")
    r = float(a.mean() / b.mean())
    if a.size == 1 or (np.all(a == a[0]) and np.all(b == b[0])):
        return r, r, r

    def stat(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(x, axis=axis) / np.mean(y, axis=axis)

    res = stats.bootstrap(
        (a, b),
        stat,
        paired=True,
        confidence_level=confidence,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return r, float(res.confidence_interval.low), float(res.confidence_interval.high)


# ---------------------------------------------------------------------------------- calibration
def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float, float]:
    """(k/n, low, high): Wilson score interval of a binomial proportion (NaN if n = 0)."""
    if n <= 0:
        return float("nan"), float("nan"), float("nan")
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return float(p), float(max(0.0, mid - half)), float(min(1.0, mid + half))


def claim_calibration(
    posteriors: Any, truth: Any, threshold: float = 0.98, bins: int = 10, claimed: Any = None
) -> dict[str, Any]:
    """Calibration of final posteriors (N, K) against true class indices (N,): the claims at
    max posterior >= ``threshold``, how many were wrong and the wrong-claim rate with its 95 %
    Wilson interval; the expected calibration error (max posterior in ``bins`` equal-width bins,
    |accuracy - confidence| weighted by the bin's share); the Brier score (mean squared error of
    the posterior vector against the one-hot truth). ``claimed`` (N,) overrides which rows are
    claims (an identification claims when it stops at the threshold)."""
    P = np.asarray(posteriors, dtype=float)
    y = np.asarray(truth, dtype=int)
    n = len(y)
    if n == 0:
        nan = float("nan")
        return {"claims": 0, "wrong_claims": 0, "wrong_claim_rate": nan, "wrong_claim_lo": nan,
                "wrong_claim_hi": nan, "ece": nan, "brier": nan}  # fmt: skip
    conf = P.max(axis=1)
    correct = P.argmax(axis=1) == y
    claimed = conf >= threshold if claimed is None else np.asarray(claimed, dtype=bool)
    wrong = int(np.sum(claimed & ~correct))
    rate, lo, hi = wilson_interval(wrong, int(claimed.sum()))
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.digitize(conf, edges[1:-1], right=True), 0, bins - 1)
    ece = 0.0
    for b in range(bins):
        m = which == b
        if m.any():
            ece += m.mean() * abs(correct[m].mean() - conf[m].mean())
    onehot = np.zeros_like(P)
    onehot[np.arange(n), y] = 1.0
    return {
        "claims": int(claimed.sum()),
        "wrong_claims": wrong,
        "wrong_claim_rate": rate,
        "wrong_claim_lo": lo,
        "wrong_claim_hi": hi,
        "ece": float(ece),
        "brier": float(np.mean(np.sum((P - onehot) ** 2, axis=1))),
    }
