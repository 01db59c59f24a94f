"""Class densities: the Normal-inverse-Wishart Student-t predictive and the log densities
(Gaussian, Student-t) from Cholesky factors (see :mod:`tacticli.beliefs`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from tacticli.errors import InputError

DENSITIES = ("gaussian", "student")
_LOG_2PI = float(np.log(2.0 * np.pi))


def student_predictive(params: Any, W, has, shift, delta, mean_t, M2, base, ridge):
    """(mean, shape, covariance, dof) of the NIW posterior predictive per (pair, class).

    Prior per pair: ``μ0`` = ``mean_t`` (R, d), ``κ0 = params.prior_kappa``, ``ν0 =
    params.prior_dof`` (default d + 2), ``Ψ0 = (ν0 - d - 1) base``.
    """
    d = delta.shape[-1]
    eye = np.eye(d)
    k0 = float(params.prior_kappa)
    nu0 = float(d + 2 if params.prior_dof is None else params.prior_dof)
    if nu0 <= d + 1:
        raise InputError(f"expected prior_dof > d + 1 = {d + 1}, got {nu0}", field="prior_dof")
    psi0 = (nu0 - d - 1) * base
    kn = k0 + W
    nun = nu0 + W
    xbar = np.where(has[..., None], shift + delta, mean_t[:, None, :])
    mu = (k0 * mean_t[:, None, :] + W[..., None] * xbar) / kn[..., None]
    dx = xbar - mean_t[:, None, :]
    psin = psi0[:, None] + M2 + (k0 * W / kn)[..., None, None] * dx[..., :, None] * dx[..., None, :]
    dof = nun - d + 1
    shape = psin * ((kn + 1.0) / (kn * dof))[..., None, None]
    if params.covariance == "diag":
        shape = shape * eye
    shape = shape + ridge
    return mu, shape, shape * (dof / (dof - 2.0))[..., None, None], dof


def factors(fac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(inverse Cholesky factor, log-determinant) of SPD matrices (..., d, d)."""
    L = np.linalg.cholesky(fac)
    linv = np.linalg.inv(L)
    logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(axis=-1)
    return linv, logdet


def log_density(maha: np.ndarray, logdet: np.ndarray, d: int, nu: np.ndarray | None) -> np.ndarray:
    """log density from squared Mahalanobis distances and log-determinants of the shape matrix:
    Gaussian when ``nu`` is None, else Student-t with ``nu`` degrees of freedom."""
    if nu is None:
        return -0.5 * (d * _LOG_2PI + logdet + maha)
    from scipy.special import gammaln  # on use: scipy.special costs `rank --help` 0.4 s

    return (
        gammaln(0.5 * (nu + d))
        - gammaln(0.5 * nu)
        - 0.5 * d * np.log(nu * np.pi)
        - 0.5 * logdet
        - 0.5 * (nu + d) * np.log1p(maha / nu)
    )
