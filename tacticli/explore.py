"""Bhattacharyya confusion, benefits, exploration policies (DESIGN §5; Scimeca eq. 7-10, Xu eq. 8).

Functions on arrays (all vectorised, leading axes broadcast):

- :func:`bhattacharyya_coefficient` ``(mean_i (..., d), cov_i (..., d, d), mean_j, cov_j)``
  ``-> (...)``.
- :func:`confusion_matrix` ``(means (..., K, d), covs (..., K, d, d)) -> (..., K, K)``, Ψ / C.
- :func:`unbiased_benefit` ``(confusion (..., K, K), prior (K,) | (..., K)) -> (...)``,
  B̂ in [1/K, 1].
- :func:`biased_benefit` ``(b_hat, n_sampled) -> B = 1 - (1 - B̂)^(1/n)``; n = 0 gives 1.
- :func:`predicted_uncertainty` ``(confusion, prior) -> U`` (Xu eq. 8, literally); U = 1 - B̂.
- :func:`benefit_per_second` ``(b_hat, prior, durations_s)``: benefit above an uninformative
  movement (B̂ = Σ P²) per second of robot time.

On beliefs (:class:`tacticli.beliefs.PairBeliefs`):

- :func:`expected_information_gain` ``(beliefs, pairs, prior, rng, n_samples) -> (P,)`` nats.
- :func:`rank` ``(beliefs, prior, n_sampled, durations_s) -> list[RankedPair]``, best first.
- :func:`choose_pair` ``(policy, ranking, rng=..., iteration=..., order=...) -> pair id`` for the
  policies in :data:`POLICIES`.

Bhattacharyya coefficient, with Σ̄ = (Σ_i + Σ_j)/2 and Δ = μ_i - μ_j::

    BC = exp(-[Δᵀ Σ̄⁻¹ Δ / 8 + ½ ln(det Σ̄ / √(det Σ_i det Σ_j))])

In 1-D this is √(2σ_iσ_j/(σ_i²+σ_j²)) · exp(-Δ²/(4(σ_i²+σ_j²))) with σ a standard deviation.
Scimeca's eq. 8 writes variances where σ belongs (and their public code sums per-dimension terms
instead of multiplying them); :func:`scimeca_eq8` reproduces the printed formula only so the tests
can show it differs. For Student-t beliefs the confusion uses the moment-matched Gaussian.

Implementation: covariances are first scaled per pair and dimension (BC is invariant under a
common linear map), then every class pair's Σ_i + Σ_j is factorised by a symmetric Gaussian
elimination written over the batch axis ("structure of arrays"), about 3x faster than batched
LAPACK calls on many tiny matrices. Diagonal covariances (their own pivots: the product of 1-D
terms) and a covariance shared by all classes of a pair (pooled: only the Mahalanobis term) take
cheaper exact paths. Time grows as P K² d³ for full covariances, P K² d for diagonal ones.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from tacticli import _infogain, _kernels
from tacticli.errors import InputError

if TYPE_CHECKING:
    from tacticli.beliefs import PairBeliefs

POLICIES = ("bayes", "systematic", "random", "infogain", "per_second")
_CHUNK = 16384  # class-pair matrices per elimination pass; keeps the working set in cache


# ---------------------------------------------------------------------- linear algebra core
@functools.lru_cache(maxsize=64)
def _triu(K: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(K, 1)


@functools.lru_cache(maxsize=32)
def _offdiag(d: int) -> np.ndarray:
    return ~np.eye(d, dtype=bool).ravel()


@functools.lru_cache(maxsize=32)
def _packed(d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Column-major packed lower triangle: rows, cols and the offset of each column."""
    rows, cols = [], []
    for j in range(d):
        for i in range(j, d):
            rows.append(i)
            cols.append(j)
    off = np.concatenate([[0], np.cumsum(np.arange(d, 0, -1))[:-1]])
    return np.asarray(rows), np.asarray(cols), off


def _eliminate(
    M: np.ndarray, d: int, v: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Symmetric elimination (LDLᵀ) of packed SPD matrices ``M`` (T, B), in place.

    Returns the pivots (d, B) (their product is det M) and, if ``v`` (d, B) is given, the
    quadratic form vᵀ M⁻¹ v (B,) (``v`` is overwritten).
    """
    _, _, off = _packed(d)
    with np.errstate(divide="ignore", invalid="ignore"):  # a non-PD pivot is reported by the caller
        return _eliminate_loop(M, d, v, off)


def _eliminate_loop(
    M: np.ndarray, d: int, v: np.ndarray | None, off: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    piv = np.empty((d, M.shape[1]))
    quad = None if v is None else np.zeros(M.shape[1])
    for j in range(d):
        oj = off[j]
        p = M[oj]
        piv[j] = p
        inv = 1.0 / p
        col = M[oj + 1 : oj + d - j]
        if v is not None:
            g = v[j] * inv
            quad += v[j] * g
            if j + 1 < d:
                v[j + 1 :] -= col * g
        if j + 1 < d:
            f = col * inv
            for c in range(j + 1, d):
                oc = off[c]
                M[oc : oc + d - c] -= f[c - j - 1 :] * col[c - j - 1]
    return piv, quad


def _logdet(piv: np.ndarray) -> np.ndarray:
    """log det from pivots (d, B); one log per matrix unless the product leaves float range."""
    det = np.prod(piv, axis=0)
    good = (det > 1e-280) & (det < 1e280)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.log(det)
        if not good.all():
            out[~good] = np.log(piv[:, ~good]).sum(axis=0)
    return out


def _check_pd(piv: np.ndarray, what: str) -> None:
    if not (piv > 0).all():
        raise InputError("covariance matrices must be symmetric positive definite", field=what)


def _as_cov(cov: np.ndarray) -> np.ndarray:
    cov = np.asarray(cov, dtype=float)
    if cov.ndim < 2 or cov.shape[-1] != cov.shape[-2]:
        raise InputError(f"expected (..., d, d) covariances, got shape {cov.shape}", field="cov")
    return cov


def bhattacharyya_coefficient(mean_i: Any, cov_i: Any, mean_j: Any, cov_j: Any) -> np.ndarray:
    """Bhattacharyya coefficient ∫√(p_i p_j) of two Gaussians; leading axes broadcast.

    ``mean_*`` (..., d), ``cov_*`` (..., d, d) symmetric positive definite. Returns (...) in (0, 1].
    """
    mean_i, mean_j = np.asarray(mean_i, float), np.asarray(mean_j, float)
    cov_i, cov_j = _as_cov(cov_i), _as_cov(cov_j)
    d = cov_i.shape[-1]
    lead = np.broadcast_shapes(
        mean_i.shape[:-1], mean_j.shape[:-1], cov_i.shape[:-2], cov_j.shape[:-2]
    )
    mi = np.broadcast_to(mean_i, (*lead, d)).reshape(-1, d)
    mj = np.broadcast_to(mean_j, (*lead, d)).reshape(-1, d)
    si = np.broadcast_to(cov_i, (*lead, d, d)).reshape(-1, d, d)
    sj = np.broadcast_to(cov_j, (*lead, d, d)).reshape(-1, d, d)
    out = np.empty(mi.shape[0])
    rows, cols, _ = _packed(d)
    for s in range(0, mi.shape[0], _CHUNK):
        sl = slice(s, s + _CHUNK)
        # scale each dimension by the mean of the two variances: BC is invariant, dets stay O(1)
        sc = np.sqrt(
            0.5
            * (np.diagonal(si[sl], axis1=-2, axis2=-1) + np.diagonal(sj[sl], axis1=-2, axis2=-1))
        )
        if not np.all(sc > 0):
            raise InputError("covariance matrices must be symmetric positive definite", field="cov")
        outer = sc[:, rows] * sc[:, cols]
        pi = np.ascontiguousarray((si[sl][:, rows, cols] / outer).T)
        pj = np.ascontiguousarray((sj[sl][:, rows, cols] / outer).T)
        pbar = 0.5 * (pi + pj)
        dv = np.ascontiguousarray(((mi[sl] - mj[sl]) / sc).T)
        piv_i, _ = _eliminate(pi, d)
        piv_j, _ = _eliminate(pj, d)
        piv_b, quad = _eliminate(pbar, d, dv)
        for piv, what in ((piv_i, "cov_i"), (piv_j, "cov_j")):
            _check_pd(piv, what)
        db = 0.125 * quad + 0.5 * _logdet(piv_b) - 0.25 * (_logdet(piv_i) + _logdet(piv_j))
        out[sl] = np.exp(-np.maximum(db, 0.0))
    return out.reshape(lead)


def confusion_matrix(means: Any, covs: Any) -> np.ndarray:
    """Bhattacharyya confusion Ψ (..., K, K) of K Gaussian classes per leading index (per pair).

    ``means`` (..., K, d), ``covs`` (..., K, d, d). Symmetric, unit diagonal, entries in (0, 1].
    """
    means = np.asarray(means, dtype=float)
    covs = _as_cov(covs)
    if means.ndim < 2 or covs.shape[:-1] != means.shape:
        raise InputError(
            f"expected means (..., K, d) and covs (..., K, d, d), got {means.shape}, {covs.shape}",
            field="covs",
        )
    lead, (K, d) = means.shape[:-2], means.shape[-2:]
    P = int(np.prod(lead))  # not reshape(-1, ...): that cannot tell P when K or d is 0
    m = means.reshape(P, K, d)
    S = covs.reshape(P, K, d, d)
    out = np.empty((P, K, K))
    if P == 0 or K == 0:
        return out.reshape(*lead, K, K)
    var = np.diagonal(S, axis1=-2, axis2=-1)  # (P, K, d)
    if not np.all(var > 0):
        raise InputError("covariance matrices must be symmetric positive definite", field="covs")
    # the cheap exact paths are detected on the raw covariances (a per-pair scale keeps both);
    # one entry rules most pairs out before the full comparison
    off_zero = np.ones(P, dtype=bool)
    if d > 1:
        cand = np.flatnonzero(~np.any(S[:, :, 1, 0], axis=1))
        off_zero[:] = False
        if cand.size:
            mask = _offdiag(d).reshape(d, d)
            off_zero[cand] = ~np.any((S[cand] != 0.0) & mask, axis=(1, 2, 3))
    shared = np.zeros(P, dtype=bool)
    if K > 1:
        cand = np.flatnonzero(~off_zero & np.all(S[:, 1] == S[:, 0], axis=(1, 2)))
        if cand.size:
            shared[cand] = np.all(S[cand, :1] == S[cand], axis=(1, 2, 3))
    # per pair and dimension scale; BC is invariant under this common map
    sc = np.sqrt(var.mean(axis=1))  # (P, d)
    if not (off_zero.any() or shared.any()):  # the common case, in as few numpy calls as can be
        return _confusion_full(m, S, sc).reshape(*lead, K, K)
    for kind, sel in (
        ("diag", off_zero),
        ("shared", shared),
        ("full", ~shared & ~off_zero),
    ):
        idx = np.flatnonzero(sel)
        if idx.size == 0:
            continue
        if kind == "shared":
            step = max(1, (1 << 20) // (K * K))
            for s in range(0, idx.size, step):
                ii = idx[s : s + step]
                out[ii] = _confusion_shared(m[ii], S[ii, 0])
            continue
        every = idx.size == P  # the common case: views instead of copies
        ix = slice(None) if every else idx
        scale = sc[ix]
        if kind == "diag":
            res = None
            if _kernels.wanted(idx.size * K * (K - 1) // 2, d, diag=True):
                res = _kernels.confusion(m[ix], S[ix], diag=True)
            if res is None:
                mi = m[ix] / scale[:, None, :]
                res = _confusion_pairs(mi, var[ix] / (scale * scale)[:, None, :], True)
        else:
            res = _confusion_full(m[ix], S[ix], scale)
        if every:
            return res.reshape(*lead, K, K)
        out[idx] = res
    return out.reshape(*lead, K, K)


def _confusion_shared(m: np.ndarray, S: np.ndarray) -> np.ndarray:
    """One covariance S (P, d, d) shared by all classes: only the Mahalanobis term remains."""
    K = m.shape[1]
    L = np.linalg.cholesky(S)
    m = m - m.mean(axis=1, keepdims=True)
    w = np.linalg.solve(L, np.swapaxes(m, 1, 2))  # whitened means (P, d, K), one solve per pair
    sq = np.einsum("pdk,pdk->pk", w, w)
    d2 = np.maximum(sq[:, :, None] + sq[:, None, :] - 2.0 * (np.swapaxes(w, 1, 2) @ w), 0.0)
    C = np.exp(-0.125 * d2)
    C[:, np.arange(K), np.arange(K)] = 1.0
    return C


def _confusion_full(m: np.ndarray, S: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Full covariances (unscaled): the compiled kernel for large problems when numba is there
    (it needs no rescaling unless a determinant leaves float range), else numpy's path."""
    P, K, d = m.shape
    if _kernels.wanted(P * K * (K - 1) // 2, d):
        C = _kernels.confusion(m, S)
        if C is not None:
            return C
    mi = m / scale[:, None, :]
    Si = S / (scale[:, None, :, None] * scale[:, None, None, :])
    if d == 2:
        return _confusion_2d(mi, Si)
    return _confusion_pairs(mi, Si, False)


def _confusion_2d(m: np.ndarray, S: np.ndarray) -> np.ndarray:
    """2-D closed form (Scimeca's PCA-2D beliefs): det and inverse of 2x2 sums written out."""
    P, K, _ = m.shape
    iu, ju = _triu(K)
    # a, b, c of [[a, b], [b, c]], b from the lower triangle like every other path
    abc = S.reshape(P, K, 4)[:, :, [0, 2, 3]].transpose(2, 0, 1)
    own = abc[0] * abc[2] - abc[1] * abc[1]
    _check_pd(own, "covs")
    A, B, Cc = abc[:, :, iu] + abc[:, :, ju]
    v0, v1 = (m[:, iu] - m[:, ju]).transpose(2, 0, 1)
    det = A * Cc - B * B
    quad = (Cc * v0 * v0 - 2.0 * B * v0 * v1 + A * v1 * v1) / det
    db = 0.25 * quad + 0.5 * np.log(0.25 * det / np.sqrt(own[:, iu] * own[:, ju]))
    bc = np.minimum(np.exp(-np.maximum(db, 0.0)), 1.0)
    out = np.empty((P, K, K))
    out[:, iu, ju] = bc
    out[:, ju, iu] = bc
    out[:, np.arange(K), np.arange(K)] = 1.0
    return out


def _confusion_pairs(m: np.ndarray, S: np.ndarray, diag: bool) -> np.ndarray:
    """Every class pair's Bhattacharyya coefficient, batched over pairs; (P, K, K).

    ``S`` is (P, K, d, d), or (P, K, d) variances when ``diag``. With A = Σ_i + Σ_j = 2 Σ̄:
    Δᵀ Σ̄⁻¹ Δ / 8 = Δᵀ A⁻¹ Δ / 4 and ln det Σ̄ = ln det A - d ln 2. A general A is factorised
    by :func:`_eliminate`; a diagonal one is its own pivots.
    """
    P, K, d = m.shape
    if diag:
        rows = cols = np.arange(d)
    else:
        rows, cols, _ = _packed(d)
    T = len(rows)
    iu, ju = _triu(K)
    n = len(iu)
    Ct = np.empty((K, K, P))  # pair axis last so every write below is contiguous
    Ct[np.arange(K), np.arange(K)] = 1.0
    dlog2 = d * np.log(2.0)
    for p0 in range(0, P, _CHUNK):
        ps = slice(p0, min(P, p0 + _CHUNK))
        Pc = ps.stop - ps.start
        # batch axis last and contiguous: (entry, class, pair)
        Sp = S[ps].transpose(2, 1, 0) if diag else S[ps][:, :, rows, cols].transpose(2, 1, 0)
        Sp = np.ascontiguousarray(Sp)
        mt = np.ascontiguousarray(m[ps].transpose(2, 1, 0))
        if diag:
            piv_k = Sp.reshape(T, K * Pc)
        else:
            piv_k, _ = _eliminate(Sp.reshape(T, K * Pc).copy(), d)
        _check_pd(piv_k, "covs")
        ld = _logdet(piv_k).reshape(K, Pc)
        if n * Pc <= _CHUNK:  # few pairs: every class pair in one batch
            blocks: list[tuple[Any, Any]] = [(iu, ju)]
        else:  # class i against a run of classes j > i, formed by slicing
            step = max(1, _CHUNK // Pc)
            blocks = [
                (i, slice(j0, min(K, j0 + step)))
                for i in range(K - 1)
                for j0 in range(i + 1, K, step)
            ]
        for bi, bj in blocks:
            if isinstance(bj, slice):
                A = np.add(Sp[:, bi : bi + 1], Sp[:, bj])
                dv = np.subtract(mt[:, bi : bi + 1], mt[:, bj])
            else:
                A = np.add(Sp[:, bi], Sp[:, bj])
                dv = np.subtract(mt[:, bi], mt[:, bj])
            nb = A.shape[1]
            A = A.reshape(T, nb * Pc)
            dv = dv.reshape(d, nb * Pc)
            if diag:
                piv_b = A
                quad = np.einsum("ib,ib->b", dv / A, dv)
            else:
                piv_b, quad = _eliminate(A, d, dv)
            db = (0.25 * quad + 0.5 * (_logdet(piv_b) - dlog2)).reshape(nb, Pc)
            db -= 0.25 * (ld[bi] + ld[bj])
            bc = np.minimum(np.exp(-np.maximum(db, 0.0)), 1.0)
            Ct[bi, bj, ps] = bc
            Ct[bj, bi, ps] = bc
    return Ct.transpose(2, 0, 1)


def scimeca_eq8(mean_i: Any, var_i: Any, mean_j: Any, var_j: Any) -> np.ndarray:
    """Scimeca 2020 eq. 8 exactly as printed (variances where σ belongs), per dimension.

    Not a Bhattacharyya coefficient: kept only to document the misprint (see the tests).
    """
    vi, vj = np.asarray(var_i, float), np.asarray(var_j, float)
    dm = np.asarray(mean_i, float) - np.asarray(mean_j, float)
    return np.sqrt(2.0 * vi * vj / (vi + vj)) * np.exp(-(dm**2) / (4.0 * vi + 4.0 * vj))


# ---------------------------------------------------------------------- benefits
def _as_prior(prior: Any, K: int, lead: tuple[int, ...] = ()) -> np.ndarray:
    if prior is None:
        return np.full(K, 1.0 / K)
    p = np.asarray(prior, dtype=float)
    if p.shape[-1:] != (K,):
        raise InputError(f"expected a prior over {K} classes, got shape {p.shape}", field="prior")
    if not np.all(np.isfinite(p) & (p >= 0)):
        raise InputError("prior probabilities must be finite and >= 0", field="prior")
    tot = p.sum(axis=-1, keepdims=True)
    if not np.all(tot > 0):
        raise InputError("prior probabilities must not all be zero", field="prior")
    return p / tot


def unbiased_benefit(confusion: Any, prior: Any | None = None) -> np.ndarray:
    """Scimeca eq. 9: B̂ = Σ_k P_k² / Σ_s Ψ_ks P_s, for confusion (..., K, K); in [1/K, 1].

    ``prior`` (K,) or (..., K), normalised; default uniform. Classes with P_k = 0 add nothing.
    """
    C = np.asarray(confusion, dtype=float)
    return _b_hat(C, _as_prior(prior, C.shape[-1]))


def _b_hat(C: np.ndarray, p: np.ndarray, denom: np.ndarray | None = None) -> np.ndarray:
    if denom is None:
        denom = np.einsum("...ks,...s->...k", C, p)
    num = p * p + np.zeros_like(denom)
    terms = np.divide(num, denom, out=np.zeros(denom.shape), where=num > 0)
    return terms.sum(axis=-1)


def _scores(C: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B̂, U) from one pass: eq. 9's denominator Σ_s Ψ_ks P_s is Xu's total Σ_k C_ik P_k."""
    total = C @ p if p.ndim == 1 else np.einsum("...ks,...s->...k", C, p)
    return _b_hat(C, p, total), _uncertainty(C, p, total)


def biased_benefit(b_hat: Any, n_sampled: Any) -> np.ndarray:
    """Scimeca eq. 10: B = 1 - (1 - B̂)^(1/n), n = times the pair was already sampled.

    n = 0 (never sampled) gives B = 1, the limit n → 0⁺, so every pair is tried before any is
    repeated. n must be >= 0.
    """
    b = np.asarray(b_hat, dtype=float)
    n = np.asarray(n_sampled, dtype=float)
    if not (n >= 0).all() or not np.isfinite(n).all():  # (methods: cheaper than np.all here)
        raise InputError("sample counts must be finite and >= 0", field="n_sampled")
    base = np.clip(1.0 - b, 0.0, 1.0)
    if (n == 1.0).all():  # the default: B = B̂ (x ** 1 is exact, so this is the same number)
        return np.broadcast_to(1.0 - base, np.broadcast_shapes(b.shape, n.shape)).copy()
    with np.errstate(divide="ignore"):
        expo = np.where(n > 0, 1.0 / np.where(n > 0, n, 1.0), np.inf)
    return np.where(n > 0, 1.0 - base**expo, 1.0)


def predicted_uncertainty(confusion: Any, prior: Any | None = None) -> np.ndarray:
    """Xu 2013 eq. 8: U = Σ_i P_i Σ_{j≠i} C_ij P_j / Σ_k C_ik P_k; equals 1 - B̂ when C_ii = 1."""
    C = np.asarray(confusion, dtype=float)
    return _uncertainty(C, _as_prior(prior, C.shape[-1]))


def _uncertainty(C: np.ndarray, p: np.ndarray, total: np.ndarray | None = None) -> np.ndarray:
    if total is None:
        total = np.einsum("...ik,...k->...i", C, p)
    own = np.diagonal(C, axis1=-2, axis2=-1) * p
    ratio = np.divide(total - own, total, out=np.zeros(total.shape), where=total > 0)
    return np.sum(p * ratio, axis=-1)


def benefit_per_second(b_hat: Any, prior: Any, durations_s: Any) -> np.ndarray:
    """(B̂ - Σ P²) / duration: benefit above an uninformative movement per second of robot time."""
    b = np.asarray(b_hat, dtype=float)
    dur = np.asarray(durations_s, dtype=float)
    if not np.all(np.isfinite(dur) & (dur > 0)):
        raise InputError("movement durations must be finite and > 0 seconds", field="durations_s")
    p = np.asarray(prior, dtype=float)
    p = p / p.sum(axis=-1, keepdims=True)
    return (b - np.sum(p * p, axis=-1)) / dur


def expected_information_gain(
    beliefs: PairBeliefs,
    pairs: str | Sequence[str] | None = None,
    prior: Any | None = None,
    rng: np.random.Generator | None = None,
    n_samples: int = 256,
    *,
    method: str = "auto",
    skip_tol: float = 1e-4,
    return_error: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Mutual information I(class; x) in nats of one trial under each pair: the information gain
    a movement is expected to bring (for ``rank``, the replays and the live loop).

    ``beliefs`` fitted :class:`~tacticli.beliefs.PairBeliefs`; ``pairs`` one id, several, or None
    (all ``beliefs.pairs_``); ``prior`` (K,) or (len(pairs), K) over ``beliefs.classes_`` (the
    current posterior; default uniform); ``rng`` seeds the ``n_samples`` Monte Carlo draws per
    class (same generator state, same result); ``method`` "auto" (Gauss-Hermite quadrature where
    the problem has at most 2 effective dimensions and Gaussian densities and the rule costs at
    most 2 ``n_samples`` draws per class, else Monte Carlo),
    "mc" or "quadrature"; classes whose prior mass δ keeps h2(δ) + δ ln K <= ``skip_tol`` nats
    are skipped (a hard bound on the error this adds). Returns (len(pairs),) nats, and with
    ``return_error`` also (len(pairs),) errors: the Monte Carlo standard error or the quadrature
    error estimate, plus the skipping bound. Method and bounds: :mod:`tacticli._infogain`.
    Batched over pairs, classes and draws; about K² n r operations for pooled beliefs, K² n d²/2
    otherwise.
    """
    if method not in _infogain.METHODS:
        raise InputError(f"expected one of {_infogain.METHODS}, got {method!r}", field="method")
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise InputError(f"expected an integer >= 1, got {n_samples!r}", field="n_samples")
    if not (np.isfinite(skip_tol) and 0.0 <= skip_tol < 1.0):
        raise InputError(f"expected a value in [0, 1), got {skip_tol!r}", field="skip_tol")
    if rng is None and method == "mc":
        raise InputError("pass a numpy.random.Generator for the Monte Carlo draws", field="rng")
    all_pairs = list(beliefs.pairs_)
    if pairs is None:
        pairs = all_pairs
    elif isinstance(pairs, str):
        pairs = [pairs]
    pairs = [str(p) for p in pairs]
    unknown = sorted(set(pairs) - set(all_pairs))
    if unknown:
        raise InputError(f"unknown pair(s) {unknown}", field="pairs")
    K = len(beliefs.classes_)
    p = _as_prior(prior, K)
    if p.ndim == 2 and p.shape[0] != len(pairs):
        raise InputError(
            f"expected a ({len(pairs)}, {K}) prior, one row per pair, got {p.shape}", field="prior"
        )
    rows = np.broadcast_to(p, (len(pairs), K))
    out = np.zeros(len(pairs))
    err = np.zeros(len(pairs))
    at: dict[str, list[int]] = {}
    for i, name in enumerate(pairs):
        at.setdefault(name, []).append(i)
    for g in beliefs.groups(copy=False):
        sel = [(r, i) for r, name in enumerate(g.pairs) for i in at.get(name, ())]
        if not sel:
            continue
        gr, dest = (np.asarray(v) for v in zip(*sel, strict=True))
        ix = slice(None) if np.array_equal(gr, np.arange(len(g.pairs))) else gr
        ig, e, _ = _infogain.information_gain(
            g.means[ix],
            g.linv[ix],
            g.logdet[ix],
            g.dof[ix],
            rows[dest],
            n_samples=int(n_samples),
            rng=rng,
            method=method,
            skip_tol=float(skip_tol),
        )
        out[dest], err[dest] = ig, e
    return (out, err) if return_error else out


# ---------------------------------------------------------------------- ranking and policies
@dataclass(frozen=True, slots=True)
class RankedPair:
    """One pair's scores: ``b_hat`` (eq. 9), ``b_biased`` (eq. 10), ``u`` (Xu eq. 8) = 1 - b_hat,
    ``n`` times sampled, ``info_gain`` nats (or None), ``per_second`` (benefit above an
    uninformative movement per second, or None), ``duration_s`` (or None), ``confusion`` (K, K).
    """

    pair: str
    b_hat: float
    b_biased: float
    u: float
    n: float
    confusion: np.ndarray
    info_gain: float | None = None
    per_second: float | None = None
    duration_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "pair": self.pair,
            "b_hat": self.b_hat,
            "b_biased": self.b_biased,
            "u": self.u,
            "n": self.n,
            "info_gain": self.info_gain,
            "per_second": self.per_second,
            "duration_s": self.duration_s,
            "confusion": self.confusion.tolist(),
        }


def _per_pair(
    value: Any, pairs: Sequence[str], all_pairs: Sequence[str], default: float | None, field: str
) -> np.ndarray | None:
    if value is None:
        return None if default is None else np.full(len(pairs), float(default))
    if isinstance(value, Mapping):
        missing = [p for p in pairs if p not in value]
        if missing:
            raise InputError(f"no value for pair(s) {missing}", field=field)
        return np.asarray([float(value[p]) for p in pairs])
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(len(pairs), float(arr))
    if arr.shape != (len(all_pairs),):
        raise InputError(
            f"expected ({len(all_pairs)},) values aligned with beliefs.pairs_, got {arr.shape}",
            field=field,
        )
    pos = {p: i for i, p in enumerate(all_pairs)}
    return arr[[pos[p] for p in pairs]]


def rank(
    beliefs: PairBeliefs,
    prior: Any | None = None,
    n_sampled: Any | None = None,
    durations_s: Any | None = None,
    *,
    pairs: Sequence[str] | None = None,
    rng: np.random.Generator | None = None,
    n_info_samples: int = 0,
) -> list[RankedPair]:
    """Score every pair of ``beliefs`` and sort best first (biased benefit, then B̂, then name).

    ``prior``: None (uniform), (K,) over ``beliefs.classes_``, (P, K) per pair aligned with
    ``beliefs.pairs_``, or a mapping class -> probability (Xu: pass the current posterior).
    ``n_sampled``: mapping pair -> n, (P,) aligned with ``pairs_``, or None (n = 1, so B = B̂).
    ``durations_s``: mapping pair -> seconds or (P,) (fills ``per_second``).
    ``rng`` with ``n_info_samples > 0``: also estimates ``info_gain`` (Monte Carlo).
    """
    all_pairs = list(beliefs.pairs_)
    classes = list(beliefs.classes_)
    K = len(classes)
    chosen = all_pairs if pairs is None else [str(p) for p in pairs]
    unknown = sorted(set(chosen) - set(all_pairs))
    if unknown:
        raise InputError(f"unknown pair(s) {unknown}", field="pairs")
    if len(set(chosen)) != len(chosen):
        twice = sorted({p for p in chosen if chosen.count(p) > 1})
        raise InputError(f"pair(s) {twice} given more than once", field="pairs")
    if isinstance(prior, Mapping):
        extra = sorted(set(map(str, prior)) - set(map(str, classes)))
        if extra:
            raise InputError(f"prior names unknown classes {extra}", field="prior")
        prior = np.asarray([float(prior.get(c, prior.get(str(c), 0.0))) for c in classes])
    pr = _as_prior(prior, K)
    pos = {p: i for i, p in enumerate(all_pairs)}
    if pr.ndim == 2 and pr.shape[0] != len(all_pairs):
        raise InputError(
            f"expected a ({len(all_pairs)}, {K}) prior aligned with pairs_, got {pr.shape}",
            field="prior",
        )

    at = {p: i for i, p in enumerate(chosen)}
    conf: list[np.ndarray] = [np.empty(0)] * len(chosen)
    b_hat = np.empty(len(chosen))
    uu = np.empty(len(chosen))
    for g in beliefs.groups(copy=False):
        rows = [r for r, p in enumerate(g.pairs) if p in at]
        if not rows:
            continue
        sel = slice(None) if len(rows) == len(g.pairs) else rows
        C = confusion_matrix(g.means[sel], g.covariances[sel])
        gp = pr if pr.ndim == 1 else pr[g.index[rows]]
        dest = [at[g.pairs[r]] for r in rows]
        b_hat[dest], uu[dest] = _scores(C, gp)
        for i, k in enumerate(dest):
            conf[k] = C[i]
    n = _per_pair(n_sampled, chosen, all_pairs, 1.0, "n_sampled")
    b_biased = biased_benefit(b_hat, n)
    dur = _per_pair(durations_s, chosen, all_pairs, None, "durations_s")
    per_s = None
    if dur is not None:
        prior_rows = pr if pr.ndim == 1 else pr[[pos[p] for p in chosen]]
        per_s = benefit_per_second(b_hat, prior_rows, dur)
    ig = None
    if rng is not None and n_info_samples > 0:
        rows_prior = pr if pr.ndim == 1 else pr[[pos[p] for p in chosen]]
        ig = expected_information_gain(beliefs, chosen, rows_prior, rng, n_info_samples)
    # best biased benefit first, then B̂, then the pair's name (np.lexsort: last key is primary)
    order = np.lexsort((np.asarray(chosen), -b_hat, -b_biased)).tolist()
    none = [None] * len(chosen)
    bh, bb, un, nn = b_hat.tolist(), b_biased.tolist(), uu.tolist(), n.tolist()
    igl = none if ig is None else ig.tolist()
    psl = none if per_s is None else per_s.tolist()
    dul = none if dur is None else dur.tolist()
    return [
        RankedPair(
            pair=chosen[i],
            b_hat=bh[i],
            b_biased=bb[i],
            u=un[i],
            n=nn[i],
            confusion=conf[i],
            info_gain=igl[i],
            per_second=psl[i],
            duration_s=dul[i],
        )
        for i in order
    ]


def choose_pair(
    policy: str,
    ranking: Sequence[RankedPair] | None = None,
    *,
    rng: np.random.Generator | None = None,
    iteration: int = 0,
    order: Sequence[str] | None = None,
) -> str:
    """The pair a policy picks next.

    - ``bayes``: max biased benefit (``ranking[0]``; rank with ``n_sampled``).
    - ``systematic``: ``order[iteration % len(order)]`` (a fixed sweep; default sorted pair ids).
    - ``random``: uniform over ``order`` or the ranked pairs, drawn with ``rng``.
    - ``infogain``: max ``info_gain`` (rank with ``rng`` and ``n_info_samples``).
    - ``per_second``: max ``per_second`` (rank with ``durations_s``).
    Ties go to the earlier entry of ``ranking``.
    """
    if policy not in POLICIES:
        raise InputError(f"expected one of {POLICIES}, got {policy!r}", field="policy")
    if policy in ("systematic", "random"):
        cands = list(order) if order is not None else sorted(r.pair for r in ranking or ())
        if not cands:
            raise InputError("no pairs to choose from", field="order")
        if policy == "systematic":
            return cands[iteration % len(cands)]
        if rng is None:
            raise InputError("the random policy needs a numpy.random.Generator", field="rng")
        return cands[int(rng.integers(len(cands)))]
    if not ranking:
        raise InputError(f"the {policy} policy needs a non-empty ranking", field="ranking")
    if policy == "bayes":
        return ranking[0].pair
    attr = "info_gain" if policy == "infogain" else "per_second"
    vals = [getattr(r, attr) for r in ranking]
    if any(v is None for v in vals):
        need = "rng and n_info_samples" if policy == "infogain" else "durations_s"
        raise InputError(
            f"the {policy} policy needs a ranking computed with {need}", field="ranking"
        )
    return ranking[int(np.argmax(vals))].pair
