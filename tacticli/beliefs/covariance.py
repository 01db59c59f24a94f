"""Covariance choices per (pair, class) from the sufficient statistics (:mod:`tacticli.beliefs`).

``full``, ``diag``, ``pooled`` (one per pair), ``shrunk`` (Ledoit-Wolf); fallbacks for classes
with one or no effective sample; the ridge. The Student-t predictive lives in
:mod:`tacticli.beliefs.densities`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tacticli.beliefs.densities import factors, student_predictive

COVARIANCES = ("full", "diag", "pooled", "shrunk")


def estimate(params: Any, n, W, W2, shift, S1, S2, T3, T4) -> dict[str, np.ndarray]:
    """Means, covariances and density factors for a batch of pairs (R, K, ...).

    ``params`` carries the model's parameters (``covariance``, ``shrinkage``, ``reg``,
    ``density``, ``prior_kappa``, ``prior_dof``), as :class:`~tacticli.beliefs.PairBeliefs` does.
    """
    R, K, d = S1.shape
    eye = np.eye(d)
    has = W > 0
    Wsafe = np.where(has, W, 1.0)
    delta = S1 / Wsafe[..., None]
    mean = np.where(has[..., None], shift + delta, 0.0)
    M2 = S2 - W[..., None, None] * delta[..., :, None] * delta[..., None, :]
    M2 = 0.5 * (M2 + np.swapaxes(M2, -1, -2))
    M2[~has] = 0.0
    denom = np.where(has, W - W2 / Wsafe, 0.0)
    valid = denom > 1e-12 * Wsafe  # at least two effective samples
    cov = np.where(valid[..., None, None], M2 / np.where(valid, denom, 1.0)[..., None, None], 0.0)

    # pooled within-class covariance per pair
    pden = np.where(valid, denom, 0.0).sum(axis=1)
    pooled_ok = pden > 0
    pooled = (
        np.where(valid[..., None, None], M2, 0.0).sum(axis=1)
        / np.where(pooled_ok, pden, 1.0)[:, None, None]
    )
    # total covariance per pair (classes merged), the broad fallback
    Wt = W.sum(axis=1)
    t_has = Wt > 0
    Wt_safe = np.where(t_has, Wt, 1.0)
    mean_t = (W[..., None] * mean).sum(axis=1) / Wt_safe[:, None]
    dm = np.where(has[..., None], mean - mean_t[:, None, :], 0.0)
    M2t = (M2 + W[..., None, None] * dm[..., :, None] * dm[..., None, :]).sum(axis=1)
    dent = np.where(t_has, Wt - W2.sum(axis=1) / Wt_safe, 0.0)
    total_ok = dent > 1e-12 * Wt_safe
    total = np.where(
        total_ok[:, None, None], M2t / np.where(total_ok, dent, 1.0)[:, None, None], eye
    )
    total = 0.5 * (total + np.swapaxes(total, -1, -2))
    base = np.where(pooled_ok[:, None, None], pooled, total)  # (R, d, d)
    scale = np.trace(total, axis1=-2, axis2=-1) / d
    scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
    ridge = (params.reg * scale)[:, None, None, None] * eye

    empty = ~has
    mean = np.where(empty[..., None], mean_t[:, None, :], mean)
    dof = np.full((R, K), np.inf)

    if params.density == "student":
        mean, fac, cov_out, dof = student_predictive(
            params, W, has, shift, delta, mean_t, M2, base, ridge
        )
    else:
        fallback = np.broadcast_to(base[:, None], cov.shape)
        if params.covariance == "pooled":
            c = np.broadcast_to(base[:, None], cov.shape).copy()
        else:
            c = np.where(valid[..., None, None], cov, fallback)
            if params.covariance == "diag":
                c = c * eye
            elif params.covariance == "shrunk":
                s = shrinkage(params.shrinkage, W, W2, delta, S2, T3, T4, M2, valid)
                mu_t = np.trace(c, axis1=-2, axis2=-1) / d
                c = np.where(
                    valid[..., None, None],
                    (1.0 - s)[..., None, None] * c + (s * mu_t)[..., None, None] * eye,
                    c,
                )
        c = np.where(empty[..., None, None], total[:, None], c)
        fac = c + ridge
        cov_out = fac
    linv, logdet = factors(fac)
    return {"means": mean, "covs": cov_out, "linv": linv, "logdet": logdet, "dof": dof}


def shrinkage(fixed: float | None, W, W2, delta, S2, T3, T4, M2, valid) -> np.ndarray:
    """Ledoit-Wolf intensity per (pair, class), weighted form of sklearn's estimator
    (``fixed``: a given intensity instead)."""
    if fixed is not None:
        return np.full(W.shape, float(fixed))
    d = delta.shape[-1]
    Wsafe = np.where(valid, W, 1.0)
    e = np.einsum("...i,...i->...", delta, delta)
    trS2 = np.trace(S2, axis1=-2, axis2=-1)
    # Σw|x-μ|⁴ from moments about the shift c, with δ = μ - c
    z4 = (
        T4
        - 4.0 * np.einsum("...i,...i->...", delta, T3)
        + 4.0 * np.einsum("...i,...ij,...j->...", delta, S2, delta)
        + 2.0 * e * trS2
        - 3.0 * W * e * e
    )
    S = M2 / Wsafe[..., None, None]  # weighted MLE covariance, as sklearn uses
    n_eff = np.where(valid, W * W / np.where(valid, W2, 1.0), 1.0)
    fro2 = np.einsum("...ij,...ij->...", S, S)
    mu = np.trace(S, axis1=-2, axis2=-1) / d
    beta = (z4 / Wsafe - fro2) / (d * n_eff)
    dlt = (fro2 - 2.0 * mu * np.trace(S, axis1=-2, axis2=-1) + d * mu * mu) / d
    beta = np.minimum(beta, dlt)
    s = np.where(dlt > 0, beta / np.where(dlt > 0, dlt, 1.0), 0.0)
    return np.where(valid, np.clip(s, 0.0, 1.0), 0.0)
