"""Covariance choices per (pair, class) from the sufficient statistics (:mod:`tacticli.beliefs`).

``full``, ``diag``, ``pooled`` (one per pair), ``shrunk`` (Ledoit-Wolf); fallbacks for classes
with one or no effective sample; the ridge. The Student-t predictive lives in
:mod:`tacticli.beliefs.densities`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from tacticli.beliefs.densities import factors, student_predictive
from tacticli.choices import COVARIANCES, DEFAULT_COVARIANCE  # noqa: F401 (importable without numpy)


def estimate(params: Any, n, W, W2, shift, S1, S2, Q3, Q4) -> dict[str, np.ndarray]:
    """Means, covariances and density factors for a batch of pairs (R, K, ...).

    ``params`` carries the model's parameters (``covariance``, ``shrinkage``, ``reg``,
    ``density``, ``prior_kappa``, ``prior_dof``), as :class:`~tacticli.beliefs.PairBeliefs` does.
    Every step is equivariant under a per-feature affine change of units: the ridge, the
    shrinkage target and the Cholesky factors work in the pair's standardised units (each feature
    divided by its own pooled within-class standard deviation).
    """
    return estimate_many([params], None, n, W, W2, shift, S1, S2, Q3, Q4)


def estimate_many(
    specs: Sequence[Any], which: np.ndarray | None, n, W, W2, shift, S1, S2, Q3, Q4
) -> dict[str, np.ndarray]:
    """:func:`estimate` with pair row i under ``specs[which[i]]`` (all under ``specs[0]`` if
    ``which`` is None): what every density shares (moments, pooled and total covariances, the
    pair's units) is computed once for the batch, each density's own step on its rows only, and
    one batched Cholesky factors them all. Every number is the one :func:`estimate` gives for
    that row alone (the steps never mix pair rows)."""
    args = _shared(n, W, W2, shift, S1, S2, Q3, Q4)
    R, K, d = S1.shape
    var = args[-1]
    if which is None or len(specs) == 1:
        means, fac, cov_out, dof = _density(specs[0], *args)
    else:
        # each density over every row (its steps are per row, so a row's numbers are those of
        # a batch of its own), kept on its rows: cheaper than cutting every input per density
        means, fac, cov_out = np.empty((R, K, d)), np.empty((R, K, d, d)), np.empty((R, K, d, d))
        dof = np.empty((R, K))
        for i, sp in enumerate(specs):
            rows = np.flatnonzero(which == i)
            if rows.size == 0:
                continue
            res = _density(sp, *args)
            for out, val in zip((means, fac, cov_out, dof), res, strict=True):
                out[rows] = val[rows]
    linv, logdet = factors(fac, var[:, None, :])
    return {"means": means, "covs": cov_out, "linv": linv, "logdet": logdet, "dof": dof}


def _shared(n, W, W2, shift, S1, S2, Q3, Q4) -> tuple:
    """What every density of a batch of pairs shares (moments, pooled and total covariances,
    the pair's units): the arguments of :func:`_density` after ``params``."""
    d = S1.shape[-1]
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
    # magnitude of the data behind the statistics: the shifts are class means of the first rows
    # added, so a downdate (cross-validation removes its test rows) cannot hide it
    size = np.maximum(np.square(mean_t), np.square(shift).max(axis=1))
    var = feature_variances(base, total, size)  # (R, d) the pair's units
    empty = ~has
    mean = np.where(empty[..., None], mean_t[:, None, :], mean)

    return (W, W2, has, valid, empty, shift, delta, S1, S2, Q3, Q4, M2, cov, mean, mean_t, base,
            total, var)  # fmt: skip


def estimate_each(specs: Sequence[Any], n, W, W2, shift, S1, S2, Q3, Q4) -> list[dict]:
    """:func:`estimate` of the same statistics under each of ``specs``, what they share computed
    once and every density factored in one batched Cholesky (per matrix, so the numbers are
    those of :func:`estimate`): cross-validation scores every candidate on each fold."""
    args = _shared(n, W, W2, shift, S1, S2, Q3, Q4)
    var = args[-1]
    res = [_density(sp, *args) for sp in specs]
    R = S1.shape[0]
    linv, logdet = factors(
        np.concatenate([fac for _, fac, _, _ in res]),
        np.concatenate([var[:, None, :]] * len(res)),
    )
    return [
        {
            "means": means,
            "covs": cov,
            "linv": linv[i * R : (i + 1) * R],
            "logdet": logdet[i * R : (i + 1) * R],
            "dof": dof,
        }
        for i, (means, _, cov, dof) in enumerate(res)
    ]


def _density(
    params, W, W2, has, valid, empty, shift, delta, S1, S2, Q3, Q4, M2, cov, mean, mean_t, base,
    total, var,
):  # fmt: skip
    """(means, factored matrix, covariance, dof) of one density for the rows given."""
    R, K, d = S1.shape
    eye = np.eye(d)
    ridge = params.reg * var[:, None, :, None] * eye
    dof = np.full((R, K), np.inf)
    if params.density == "student":
        return student_predictive(params, W, has, shift, delta, mean_t, M2, base, ridge)
    fallback = np.broadcast_to(base[:, None], cov.shape)
    if params.covariance == "pooled":
        c = np.broadcast_to(base[:, None], cov.shape).copy()
    else:
        c = np.where(valid[..., None, None], cov, fallback)
        if params.covariance == "diag":
            c = c * eye
        elif params.covariance == "shrunk":
            inv_sd = 1.0 / np.sqrt(var)[:, None, :]  # (R, 1, d)
            s = shrinkage(params.shrinkage, W, W2, delta, S2, S1, Q3, Q4, M2, valid, inv_sd)
            c_std = c * inv_sd[..., :, None] * inv_sd[..., None, :]
            mu_t = np.trace(c_std, axis1=-2, axis2=-1) / d
            target = mu_t[..., None, None] * (var[:, None, :, None] * eye)
            c = np.where(
                valid[..., None, None],
                (1.0 - s)[..., None, None] * c + s[..., None, None] * target,
                c,
            )
    c = np.where(empty[..., None, None], total[:, None], c)
    fac = c + ridge
    return mean, fac, fac, dof


def feature_variances(
    base: np.ndarray, total: np.ndarray, size: np.ndarray | None = None
) -> np.ndarray:
    """(R, d) the variance that sets each feature's units: the diagonal of ``base`` (the pooled
    within-class covariance, else the total), else of ``total`` (a feature constant within every
    class), else 1 for a feature constant in the whole pair (it separates nothing).

    "Constant" is relative to the feature's magnitude (``size`` (R, d), its squared scale): a
    variance below 1e-10 of ``size + total variance`` is rounding left by adding and removing
    rows (cross-validation left 9e-18 of a feature that is 0 in most trials), and dividing by
    its root turned the same rounding in its covariances into a matrix that is not positive
    definite."""
    v = np.diagonal(base, axis1=-2, axis2=-1)
    vt = np.diagonal(total, axis1=-2, axis2=-1)
    scale = np.abs(vt) if size is None else np.abs(vt) + size
    tiny = 1e-10 * scale
    v = np.where(np.isfinite(v) & (v > tiny), v, vt)
    return np.where(np.isfinite(v) & (v > tiny), v, 1.0)


def shrinkage(fixed: float | None, W, W2, delta, S2, S1, Q3, Q4, M2, valid, inv_sd) -> np.ndarray:
    """Ledoit-Wolf intensity per (pair, class), sklearn's estimator (weighted) applied to the
    features divided by their standard deviations ``1 / inv_sd`` (R, 1, d); ``fixed``: a given
    intensity instead."""
    if fixed is not None:
        return np.full(W.shape, float(fixed))
    d = delta.shape[-1]
    Wsafe = np.where(valid, W, 1.0)
    a = inv_sd * inv_sd  # (R, 1, d) 1 / variance
    # Σw (x_i-μ_i)²(x_j-μ_j)² from moments about the shift c, with δ = μ - c
    P = np.diagonal(S2, axis1=-2, axis2=-1)
    di, dj = delta[..., :, None], delta[..., None, :]
    Q = (
        Q4
        - 2.0 * Q3 * dj
        - 2.0 * np.swapaxes(Q3, -1, -2) * di
        + P[..., :, None] * dj * dj
        + P[..., None, :] * di * di
        + 4.0 * di * dj * S2
        - 2.0 * S1[..., :, None] * di * dj * dj
        - 2.0 * S1[..., None, :] * di * di * dj
        + W[..., None, None] * di * di * dj * dj
    )
    z4 = np.einsum("...i,...ij,...j->...", a, Q, a)
    S = M2 / Wsafe[..., None, None] * inv_sd[..., :, None] * inv_sd[..., None, :]
    n_eff = np.where(valid, W * W / np.where(valid, W2, 1.0), 1.0)
    fro2 = np.einsum("...ij,...ij->...", S, S)
    tr = np.trace(S, axis1=-2, axis2=-1)
    mu = tr / d
    beta = (z4 / Wsafe - fro2) / (d * n_eff)
    dlt = (fro2 - 2.0 * mu * tr + d * mu * mu) / d
    beta = np.minimum(beta, dlt)
    s = np.where(dlt > 0, beta / np.where(dlt > 0, dlt, 1.0), 0.0)
    return np.where(valid, np.clip(s, 0.0, 1.0), 0.0)
