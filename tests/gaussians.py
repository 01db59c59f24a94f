"""Independent references for the Bhattacharyya tests: random SPD matrices and a textbook loop."""

from __future__ import annotations

import numpy as np


def random_spd(rng: np.random.Generator, d: int, lead: tuple[int, ...] = ()) -> np.ndarray:
    """Random symmetric positive definite (*lead, d, d), eigenvalues bounded below by 0.05."""
    A = rng.normal(size=(*lead, d, d + 2))
    return A @ np.swapaxes(A, -1, -2) / (d + 2) + 0.05 * np.eye(d)


def bc_loop(mi, Si, mj, Sj) -> float:
    """Textbook formula with numpy's own slogdet and solve, one pair at a time."""
    Sb = 0.5 * (Si + Sj)
    dm = mi - mj
    db = dm @ np.linalg.solve(Sb, dm) / 8 + 0.5 * (
        np.linalg.slogdet(Sb)[1] - 0.5 * (np.linalg.slogdet(Si)[1] + np.linalg.slogdet(Sj)[1])
    )
    return float(np.exp(-db))


def information_gain_loop(beliefs, pairs, prior, rng, n_samples: int, return_error=False):
    """The information gain as tacticli computed it before issue 18, kept as the reference: one
    pair at a time, ``n_samples`` draws per class through ``beliefs.sample`` and every draw's
    posterior through ``beliefs.log_posterior``; H(prior) - Σ_k P_k mean H(P(· | x)).
    With ``return_error`` also its Monte Carlo standard error (from the per-class variances)."""
    from scipy.special import xlogy

    K = len(beliefs.classes_)
    p = np.full(K, 1.0 / K) if prior is None else np.asarray(prior, float)
    p = p / p.sum(axis=-1, keepdims=True)
    out = np.empty(len(pairs))
    se = np.empty(len(pairs))
    for i, pair in enumerate(pairs):
        pi = p if p.ndim == 1 else p[i]
        with np.errstate(divide="ignore"):
            log_prior = np.log(pi)
        x = beliefs.sample(pair, n_samples, rng)  # (K, n, d)
        # the fitted densities, without the calibration temperature: the information gain is
        # the mutual information of the density model (tacticli.explore)
        lp = beliefs.log_posterior(x.reshape(K * n_samples, -1), pair, log_prior, calibrated=False)
        h = -np.sum(xlogy(np.exp(lp), np.exp(lp)), axis=1).reshape(K, n_samples)
        out[i] = -np.sum(xlogy(pi, pi)) - np.sum(pi * h.mean(axis=1))
        se[i] = np.sqrt(np.sum(pi**2 * h.var(axis=1, ddof=1)) / n_samples)
    return (out, se) if return_error else out
