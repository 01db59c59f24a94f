"""Calibration metrics of posterior claims, reported wherever accuracy is (pure functions).

A claim is the most probable class of a posterior; it is confident at threshold τ when its
probability is >= τ. A calibrated belief's confident claims are wrong at most 1 - τ of the time.

- ``wrong_claim_rate``: the fraction of confident claims that are wrong, with the exact
  (Clopper-Pearson) 95 % interval of a binomial proportion.
- ``reliability``: claims binned by confidence into ``n_bins`` equal-width bins on [0, 1],
  closed on the right as ``sklearn.calibration.calibration_curve`` bins them (the first bin
  also holds 0): per bin the mean confidence, the accuracy and the count.
- ``expected_calibration_error``: Σ_b (n_b / N) |accuracy_b - confidence_b| over those bins.
- ``brier_score``: mean over trials of Σ_k (p_k - [k = truth])² (0 perfect, 2 worst).
"""

from __future__ import annotations

from typing import Any

import numpy as np

DEFAULT_THRESHOLD = 0.98


def _conf_correct(confidence: Any, correct: Any) -> tuple[np.ndarray, np.ndarray]:
    c = np.asarray(confidence, dtype=float).reshape(-1)
    ok = np.asarray(correct, dtype=bool).reshape(-1)
    if c.shape != ok.shape:
        raise ValueError(f"confidence {c.shape} and correct {ok.shape} differ")
    return c, ok


def wrong_claim_rate(
    confidence: Any, correct: Any, threshold: float = DEFAULT_THRESHOLD, level: float = 0.95
) -> dict[str, Any]:
    """``{threshold, claims, wrong, rate, ci_low, ci_high}`` of the claims at ``confidence >=
    threshold``; ``rate`` and the interval are None without a confident claim."""
    from scipy.stats import binomtest  # on use: scipy.stats is slow to import

    c, ok = _conf_correct(confidence, correct)
    claim = c >= threshold
    n, wrong = int(claim.sum()), int((claim & ~ok).sum())
    out: dict[str, Any] = {"threshold": float(threshold), "claims": n, "wrong": wrong}
    if n == 0:
        return {**out, "rate": None, "ci_low": None, "ci_high": None}
    ci = binomtest(wrong, n).proportion_ci(confidence_level=level, method="exact")
    return {**out, "rate": wrong / n, "ci_low": float(ci.low), "ci_high": float(ci.high)}


def reliability(confidence: Any, correct: Any, n_bins: int = 10) -> dict[str, list]:
    """Per non-empty bin: ``confidence`` (mean), ``accuracy``, ``count`` and the bin ``edges``."""
    c, ok = _conf_correct(confidence, correct)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    b = np.searchsorted(edges[1:-1], c, side="left")
    cnt = np.bincount(b, minlength=n_bins)
    keep = cnt > 0
    conf = np.bincount(b, weights=c, minlength=n_bins)[keep] / cnt[keep]
    acc = np.bincount(b, weights=ok.astype(float), minlength=n_bins)[keep] / cnt[keep]
    lo = edges[:-1][keep]
    return {
        "confidence": conf.tolist(),
        "accuracy": acc.tolist(),
        "count": cnt[keep].tolist(),
        "bin_low": lo.tolist(),
        "bin_high": (lo + 1.0 / n_bins).tolist(),
    }


def expected_calibration_error(confidence: Any, correct: Any, n_bins: int = 10) -> float | None:
    """Top-label ECE over ``n_bins`` equal-width confidence bins (None for no trial)."""
    r = reliability(confidence, correct, n_bins)
    n = sum(r["count"])
    if n == 0:
        return None
    gaps = np.abs(np.asarray(r["accuracy"]) - np.asarray(r["confidence"]))
    return float(np.sum(np.asarray(r["count"]) * gaps) / n)


def brier_score(posterior: Any, truth: Any) -> float | None:
    """Multi-class Brier score of ``posterior`` (N, K) against class indices ``truth`` (N,)."""
    P = np.asarray(posterior, dtype=float)
    t = np.asarray(truth, dtype=int).reshape(-1)
    if P.ndim != 2 or P.shape[0] != t.shape[0]:
        raise ValueError(f"posterior {P.shape} and truth {t.shape} do not match")
    if len(t) == 0:
        return None
    onehot = np.zeros_like(P)
    onehot[np.arange(len(t)), t] = 1.0
    return float(np.mean(np.sum((P - onehot) ** 2, axis=1)))


def calibration_summary(
    confidence: Any,
    correct: Any,
    *,
    posterior: Any | None = None,
    truth: Any | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    n_bins: int = 10,
) -> dict[str, Any]:
    """Everything reported beside an accuracy: ``n``, ``accuracy``, the wrong-claim rate at
    ``threshold`` (``claims``, ``wrong_claims``, ``wrong_claim_rate`` with its 95 %
    Clopper-Pearson interval ``wrong_claim_lo``, ``wrong_claim_hi``), ``ece``, ``brier``
    (None without the full ``posterior`` and ``truth``) and the ``reliability`` bins."""
    c, ok = _conf_correct(confidence, correct)
    w = wrong_claim_rate(c, ok, threshold)
    return {
        "n": len(c),
        "accuracy": float(ok.mean()) if len(c) else None,
        "threshold": w["threshold"],
        "claims": w["claims"],
        "wrong_claims": w["wrong"],
        "wrong_claim_rate": w["rate"],
        "wrong_claim_lo": w["ci_low"],
        "wrong_claim_hi": w["ci_high"],
        "ece": expected_calibration_error(c, ok, n_bins),
        "brier": None if posterior is None or truth is None else brier_score(posterior, truth),
        "reliability": reliability(c, ok, n_bins),
    }


def format_rate(summary: dict[str, Any]) -> str:
    """'1.2 % [0.3, 4.1] of 250' for tables: the wrong-claim rate at the threshold with its CI."""
    rate = summary.get("wrong_claim_rate")
    if not summary.get("claims") or rate is None or rate != rate:  # none, or NaN: no claim
        return f"no claim >= {summary.get('threshold', DEFAULT_THRESHOLD):g}"
    return (
        f"{100 * rate:.1f} % "
        f"[{100 * summary['wrong_claim_lo']:.1f}, {100 * summary['wrong_claim_hi']:.1f}] "
        f"of {summary['claims']}"
    )
