"""Class densities: the Normal-inverse-Wishart Student-t predictive and the log densities
(Gaussian, Student-t) from Cholesky factors (see :mod:`tacticli.beliefs`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from tacticli.choices import DENSITIES  # noqa: F401 (defined there, importable without numpy)
from tacticli.errors import InputError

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


def factors(fac: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(inverse Cholesky factor, log-determinant) of SPD matrices ``fac`` (..., d, d), factored
    in the units where each feature has variance 1 (``var`` (..., d) its variance): features
    whose units differ by 1e12 then factor as accurately as features in one unit."""
    sd = np.sqrt(var)
    inv = 1.0 / sd
    L = np.linalg.cholesky(fac * inv[..., :, None] * inv[..., None, :])
    linv = np.linalg.inv(L) * inv[..., None, :]
    logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(axis=-1)
    return linv, logdet + np.log(var).sum(axis=-1)


def log_density(maha: np.ndarray, logdet: np.ndarray, d: int, nu: np.ndarray | None) -> np.ndarray:
    """log density from squared Mahalanobis distances and log-determinants of the shape matrix:
    Gaussian where ``nu`` is None or infinite, else Student-t with ``nu`` degrees of freedom."""
    gauss = -0.5 * (d * _LOG_2PI + logdet + maha)
    if nu is None:
        return gauss
    finite = np.isfinite(nu)
    if not finite.any():
        return gauss
    from scipy.special import gammaln  # on use: scipy.special costs `rank --help` 0.4 s

    nu = np.where(finite, nu, 1.0)
    t = (
        gammaln(0.5 * (nu + d))
        - gammaln(0.5 * nu)
        - 0.5 * d * np.log(nu * np.pi)
        - 0.5 * logdet
        - 0.5 * (nu + d) * np.log1p(maha / nu)
    )
    return np.where(finite, t, gauss) if not finite.all() else t


def rows_log_density(
    Z: np.ndarray, rr: np.ndarray, der: Mapping[str, np.ndarray], chunk: int = 1 << 20
) -> np.ndarray:
    """(N, K) log densities of rows ``Z`` (N, d) under every class of their pair rows ``rr``
    (N,) of the derived densities ``der`` (means, linv, logdet, dof), ``chunk`` gathered factor
    entries at a time."""
    N, d = Z.shape
    K = der["logdet"].shape[1]
    out = np.empty((N, K))
    rows, inv, cnt = np.unique(rr, return_inverse=True, return_counts=True)
    if 8 * len(rows) <= N and len(rows) * int(cnt.max()) <= 2 * N:
        return _stacked_log_density(Z, rows, inv, cnt, der, chunk)
    if 8 * len(rows) <= N:  # many rows per pair, in uneven numbers: one product per pair
        order = np.argsort(inv, kind="stable")
        ends = np.cumsum(cnt)
        for j, r in enumerate(rows.tolist()):
            sel = order[ends[j] - cnt[j] : ends[j]]
            linv = der["linv"][r]  # (K, d, d)
            z = (
                np.matmul(linv, Z[sel].T)
                - np.einsum("kij,kj->ki", linv, der["means"][r])[..., None]
            )
            maha = np.einsum("kin,kin->nk", z, z)
            out[sel] = log_density(maha, der["logdet"][r][None], d, der["dof"][r][None])
        return out
    step = max(1, chunk // (K * d * d))  # rows per chunk of gathered factors
    for s0 in range(0, N, step):
        sl = slice(s0, s0 + step)
        r = rr[sl]
        diff = Z[sl, None, :] - der["means"][r]
        z = np.einsum("nkij,nkj->nki", der["linv"][r], diff)
        maha = np.einsum("nki,nki->nk", z, z)
        out[sl] = log_density(maha, der["logdet"][r], d, der["dof"][r])
    return out


def rows_log_densities(
    Z: np.ndarray,
    rr: np.ndarray,
    ders: Sequence[Mapping[str, np.ndarray]],
    into: Sequence[np.ndarray],
    at: np.ndarray,
    chunk: int = 1 << 20,
) -> None:
    """``into[i][at] =`` :func:`rows_log_density` of the same rows under each of ``ders``
    (candidate densities of the same pairs), the rows grouped and padded once for them all."""
    N = len(Z)
    rows, inv, cnt = np.unique(rr, return_inverse=True, return_counts=True)
    if not (8 * len(rows) <= N and len(rows) * int(cnt.max()) <= 2 * N):
        for der, out in zip(ders, into, strict=True):
            out[at] = rows_log_density(Z, rr, der, chunk)
        return
    layout = _pad(Z, rows, inv, cnt)
    for der, out in zip(ders, into, strict=True):
        _stacked_log_density(Z, rows, inv, cnt, der, chunk, layout, into=(out, at))


def _squared_norms(z: np.ndarray) -> np.ndarray:
    """``einsum("...i,...i->...", z, z)``. For d <= 2 by two squares and one sum: einsum adds
    its lanes of products to zeros, which for at most two terms gives exactly ``a² + b²``
    whatever its SIMD width, and its loop over two elements per output is slow."""
    d = z.shape[-1]
    if not 1 <= d <= 2:
        return np.einsum("...i,...i->...", z, z)
    with np.errstate(over="ignore", invalid="ignore"):  # einsum never warns either
        sq = z[..., 0] * z[..., 0]
        return sq + 0.0 if d == 1 else sq + z[..., 1] * z[..., 1]


def _pad(Z: np.ndarray, rows: np.ndarray, inv: np.ndarray, cnt: np.ndarray):
    """(order, pair of each sorted row, its slot, Zp (pairs, m, d)): rows padded per pair."""
    N, d = Z.shape
    order = np.argsort(inv, kind="stable")
    slot = np.arange(N) - np.repeat(np.cumsum(cnt) - cnt, cnt)  # place within its pair
    which = inv[order]
    Zp = np.zeros((len(rows), int(cnt.max()), d))
    Zp[which, slot] = Z[order]
    return order, which, slot, Zp


def _stacked_log_density(
    Z: np.ndarray,
    rows: np.ndarray,
    inv: np.ndarray,
    cnt: np.ndarray,
    der: Mapping[str, np.ndarray],
    chunk: int,
    layout: tuple | None = None,
    into: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray | None:
    """:func:`rows_log_density` for pair rows ``rows`` holding ``cnt`` rows each in similar
    numbers: the rows padded to one (pairs, m, d) stack (``layout``: :func:`_pad`'s, if made
    already), every pair's classes in one batched product, with no Python loop over pairs.
    ``into`` (out, at): written to ``out[at]`` instead of returned."""
    N, d = Z.shape
    K = der["logdet"].shape[1]
    order, which, slot, Zp = _pad(Z, rows, inv, cnt) if layout is None else layout
    U, m = Zp.shape[:2]
    out_p = np.empty((U, m, K))
    step = max(1, chunk // (K * m * d))  # pairs per chunk of (K, m, d) differences
    for s0 in range(0, U, step):
        rs = rows[s0 : s0 + step]
        # (u, K, m, d) differences; the means repeated along m first: a broadcast there leaves
        # numpy an inner loop of d elements, several times slower (the same numbers)
        means = np.repeat(der["means"][rs][:, :, None, :], m, axis=2)
        diff = np.subtract(Zp[s0 : s0 + step, None], means, out=means)
        z = np.matmul(diff, np.swapaxes(der["linv"][rs], -1, -2))
        maha = _squared_norms(z)
        ll = log_density(maha, der["logdet"][rs][..., None], d, der["dof"][rs][..., None])
        out_p[s0 : s0 + step] = np.swapaxes(ll, 1, 2)
    if into is not None:
        into[0][into[1][order]] = out_p[which, slot]
        return None
    out = np.empty((N, K))
    out[order] = out_p[which, slot]
    return out
