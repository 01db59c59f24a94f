"""Expected information gain of one trial, batched over pairs, classes and draws (issue 18).

For a prior P over K classes with class densities p_k (the beliefs' own Gaussian or Student-t
densities, from the same inverse Cholesky factors and log-determinants the posterior uses)::

    I(class; x) = H(P) - Σ_j P_j E_{x ~ p_j}[H(P(· | x))]            (nats)

in the posterior-entropy form: every integrand lies in [0, ln K] and whatever moves all log
densities alike cancels. :func:`information_gain` works on one stacked group of pairs (arrays
(P, K, ...)); :func:`tacticli.explore.expected_information_gain` is the public entry point.

**Class skipping.** The smallest-mass classes are dropped while their total mass δ keeps
``h2(δ) + δ ln K <= skip_tol`` (h2 the binary entropy) and the rest are renormalised. With B the
event "the class is one of the m dropped", the chain rule I = I(B; x) + (1-δ) I' + δ I(class;
x | B) and 0 <= I(B; x) <= h2(δ), 0 <= I(class; x | B) <= ln m, 0 <= I' <= ln(K-m) give
``-δ ln(K-m) <= I - I' <= h2(δ) + δ ln m``, so ``|I - I'| <= h2(δ) + δ ln K``: a hard bound, not
an estimate, reported in the error.

**Shared covariance** (pooled beliefs, Gaussian): whitened by the shared factor, class k's
log-posterior logit for x = μ_j + L ε is ``c_k·(c_j + ξ) - |c_k|²/2 + ln P_k``, with c the
whitened means in an orthonormal basis of their centred span (r = min(d, K-1) dimensions) and ξ
standard normal in r dimensions: the noise orthogonal to that span moves every logit alike.
Exact in distribution; the cost is K² n r instead of K² n d².

**Otherwise** x = μ_j + L_j ε (divided by √(χ²_ν/ν) for Student-t), and the squared Mahalanobis
distances to every class come from one matrix product on packed quadratic features
``[u_a u_b]_{a<=b}`` (u = x minus the pair's centre), or two for diagonal covariances.

**Rules.** Monte Carlo: ``n`` seeded standard-normal draws per source class; the error is the
standard error from the per-class sample variances. Gauss-Hermite (``quadrature``): a tensor
rule of m nodes per axis (m = 64 in 1-D, 24 in 2-D) on the standard normal ε (or ξ), for
Gaussian densities in at most 2 effective dimensions; exact for polynomial integrands of degree
< 2m, and for this smooth bounded integrand its error is estimated as |Q_m - Q_{m/2}| (a
conservative estimate, not a bound). ``auto`` takes the quadrature where it applies and its
nodes cost at most 2 n draws per class (the 1-D rule always at n >= 48, the 2-D rule from
n = 360): then pooled beliefs whose posterior rests on two or three classes, and 1-D/2-D
beliefs, are deterministic and far more accurate than n draws.
The entropy of a Gaussian mixture has no closed form, so no rule here is exact in general.
"""

from __future__ import annotations

import functools

import numpy as np

from tacticli.beliefs.densities import log_density
from tacticli.errors import InputError

METHODS = ("auto", "mc", "quadrature")
_NODES = {1: 64, 2: 24}  # Gauss-Hermite nodes per axis by effective dimension
_BLOCK = 1 << 21  # float64 entries per working array (16 MB)
_CACHE_BLOCK = 1 << 16  # float64 entries per logit block of the cheap paths (512 kB)


# ---------------------------------------------------------------------- pieces
def binary_entropy(q: np.ndarray) -> np.ndarray:
    """h2(q) in nats, 0 at q = 0 and q = 1."""
    q = np.asarray(q, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -q * np.log(q) - (1.0 - q) * np.log1p(-q)
    return np.where((q > 0) & (q < 1), h, 0.0)


def skip_bound(dropped_mass: np.ndarray, K: int) -> np.ndarray:
    """Bound h2(δ) + δ ln K on |I - I'| when classes of total mass δ are dropped (module doc)."""
    d = np.asarray(dropped_mass, dtype=float)
    return binary_entropy(d) + d * np.log(max(K, 1))


def kept_classes(prior: np.ndarray, skip_tol: float) -> np.ndarray:
    """Indices of the classes kept for priors (P, K): all but the smallest-mass ones whose total
    mass δ (in every row) keeps :func:`skip_bound` <= ``skip_tol``; ascending order."""
    K = prior.shape[1]
    order = np.argsort(prior.max(axis=0), kind="stable")  # drop in order of the largest mass
    cum = np.cumsum(prior[:, order], axis=1)  # (P, K) mass of the first i+1 candidates
    ok = np.all(skip_bound(cum, K) <= skip_tol, axis=0) & (np.arange(K) < K - 1)
    n_drop = int(np.argmin(ok)) if not ok.all() else K - 1  # leading run of droppable ones
    return np.sort(order[n_drop:])


def _entropy_of_logits(a: np.ndarray) -> np.ndarray:
    """Entropy (nats) of softmax(a) along the last axis, overwriting ``a``; one exp per entry."""
    a -= a.max(axis=-1, keepdims=True)
    e = np.exp(a)
    z = e.sum(axis=-1)
    e *= a
    return np.log(z) - e.sum(axis=-1) / z


@functools.lru_cache(maxsize=8)
def gauss_hermite(r: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Tensor Gauss-Hermite rule for E f(ξ), ξ ~ N(0, I_r): nodes (m^r, r), weights (m^r,)."""
    x, w = np.polynomial.hermite_e.hermegauss(m)
    w = w / np.sqrt(2.0 * np.pi)
    grids = np.meshgrid(*([x] * r), indexing="ij")
    nodes = np.stack([g.ravel() for g in grids], axis=1)
    weights = np.prod(np.stack(np.meshgrid(*([w] * r), indexing="ij")), axis=0).ravel()
    nodes.flags.writeable = weights.flags.writeable = False
    return nodes, weights


def _rule(r: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nodes of the m-rule and the m/2-rule stacked (M, r), and the weights of each over them."""
    m = _NODES[r]
    n1, w1 = gauss_hermite(r, m)
    n2, w2 = gauss_hermite(r, m // 2)
    nodes = np.concatenate([n1, n2])
    W = np.zeros((2, len(nodes)))
    W[0, : len(n1)] = w1
    W[1, len(n1) :] = w2
    return nodes, W[0], W[1]


# ---------------------------------------------------------------------- integrands
def shared_coordinates(means: np.ndarray, linv0: np.ndarray) -> np.ndarray:
    """Whitened class means (P, K, r) in an orthonormal basis of their centred span."""
    K, d = means.shape[1:]
    w = np.einsum("pij,pkj->pki", linv0, means)
    w = w - w.mean(axis=1, keepdims=True)
    if d <= K - 1:
        return w
    # the centred means span at most K-1 dimensions: an orthonormal basis of that span
    q, _ = np.linalg.qr(np.swapaxes(w[:, 1:] - w[:, :1], 1, 2))  # (P, d, K-1)
    return w @ q


def entropies_shared(c: np.ndarray, logp: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Posterior entropies (P, K, n) for sources j = 1..K with noise ``xi`` (K, n, r) (draws
    per source class) or (n, r) (nodes shared by all), for every pair's coordinates ``c``."""
    P, K = c.shape[:2]
    n = xi.shape[-2]
    g = np.einsum("pkr,pkr->pk", c, c)
    base = c @ np.swapaxes(c, 1, 2) - 0.5 * g[:, None, :] + logp[:, None, :]  # (P, j, k)
    out = np.empty((P, K, n))
    per = max(1, _CACHE_BLOCK // (n * K))  # source classes per block: the block stays in cache
    for p in range(P):
        ct = c[p].T  # (r, K)
        shared_proj = xi @ ct if xi.ndim == 2 else None  # (n, K), same for every source
        for j0 in range(0, K, per):
            js = slice(j0, min(K, j0 + per))
            if shared_proj is None:
                b = js.stop - js.start
                z = (xi[js].reshape(b * n, -1) @ ct).reshape(b, n, K)
            else:
                z = np.repeat(shared_proj[None], js.stop - js.start, axis=0)
            z += base[p, js, None, :]
            out[p, js] = _entropy_of_logits(z)
    return out


def _quadratic_features(vt: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Packed products [v_a v_b]_{a<=b} as (d(d+1)/2, rows) from ``vt`` (d, rows): one
    contiguous block of rows per dimension a."""
    d = vt.shape[0]
    o = 0
    for a in range(d):
        np.multiply(vt[a], vt[a:], out=out[o : o + d - a])
        o += d - a
    return out


def entropies_general(
    means: np.ndarray,
    linv: np.ndarray,
    logdet: np.ndarray,
    dof: np.ndarray | None,
    logp: np.ndarray,
    eps: np.ndarray,
    chi: np.ndarray | None,
    diag: bool,
    antithetic: bool,
) -> np.ndarray:
    """Posterior entropies (P, K, n) for sources x = μ_j ± v, v = L_j ε (/ √(χ²/ν), Student-t).

    ``eps`` (K, n, d) draws or (n, d) nodes; ``chi`` (P, K, n) the √(χ²_ν/ν) scales or None.
    With Δ_jk = μ_j - μ_k and A_k = linv_kᵀ linv_k, the squared Mahalanobis distance of x to
    class k is vᵀA_k v ± 2 vᵀA_kΔ_jk + Δ_jkᵀA_kΔ_jk: the first term (one matrix product on packed
    quadratic features, the only one costing d² per draw and class) is shared by v and -v, so
    with ``antithetic`` the result is (P, K, 2n), the mirrored draws last.
    """
    P, K, d = means.shape
    n = eps.shape[-2]
    if diag:
        lam = np.diagonal(linv, axis1=-2, axis2=-1)  # (P, K, d) inverse standard deviations
        v = eps / lam[:, :, None, :]
        A = None
    else:
        v = eps @ np.swapaxes(np.linalg.inv(linv), -1, -2)  # L_j ε, L the lower factor
        A = np.swapaxes(linv, -1, -2) @ linv
    if chi is not None:
        v = v / chi[..., None]
    v = np.broadcast_to(v, (P, K, n, d))
    delta = means[:, :, None, :] - means[:, None, :, :]  # (P, j, k, d)
    if diag:
        lam2 = lam * lam
        g = delta * lam2[:, None, :, :]  # A_k Δ_jk
        quad_coef = np.swapaxes(lam2, 1, 2)  # (P, d, K)
    else:
        g = np.swapaxes(np.swapaxes(delta, 1, 2) @ A, 1, 2)  # A symmetric: Δ_jkᵀA_k = (A_kΔ_jk)ᵀ
        ia, ib = np.triu_indices(d)
        quad_coef = np.swapaxes(A[:, :, ia, ib] * np.where(ia == ib, 1.0, 2.0), 1, 2)  # (P,T,K)
    const = np.einsum("pjka,pjka->pjk", g, delta)  # (P, j, k)
    gt = np.swapaxes(g, 2, 3)  # (P, j, d, k)
    nu = None if dof is None else dof
    T = quad_coef.shape[1]
    signs = (1.0, -1.0) if antithetic else (1.0,)
    h = np.empty((P, K, len(signs) * n))
    per = max(1, _BLOCK // max(T * n, K * n))  # source classes per block
    buf = None
    for p in range(P):  # each pair in blocks of source classes; one matrix product per block
        for j0 in range(0, K, per):
            js = slice(j0, min(K, j0 + per))
            vb = v[p, js]  # (b, n, d)
            b = vb.shape[0]
            flat = vb.reshape(b * n, d)
            if diag:
                q1 = (flat * flat) @ quad_coef[p]
            else:
                if buf is None or buf.shape[1] < b * n:
                    buf = np.empty((T, b * n))
                phi = _quadratic_features(np.ascontiguousarray(flat.T), buf[:, : b * n])
                q1 = phi.T @ quad_coef[p]
            q1 = q1.reshape(b, n, K) + const[p, js, None, :]
            q2 = 2.0 * (vb @ gt[p, js])  # (b, n, K)
            for si, sg in enumerate(signs):
                maha = np.maximum(q1 + sg * q2, 0.0)
                ll = log_density(maha, logdet[p], d, None if nu is None else nu[p])
                h[p, js, si * n : (si + 1) * n] = _entropy_of_logits(ll + logp[p])
    return h


# ---------------------------------------------------------------------- driver
def information_gain(
    means: np.ndarray,
    linv: np.ndarray,
    logdet: np.ndarray,
    dof: np.ndarray,
    prior: np.ndarray,
    *,
    n_samples: int,
    rng: np.random.Generator | None,
    method: str = "auto",
    skip_tol: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(I (P,), error (P,), rule per pair) for one group of pairs of width d.

    ``means`` (P, K, d), ``linv`` (P, K, d, d), ``logdet`` (P, K), ``dof`` (P, K) (inf:
    Gaussian), ``prior`` (P, K) rows summing to 1. ``error`` is the Monte Carlo standard error
    or the quadrature error estimate, plus the class-skipping bound.
    """
    P, K, d = means.shape
    ig = np.zeros(P)
    err = np.zeros(P)
    rules = ["exact"] * P
    if P == 0:
        return ig, err, rules
    keep = kept_classes(prior, skip_tol)
    Kk = len(keep)
    dropped = 1.0 - prior[:, keep].sum(axis=1)
    bound = skip_bound(np.clip(dropped, 0.0, 1.0), K)
    if Kk <= 1:  # one class left: nothing to learn beyond the bound
        return ig, bound, rules
    p = prior[:, keep] / prior[:, keep].sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        logp = np.log(p)
    h_prior = -np.sum(np.where(p > 0, p * logp, 0.0), axis=1)
    if Kk < K:
        means, linv, logdet, dof = means[:, keep], linv[:, keep], logdet[:, keep], dof[:, keep]
    gaussian = ~np.isfinite(dof).any(axis=1)
    shared = gaussian & np.all(linv == linv[:, :1], axis=(1, 2, 3))
    diag = ~shared
    if d > 1:  # one entry rules most full covariances out before the whole comparison
        diag &= ~np.any(linv[:, :, 1, 0] != 0.0, axis=1)
        cand = np.flatnonzero(diag)
        if cand.size:
            offdiag = ~np.eye(d, dtype=bool)
            diag[cand] = ~np.any(linv[cand][:, :, offdiag] != 0.0, axis=(1, 2))
    # Gaussian and Student-t pairs apart: `fit --covariance auto` chooses the density per pair
    # (a kind group of both drew χ² scales with ν = inf for the Gaussian ones: NaN)
    kinds = [("shared", shared)] + [
        (kind, sel & dens)
        for kind, sel in (("diag", diag), ("full", ~shared & ~diag))
        for dens in (gaussian, ~gaussian)
    ]
    for kind, sel in kinds:
        idx = np.flatnonzero(sel)
        if idx.size == 0:
            continue
        ix = slice(None) if idx.size == P else idx  # views in the common one-kind case
        m, li, ld, nu = means[ix], linv[ix], logdet[ix], dof[ix]
        r = min(d, Kk - 1) if kind == "shared" else d
        is_gauss = bool(gaussian[idx].all())  # one density per group (above)
        quad = _wants_quadrature(method, r, is_gauss, n_samples)
        coords = shared_coordinates(m, li[:, 0]) if kind == "shared" else None
        if quad:
            nodes, w1, w2 = _rule(r)
            if kind == "shared":
                h = entropies_shared(coords, logp[idx], nodes)
            else:
                h = entropies_general(
                    m, li, ld, None, logp[idx], nodes, None, kind == "diag", False
                )
            e1 = h @ w1  # (P, K) expected posterior entropy per source class
            e2 = h @ w2
            q1 = h_prior[idx] - np.sum(p[idx] * e1, axis=1)
            q2 = h_prior[idx] - np.sum(p[idx] * e2, axis=1)
            ig[idx], err[idx] = q1, np.abs(q1 - q2)
            for i in idx:
                rules[i] = f"gauss-hermite {_NODES[r]}^{r}"
            continue
        if rng is None:
            raise InputError("pass a numpy.random.Generator for the Monte Carlo draws", field="rng")
        # independent draws per source class, the same for every pair of this kind (common
        # random numbers: pairs are compared on the same noise); the error is the spread of
        # the per-draw totals Σ_j P_j h_j (independent across j)
        if kind == "shared":
            xi = rng.standard_normal((Kk, n_samples, r))
            units = entropies_shared(coords, logp[idx], xi)  # (P, K, n)
        else:  # antithetic pairs: ceil(n/2) draws, each also mirrored (nearly free here)
            half = (n_samples + 1) // 2
            xi = rng.standard_normal((Kk, half, r))
            chi = nu_i = None
            if not is_gauss:
                nu_i = nu
                nn = np.broadcast_to(nu_i[..., None], (idx.size, Kk, half))
                chi = np.sqrt(rng.chisquare(nn) / nn)
            h = entropies_general(m, li, ld, nu_i, logp[idx], xi, chi, kind == "diag", True)
            units = 0.5 * (h[..., :half] + h[..., half:])
        tot = np.einsum("pk,pkn->pn", p[idx], units)  # (P, n_units)
        n_units = tot.shape[1]
        ig[idx] = h_prior[idx] - tot.mean(axis=1)
        if n_units > 1:
            err[idx] = tot.std(axis=1, ddof=1) / np.sqrt(n_units)
        else:  # no spread from one draw: the widest the integrand allows
            err[idx] = 0.5 * np.log(Kk)
        for i in idx:
            rules[i] = "monte carlo"
    return ig, err + bound, rules


def _rule_size(r: int) -> int:
    """Nodes of the m-rule and the m/2-rule together."""
    return _NODES[r] ** r + (_NODES[r] // 2) ** r


def _wants_quadrature(method: str, r: int, gaussian: bool, n_samples: int) -> bool:
    """``auto`` takes the rule where it applies and costs at most 2 n draws per class (1-D
    always at the default n; 2-D from n = 360), else Monte Carlo."""
    able = gaussian and r in _NODES
    if method == "auto":
        return able and _rule_size(r) <= 2 * n_samples
    if method == "quadrature" and not able:
        raise InputError(
            "quadrature needs Gaussian beliefs in at most 2 effective dimensions "
            f"(here {r}{'' if gaussian else ', Student-t'}); use method='mc' or 'auto'",
            field="method",
        )
    return able and method != "mc"
