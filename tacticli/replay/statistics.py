"""Interval estimates and calibration metrics for replay and evaluation summaries.

Intervals: 95 % percentile bootstrap of the mean over seeds (``scipy.stats.bootstrap``, 9999
resamples, fixed seed); ratios of means use the paired bootstrap over seeds. Proportions (the
wrong-claim rate at the threshold): the 95 % exact (Clopper-Pearson) interval, as everywhere
in tacticli (tacticli.beliefs.calibration).

Calibration (DESIGN §5): of the claims at max posterior >= τ, the share that were wrong (a
calibrated model keeps it at or below 1 - τ); the expected calibration error over 10 bins of the
max posterior; the Brier score of the posterior vector.
"""

from __future__ import annotations

from typing import Any

import numpy as np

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
    from scipy import stats  # on use: 0.5 s of CPU that every replay/evaluate --help paid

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

    from scipy import stats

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
def claim_calibration(
    posteriors: Any, truth: Any, threshold: float = 0.98, bins: int = 10, claimed: Any = None
) -> dict[str, Any]:
    """Calibration of final posteriors (N, K) against true class indices (N,): the claims at
    max posterior >= ``threshold``, how many were wrong and the wrong-claim rate with its 95 %
    Clopper-Pearson interval; the expected calibration error (max posterior in ``bins`` bins,
    |accuracy - confidence| weighted by the bin's share); the Brier score (mean squared error of
    the posterior vector against the one-hot truth). ``claimed`` (N,) overrides which rows are
    claims (an identification claims when it stops at the threshold)."""
    from tacticli.beliefs.calibration import (
        brier_score,
        expected_calibration_error,
        wrong_claim_rate,
    )

    P = np.asarray(posteriors, dtype=float)
    y = np.asarray(truth, dtype=int)
    n = len(y)
    if n == 0:
        nan = float("nan")
        return {"claims": 0, "wrong_claims": 0, "wrong_claim_rate": nan, "wrong_claim_lo": nan,
                "wrong_claim_hi": nan, "ece": nan, "brier": nan}  # fmt: skip
    conf = P.max(axis=1)
    correct = P.argmax(axis=1) == y
    if claimed is not None:  # an identification claims when it stops at the threshold
        conf_claim = np.where(np.asarray(claimed, dtype=bool), 1.0, 0.0)
        w = wrong_claim_rate(conf_claim, correct, threshold=0.5)
    else:
        w = wrong_claim_rate(conf, correct, threshold=threshold)
    nan = float("nan")
    return {
        "threshold": float(threshold),
        "claims": w["claims"],
        "wrong_claims": w["wrong"],
        "wrong_claim_rate": nan if w["rate"] is None else w["rate"],
        "wrong_claim_lo": nan if w["ci_low"] is None else w["ci_low"],
        "wrong_claim_hi": nan if w["ci_high"] is None else w["ci_high"],
        "ece": expected_calibration_error(conf, correct, bins),
        "brier": brier_score(P, y),
    }
