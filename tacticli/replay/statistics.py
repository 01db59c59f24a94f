"""Interval estimates for replay summaries.

Intervals: 95 % percentile bootstrap of the mean over seeds (``scipy.stats.bootstrap``, 9999
resamples, fixed seed); ratios of means use the paired bootstrap over seeds.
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
