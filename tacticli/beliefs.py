"""Class-conditional Gaussian (or Student-t) beliefs per (movement, morphology) pair (DESIGN §5).

Data arrive as one features table: ``X`` (N, D) float, ``y`` (N,) class labels, ``pair`` (N,) pair
ids such as ``"a3@5mm"``. Pairs may have different feature dimensions: the table pads with NaN,
and a pair uses exactly the columns that are not all-NaN among its own rows (``columns(pair)``).
Pairs that share a dimension d are stacked into one :class:`BeliefGroup`, so everything downstream
(likelihoods, confusion matrices) is vectorised over pairs and classes.

Estimator (scikit-learn contract)::

    b = PairBeliefs(covariance="shrunk").fit(X, y, pair)        # returns self
    b.partial_fit(X_new, y_new, pair_new)                        # add trials, no refit
    b.update(x, "rough", "a3@5mm")                               # one trial
    b.decay(0.5); b.partial_fit(X_today, y_today, p_today)       # forget old sessions
    b.log_posterior(X_test, "a3@5mm", log_prior=None)            # (N, K), rows logsumexp to 0
    b.groups()                                                    # stacked, for explore.py
    PairBeliefs.from_dict(json.loads(json.dumps(b.to_dict())))   # exact round trip

Sufficient statistics. Per (pair, class) the model keeps the trial count ``n``, the weight sum
``W = Σw``, ``W2 = Σw²`` and weighted moments of ``u = x - c`` about a fixed shift ``c`` (the mean
of the first chunk that class received, for numerical stability): ``S1 = Σw u``, ``S2 = Σw u uᵀ``,
``T3 = Σw |u|² u``, ``T4 = Σw |u|⁴`` (the last two only feed the Ledoit-Wolf shrinkage intensity).
They are sums, so ``partial_fit``, ``remove`` and ``decay`` are exact updates and agree with a
batch ``fit`` to rounding.

Estimates for class k of pair p (weights are reliability weights: scaling all weights leaves the
covariance unchanged; with unit weights this is the usual ddof=1 sample covariance):

- mean ``μ = c + S1/W``; scatter ``M2 = S2 - W δδᵀ``; covariance ``M2 / (W - W2/W)``.
- ``covariance="full"``: that covariance. ``"diag"``: its diagonal. ``"pooled"``: one covariance
  per pair, ``Σ_k M2_k / Σ_k (W_k - W2_k/W_k)`` (LDA-style, shared by all classes).
  ``"shrunk"``: Ledoit-Wolf ``(1-s) Σ + s (tr Σ / d) I``, with ``s`` from the weighted
  Ledoit-Wolf formula (identical to ``sklearn.covariance.ledoit_wolf_shrinkage`` for unit weights)
  or the float ``shrinkage``.
- A class with one effective sample (n_eff = W²/W2 ≤ 1) has no spread estimate: it takes the
  pair's pooled covariance, or if no class of the pair has two samples, the pair's total covariance
  (all classes together), or if the pair has a single trial, the identity.
- A class with zero samples in a pair takes a broad prior: the pair's grand mean and total
  covariance. Its density overlaps every class, so the pair cannot claim to separate it.
- Every covariance gets a ridge ``reg * s_p * I``, ``s_p`` = mean variance of the pair's total
  covariance, so near-singular covariances (2 samples in 2-D) stay positive definite.

``density="student"``: the Normal-inverse-Wishart posterior predictive (a multivariate Student-t),
with empirical-Bayes prior hyperparameters per pair: ``μ0`` = the pair's grand mean, ``κ0 =
prior_kappa`` (default 0.1: the prior mean counts as a tenth of a trial), ``ν0 = prior_dof``
(default d + 2, the weakest prior with a finite mean covariance) and ``Ψ0 = (ν0 - d - 1) Σ_base``
so that the prior mean covariance is ``Σ_base`` = the pair's pooled covariance (else total, else
identity). Posterior: ``κn = κ0 + W``, ``νn = ν0 + W``, ``μn = (κ0 μ0 + W x̄)/κn``, ``Ψn = Ψ0 + M2 +
κ0 W/κn (x̄-μ0)(x̄-μ0)ᵀ``; predictive ``t_{νn-d+1}(μn, Ψn (κn+1)/(κn (νn-d+1)))``. Only
``covariance="full"`` or ``"diag"`` (diagonal of the predictive scale) apply. ``means_`` and
``covariances_`` then hold the predictive mean and covariance (scale · ν/(ν-2)), which is what the
Bhattacharyya confusion in :mod:`tacticli.explore` uses (a moment-matched Gaussian).
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.special import gammaln, logsumexp

from tacticli.errors import FormatError, InputError, NotFittedError
from tacticli.fileio import write_atomic

COVARIANCES = ("full", "diag", "pooled", "shrunk")
DENSITIES = ("gaussian", "student")
_LL_CHUNK = 1 << 20  # gathered factor entries per log_likelihood chunk (8 MB)
_LOG_2PI = float(np.log(2.0 * np.pi))
_STATS = ("n", "W", "W2", "shift", "S1", "S2", "T3", "T4")


@dataclass(frozen=True)
class BeliefGroup:
    """Beliefs of all pairs sharing one feature dimension d, stacked.

    ``pairs``: (P_g,) pair ids; ``index``: (P_g,) positions in ``PairBeliefs.pairs_``;
    ``means``: (P_g, K, d); ``covariances``: (P_g, K, d, d); ``counts``: (P_g, K) trials.
    """

    n_features: int
    pairs: tuple[str, ...]
    index: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    counts: np.ndarray


class _Group:
    """Mutable per-dimension storage: sufficient statistics plus derived densities."""

    def __init__(self, d: int, k: int):
        self.d = d
        self.pairs: list[str] = []
        self.n = np.zeros((0, k), np.int64)
        self.W = np.zeros((0, k))
        self.W2 = np.zeros((0, k))
        self.shift = np.zeros((0, k, d))
        self.S1 = np.zeros((0, k, d))
        self.S2 = np.zeros((0, k, d, d))
        self.T3 = np.zeros((0, k, d))
        self.T4 = np.zeros((0, k))

    def add_pairs(self, pairs: list[str]) -> int:
        """Append empty statistics for ``pairs``; returns the row of the first."""
        first = len(self.pairs)
        self.pairs.extend(pairs)
        for name in _STATS:
            a = getattr(self, name)
            grow = np.zeros((len(pairs), *a.shape[1:]), a.dtype)
            setattr(self, name, np.concatenate([a, grow]))
        return first


class PairBeliefs:
    """Class-conditional densities per (movement, morphology) pair; see the module docstring.

    Parameters: ``covariance`` in {"full", "diag", "pooled", "shrunk"}; ``shrinkage`` None
    (Ledoit-Wolf) or a float in [0, 1] (only for "shrunk"); ``reg`` ridge relative to the pair's
    feature scale; ``density`` "gaussian" or "student"; ``classes`` the label set and its order
    (default: sorted labels seen in ``fit``); ``prior_kappa`` and ``prior_dof`` the NIW prior.
    """

    def __init__(
        self,
        covariance: str = "full",
        shrinkage: float | None = None,
        reg: float = 1e-6,
        density: str = "gaussian",
        classes: Sequence[Any] | None = None,
        prior_kappa: float = 0.1,
        prior_dof: float | None = None,
    ):
        self.covariance = covariance
        self.shrinkage = shrinkage
        self.reg = reg
        self.density = density
        self.classes = classes
        self.prior_kappa = prior_kappa
        self.prior_dof = prior_dof

    # ------------------------------------------------------------------ params
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        return {
            "covariance": self.covariance,
            "shrinkage": self.shrinkage,
            "reg": self.reg,
            "density": self.density,
            "classes": None if self.classes is None else list(self.classes),
            "prior_kappa": self.prior_kappa,
            "prior_dof": self.prior_dof,
        }

    def _check_params(self) -> None:
        if self.covariance not in COVARIANCES:
            raise InputError(
                f"expected one of {COVARIANCES}, got {self.covariance!r}", field="covariance"
            )
        if self.density not in DENSITIES:
            raise InputError(f"expected one of {DENSITIES}, got {self.density!r}", field="density")
        if self.density == "student" and self.covariance not in ("full", "diag"):
            raise InputError(
                "density='student' works with covariance 'full' or 'diag' (its NIW prior already "
                f"shrinks towards the pooled covariance), got {self.covariance!r}",
                field="covariance",
            )
        if self.shrinkage is not None and not 0.0 <= float(self.shrinkage) <= 1.0:
            raise InputError(
                f"expected None or a float in [0, 1], got {self.shrinkage!r}", field="shrinkage"
            )
        if not (np.isfinite(self.reg) and self.reg >= 0):
            raise InputError(f"expected a finite value >= 0, got {self.reg!r}", field="reg")
        if not self.prior_kappa > 0:
            raise InputError(f"expected > 0, got {self.prior_kappa!r}", field="prior_kappa")

    # ------------------------------------------------------------------ fitting
    def fit(self, X: Any, y: Any, pair: Any, sample_weight: Any | None = None) -> PairBeliefs:
        """Fit from scratch. ``X`` (N, D), ``y`` (N,), ``pair`` (N,) or one str; returns self.

        ``sample_weight`` (N,) >= 0, e.g. :func:`session_weights` to forget old sessions.
        """
        self._check_params()
        X, y, pairs, w = self._validate(X, y, pair, sample_weight)
        if self.classes is not None:
            classes = np.asarray(list(self.classes))
            if len(np.unique(classes)) != len(classes):
                raise InputError("class labels must be unique", field="classes")
        else:
            classes = np.unique(y)
        self.classes_ = classes
        self.n_features_in_ = X.shape[1]
        self._pairs: list[str] = []
        self._columns: dict[str, np.ndarray] = {}
        self._where: dict[str, tuple[int, int]] = {}
        self._groups: dict[int, _Group] = {}
        self._derived: dict[int, dict[str, np.ndarray]] = {}
        self._accumulate(X, y, pairs, w, sign=1.0)
        return self

    def partial_fit(
        self, X: Any, y: Any, pair: Any, sample_weight: Any | None = None
    ) -> PairBeliefs:
        """Add trials to the current statistics (``fit`` if not fitted yet); returns self.

        New pairs are allowed; labels must be in ``classes_``; ``X`` has the width used in ``fit``.
        """
        if not hasattr(self, "classes_"):
            return self.fit(X, y, pair, sample_weight)
        X, y, pairs, w = self._validate(X, y, pair, sample_weight)
        self._accumulate(X, y, pairs, w, sign=1.0)
        return self

    def update(self, x: Any, y: Any, pair: str, weight: float = 1.0) -> PairBeliefs:
        """Add one trial: ``x`` (D,) or (d_pair,), its class ``y`` and ``pair``; returns self."""
        x = np.asarray(x, float).reshape(1, -1)
        if (
            hasattr(self, "n_features_in_")
            and x.shape[1] != self.n_features_in_
            and pair in self._where
        ):
            x = self._embed(x, pair)
        return self.partial_fit(x, [y], [pair], [weight])

    def remove(self, X: Any, y: Any, pair: Any, sample_weight: Any | None = None) -> PairBeliefs:
        """Subtract trials added before (an exact downdate of the statistics); returns self."""
        self._check_fitted()
        X, y, pairs, w = self._validate(X, y, pair, sample_weight)
        unknown = sorted(set(np.unique(pairs)) - set(self._where))
        if unknown:
            raise InputError(f"cannot remove trials of unknown pair(s) {unknown}", field="pair")
        self._accumulate(X, y, pairs, w, sign=-1.0)
        return self

    def decay(self, factor: float, pairs: Iterable[str] | None = None) -> PairBeliefs:
        """Multiply the weight of every trial seen so far by ``factor`` in (0, 1] (forgetting).

        Means and covariances are unchanged; later trials then count 1/factor times more.
        """
        self._check_fitted()
        if not 0.0 < factor <= 1.0:
            raise InputError(f"expected a factor in (0, 1], got {factor!r}", field="factor")
        targets = self._pairs if pairs is None else list(pairs)
        touched: dict[int, list[int]] = {}
        for p in targets:
            g, r = self._locate(p)
            touched.setdefault(g, []).append(r)
        for g, rows in touched.items():
            grp = self._groups[g]
            for name in ("W", "S1", "S2", "T3", "T4"):
                getattr(grp, name)[rows] *= factor
            grp.W2[rows] *= factor * factor
            self._refresh(g, np.asarray(rows))
        return self

    # ------------------------------------------------------------------ validation
    def _validate(self, X: Any, y: Any, pair: Any, sample_weight: Any | None):
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            X = X.reshape(1, -1)
        if X.ndim != 2:
            raise InputError(f"expected a 2-D array (N, D), got shape {X.shape}", field="X")
        n = X.shape[0]
        y = np.asarray(y)
        if y.shape != (n,):
            raise InputError(f"expected shape ({n},), got {y.shape}", field="y")
        pairs = (
            np.full(n, pair, dtype=object)
            if isinstance(pair, str)
            else np.asarray(pair, dtype=object)
        )
        if pairs.shape != (n,):
            raise InputError(f"expected shape ({n},) or one str, got {pairs.shape}", field="pair")
        pairs = pairs.astype(str)
        if sample_weight is None:
            w = np.ones(n)
        else:
            w = np.asarray(sample_weight, dtype=float).reshape(-1)
            if w.shape != (n,):
                raise InputError(f"expected shape ({n},), got {w.shape}", field="sample_weight")
            if not np.all(np.isfinite(w) & (w >= 0)):
                raise InputError("weights must be finite and >= 0", field="sample_weight")
        if np.isinf(X).any():
            raise InputError("features must be finite (NaN only as padding)", field="X")
        if hasattr(self, "n_features_in_") and X.shape[1] != self.n_features_in_:
            raise InputError(
                f"expected {self.n_features_in_} columns as in fit, got {X.shape[1]}", field="X"
            )
        if hasattr(self, "classes_"):
            bad = ~np.isin(y, self.classes_)
            if bad.any():
                raise InputError(
                    f"label {y[bad][0]!r} is not among classes {list(self.classes_)}; "
                    "pass classes= to fit",
                    field="y",
                )
        return X, y, pairs, w

    def _class_index(self, y: np.ndarray) -> np.ndarray:
        order = np.argsort(self.classes_)
        pos = np.searchsorted(self.classes_, y, sorter=order)
        return order[pos]

    # ------------------------------------------------------------------ statistics
    def _accumulate(
        self, X: np.ndarray, y: np.ndarray, pairs: np.ndarray, w: np.ndarray, sign: float
    ) -> None:
        k_all = self._class_index(y)
        K = len(self.classes_)
        # validate every pair before changing anything, then grow each group once
        split = _split_by(pairs)
        new: dict[int, list[str]] = {}
        new_cols: dict[str, np.ndarray] = {}
        for p, rows in split:
            if p not in self._columns:
                cols = np.flatnonzero(~np.all(np.isnan(X[rows]), axis=0))
                if cols.size == 0:
                    raise InputError(f"pair {p!r}: every feature column is NaN", field="X")
                new.setdefault(int(cols.size), []).append(p)
                new_cols[p] = cols
        # the used columns of every row, per width: one gather and one NaN check per width
        cols_of = {p: new_cols[p] if p in new_cols else self._columns[p] for p, _ in split}
        batches = []
        for d, b in _batches(split, lambda p: int(cols_of[p].size)).items():
            Z = X[b.rows[:, None], b.repeat(np.stack([cols_of[p] for p in b.pairs]))]
            bad = np.isnan(Z).any(axis=1)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                p = b.pair_of(i)
                raise InputError(
                    f"pair {p!r}: row {int(b.rows[i])} has NaN in a used column "
                    f"(columns {cols_of[p].tolist()})",
                    field="X",
                )
            batches.append((d, b, Z))
        for d, ps in new.items():
            grp = self._groups.setdefault(d, _Group(d, K))
            first = grp.add_pairs(ps)
            for i, p in enumerate(ps):
                self._where[p] = (d, first + i)
        for p, _ in split:
            if p in new_cols:
                self._columns[p] = new_cols[p]
                self._pairs.append(p)
        for d, b, Z in batches:  # every pair of one width in one pass
            r_all = b.repeat([self._where[p][1] for p in b.pairs])
            self._add_rows(self._groups[d], r_all, Z, k_all[b.rows], w[b.rows], sign)
            self._refresh(d, np.unique(r_all))

    @staticmethod
    def _add_rows(
        grp: _Group, r: np.ndarray, Z: np.ndarray, k: np.ndarray, w: np.ndarray, sign: float
    ) -> None:
        """Add (sign +1) or remove (-1) rows ``Z`` (N, d) of classes ``k`` to group rows ``r``.

        Sums per (pair, class) over contiguous runs of rows sorted by that key: one pass for
        every pair, and no BLAS (tiny products under a threaded BLAS on a busy machine cost far
        more than they compute). Within a run rows keep their order, so the sums are the same
        numbers whether pairs come together or one at a time.
        """
        K = grp.n.shape[1]
        key = r * K + k
        order = np.argsort(key, kind="stable")
        key, r, k, Z, w = key[order], r[order], k[order], Z[order], w[order]
        ukey, starts, cnt = np.unique(key, return_index=True, return_counts=True)
        rr, cls = np.divmod(ukey, K)
        new = grp.n[rr, cls] == 0
        if sign < 0 and new.any():
            p = grp.pairs[int(rr[new][0])]
            raise InputError(
                f"pair {p!r}: cannot remove trials of a class it has none of", field="y"
            )
        if new.any():
            # the shift only has to be near the data; the first chunk's class mean is
            mean = np.add.reduceat(Z, starts, axis=0)[new] / cnt[new, None]
            grp.shift[rr[new], cls[new]] = mean
        u = Z - grp.shift[r, k]
        uu = np.einsum("ni,ni->n", u, u)
        sw = sign * w
        wu = sw[:, None] * u
        d = Z.shape[1]
        grp.n[rr, cls] += (sign * cnt).astype(np.int64)
        grp.W[rr, cls] += np.add.reduceat(sw, starts)
        grp.W2[rr, cls] += np.add.reduceat(sw * w, starts)
        grp.S1[rr, cls] += np.add.reduceat(wu, starts, axis=0)
        outer = (wu[:, :, None] * u[:, None, :]).reshape(len(Z), d * d)
        grp.S2[rr, cls] += np.add.reduceat(outer, starts, axis=0).reshape(-1, d, d)
        grp.T3[rr, cls] += np.add.reduceat(uu[:, None] * wu, starts, axis=0)
        grp.T4[rr, cls] += np.add.reduceat(sw * uu * uu, starts)
        rows = np.unique(rr)
        scale = np.maximum(1.0, np.abs(grp.W[rows]).max(axis=1, keepdims=True))
        bad = (grp.n[rows] < 0).any(axis=1) | (grp.W[rows] < -1e-9 * scale).any(axis=1)
        if bad.any():
            p = grp.pairs[int(rows[bad][0])]
            raise InputError(f"pair {p!r}: removed more trials than were added", field="X")
        empty = grp.n[rows] == 0
        if empty.any():  # exact zeros, not rounding residue, once a class has no trials left
            er, ec = np.nonzero(empty)
            for name in ("W", "W2", "shift", "S1", "S2", "T3", "T4"):
                getattr(grp, name)[rows[er], ec] = 0.0

    # ------------------------------------------------------------------ derived densities
    def _refresh(self, d: int, rows: np.ndarray) -> None:
        grp = self._groups[d]
        P = len(grp.pairs)
        K = grp.n.shape[1]
        der = self._derived.get(d)
        if der is None or der["means"].shape[0] != P:
            old = der
            der = {
                "means": np.zeros((P, K, d)),
                "covs": np.zeros((P, K, d, d)),
                "linv": np.zeros((P, K, d, d)),
                "logdet": np.zeros((P, K)),
                "dof": np.full((P, K), np.inf),
            }
            if old is not None:
                n_old = old["means"].shape[0]
                for key in der:
                    der[key][:n_old] = old[key]
            self._derived[d] = der
        res = self._estimate(
            grp.n[rows],
            grp.W[rows],
            grp.W2[rows],
            grp.shift[rows],
            grp.S1[rows],
            grp.S2[rows],
            grp.T3[rows],
            grp.T4[rows],
        )
        for key, val in res.items():
            der[key][rows] = val

    def _estimate(self, n, W, W2, shift, S1, S2, T3, T4) -> dict[str, np.ndarray]:
        """Means, covariances and density factors for a batch of pairs (R, K, ...)."""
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
        cov = np.where(
            valid[..., None, None], M2 / np.where(valid, denom, 1.0)[..., None, None], 0.0
        )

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
        ridge = (self.reg * scale)[:, None, None, None] * eye

        empty = ~has
        mean = np.where(empty[..., None], mean_t[:, None, :], mean)
        dof = np.full((R, K), np.inf)

        if self.density == "student":
            k0 = float(self.prior_kappa)
            nu0 = float(d + 2 if self.prior_dof is None else self.prior_dof)
            if nu0 <= d + 1:
                raise InputError(
                    f"expected prior_dof > d + 1 = {d + 1}, got {nu0}", field="prior_dof"
                )
            psi0 = (nu0 - d - 1) * base
            kn = k0 + W
            nun = nu0 + W
            xbar = np.where(has[..., None], shift + delta, mean_t[:, None, :])
            mu = (k0 * mean_t[:, None, :] + W[..., None] * xbar) / kn[..., None]
            dx = xbar - mean_t[:, None, :]
            psin = (
                psi0[:, None]
                + M2
                + (k0 * W / kn)[..., None, None] * dx[..., :, None] * dx[..., None, :]
            )
            dof = nun - d + 1
            shape = psin * ((kn + 1.0) / (kn * dof))[..., None, None]
            if self.covariance == "diag":
                shape = shape * eye
            shape = shape + ridge
            mean = mu
            fac = shape
            cov_out = shape * (dof / (dof - 2.0))[..., None, None]
        else:
            fallback = np.broadcast_to(base[:, None], cov.shape)
            if self.covariance == "pooled":
                c = np.broadcast_to(base[:, None], cov.shape).copy()
            else:
                c = np.where(valid[..., None, None], cov, fallback)
                if self.covariance == "diag":
                    c = c * eye
                elif self.covariance == "shrunk":
                    s = self._shrinkage(W, W2, delta, S2, T3, T4, M2, valid)
                    mu_t = np.trace(c, axis1=-2, axis2=-1) / d
                    c = np.where(
                        valid[..., None, None],
                        (1.0 - s)[..., None, None] * c + (s * mu_t)[..., None, None] * eye,
                        c,
                    )
            c = np.where(empty[..., None, None], total[:, None], c)
            fac = c + ridge
            cov_out = fac
        L = np.linalg.cholesky(fac)
        linv = np.linalg.inv(L)
        logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(axis=-1)
        return {"means": mean, "covs": cov_out, "linv": linv, "logdet": logdet, "dof": dof}

    def _shrinkage(self, W, W2, delta, S2, T3, T4, M2, valid) -> np.ndarray:
        """Ledoit-Wolf intensity per (pair, class), weighted form of sklearn's estimator."""
        if self.shrinkage is not None:
            return np.full(W.shape, float(self.shrinkage))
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

    # ------------------------------------------------------------------ accessors
    def _check_fitted(self) -> None:
        if not hasattr(self, "classes_"):
            raise NotFittedError("PairBeliefs is not fitted yet: call fit(X, y, pair) first")

    def _locate(self, pair: str) -> tuple[int, int]:
        self._check_fitted()
        try:
            return self._where[str(pair)]
        except KeyError:
            raise InputError(
                f"unknown pair {pair!r}; fitted pairs: {self._pairs}", field="pair"
            ) from None

    @property
    def pairs_(self) -> np.ndarray:
        """(P,) pair ids in the order they were first seen (sorted within one ``fit`` call)."""
        self._check_fitted()
        return np.asarray(self._pairs, dtype=str)

    @property
    def n_features_(self) -> np.ndarray:
        """(P,) feature dimension d_p used by each pair."""
        self._check_fitted()
        return np.asarray([self._where[p][0] for p in self._pairs], dtype=int)

    def _stack(self, name: str, dtype: Any = float) -> np.ndarray:
        self._check_fitted()
        out = np.zeros((len(self._pairs), len(self.classes_)), dtype)
        for i, p in enumerate(self._pairs):
            d, r = self._where[p]
            out[i] = getattr(self._groups[d], name)[r]
        return out

    @property
    def counts_(self) -> np.ndarray:
        """(P, K) number of trials per pair and class."""
        return self._stack("n", np.int64)

    @property
    def weights_(self) -> np.ndarray:
        """(P, K) sum of trial weights per pair and class (equals counts_ without weighting)."""
        return self._stack("W")

    @property
    def means_(self) -> list[np.ndarray]:
        """Per pair, (K, d_p) class means (predictive means for the Student-t density)."""
        self._check_fitted()
        return [self.mean(p) for p in self._pairs]

    @property
    def covariances_(self) -> list[np.ndarray]:
        """Per pair, (K, d_p, d_p) class covariances, ridge included."""
        self._check_fitted()
        return [self.covariance_of(p) for p in self._pairs]

    def columns(self, pair: str) -> np.ndarray:
        """Indices of the columns of X that ``pair`` uses."""
        self._locate(pair)
        return self._columns[str(pair)].copy()

    def mean(self, pair: str) -> np.ndarray:
        """(K, d_p) class means of ``pair``."""
        d, r = self._locate(pair)
        return self._derived[d]["means"][r].copy()

    def covariance_of(self, pair: str) -> np.ndarray:
        """(K, d_p, d_p) class covariances of ``pair`` (``covariance`` is the constructor param)."""
        d, r = self._locate(pair)
        return self._derived[d]["covs"][r].copy()

    def counts(self, pair: str) -> np.ndarray:
        """(K,) trials per class of ``pair``."""
        d, r = self._locate(pair)
        return self._groups[d].n[r].copy()

    def groups(self, copy: bool = True) -> list[BeliefGroup]:
        """Stacked beliefs per feature dimension, for vectorised use in :mod:`tacticli.explore`.

        ``copy=False`` returns read-only views (valid until the next update), for speed.
        """
        self._check_fitted()
        pos = {p: i for i, p in enumerate(self._pairs)}
        out = []
        for d in sorted(self._groups):
            grp, der = self._groups[d], self._derived[d]
            out.append(
                BeliefGroup(
                    n_features=d,
                    pairs=tuple(grp.pairs),
                    index=np.asarray([pos[p] for p in grp.pairs], dtype=int),
                    means=_view(der["means"], copy),
                    covariances=_view(der["covs"], copy),
                    counts=_view(grp.n, copy),
                )
            )
        return out

    # ------------------------------------------------------------------ inference
    def _embed(self, x: np.ndarray, pair: str) -> np.ndarray:
        full = np.full((x.shape[0], self.n_features_in_), np.nan)
        full[:, self._columns[pair]] = x
        return full

    def log_likelihood(self, X: Any, pair: Any) -> np.ndarray:
        """(N, K) log densities log p(x_n | class k, pair_n).

        ``X`` is (N, D) table rows or (N, d_p) already-selected features of one pair; ``pair`` is
        one id or (N,) ids.
        """
        self._check_fitted()
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            X = X.reshape(1, -1)
        n = X.shape[0]
        pairs = (
            np.full(n, str(pair), dtype=object)
            if isinstance(pair, str)
            else np.asarray(pair).astype(str)
        )
        if pairs.shape != (n,):
            raise InputError(f"expected shape ({n},) or one str, got {pairs.shape}", field="pair")
        K = len(self.classes_)
        out = np.empty((n, K))
        split = _split_by(pairs)
        where = {p: self._locate(p) for p, _ in split}
        for d, b in _batches(split, lambda p: where[p][0]).items():  # one width at once
            r_all = b.repeat([where[p][1] for p in b.pairs])
            Z = self._gather(X, d, b)
            der = self._derived[d]
            step = max(1, _LL_CHUNK // (K * d * d))  # rows per chunk of gathered factors
            for s0 in range(0, len(b.rows), step):
                sl = slice(s0, s0 + step)
                rr = r_all[sl]
                diff = Z[sl, None, :] - der["means"][rr]
                z = np.einsum("nkij,nkj->nki", der["linv"][rr], diff)
                maha = np.einsum("nki,nki->nk", z, z)
                logdet = der["logdet"][rr]
                if self.density == "student":
                    nu = der["dof"][rr]
                    out[b.rows[sl]] = (
                        gammaln(0.5 * (nu + d))
                        - gammaln(0.5 * nu)
                        - 0.5 * d * np.log(nu * np.pi)
                        - 0.5 * logdet
                        - 0.5 * (nu + d) * np.log1p(maha / nu)
                    )
                else:
                    out[b.rows[sl]] = -0.5 * (d * _LOG_2PI + logdet + maha)
        return out

    def _gather(self, X: np.ndarray, d: int, b: _Batch) -> np.ndarray:
        """The used features (N, d) of a batch of pairs of width ``d``: ``X`` holds table rows
        (N, D) or already-selected features (N, d)."""
        if X.shape[1] == self.n_features_in_:
            Z = X[b.rows[:, None], b.repeat(np.stack([self._columns[p] for p in b.pairs]))]
        elif X.shape[1] == d:
            Z = X[b.rows]
        else:
            raise InputError(
                f"pair {b.pairs[0]!r}: expected {self.n_features_in_} (table) or {d} (pair) "
                f"columns, got {X.shape[1]}",
                field="X",
            )
        bad = ~np.isfinite(Z).all(axis=1)
        if bad.any():
            p = b.pair_of(int(np.flatnonzero(bad)[0]))
            raise InputError(f"pair {p!r}: features in its columns must be finite", field="X")
        return Z

    def log_posterior(self, X: Any, pair: Any, log_prior: Any | None = None) -> np.ndarray:
        """(N, K) log P(class | x, pair); ``log_prior`` (K,) or (N, K), default uniform.

        Chain several movements by passing the previous log posterior as ``log_prior``.
        """
        ll = self.log_likelihood(X, pair)
        if log_prior is not None:
            lp = np.asarray(log_prior, dtype=float)
            if lp.shape not in ((ll.shape[1],), ll.shape):
                raise InputError(
                    f"expected shape ({ll.shape[1]},) or {ll.shape}, got {lp.shape}",
                    field="log_prior",
                )
            ll = ll + lp
        return ll - logsumexp(ll, axis=1, keepdims=True)

    def predict_proba(self, X: Any, pair: Any, log_prior: Any | None = None) -> np.ndarray:
        """(N, K) posterior probabilities over ``classes_``."""
        return np.exp(self.log_posterior(X, pair, log_prior))

    def predict(self, X: Any, pair: Any, log_prior: Any | None = None) -> np.ndarray:
        """(N,) most probable class labels."""
        return self.classes_[np.argmax(self.log_posterior(X, pair, log_prior), axis=1)]

    def sample(self, pair: str, n: int, rng: np.random.Generator) -> np.ndarray:
        """(K, n, d_p) draws from each class density of ``pair`` (Gaussian or Student-t)."""
        d, r = self._locate(pair)
        der = self._derived[d]
        L = np.linalg.inv(der["linv"][r])  # (K, d, d) lower factor of the shape matrix
        z = rng.standard_normal((L.shape[0], n, d))
        x = np.einsum("kij,knj->kni", L, z)
        if self.density == "student":
            nu = der["dof"][r][:, None]
            x = x / np.sqrt(rng.chisquare(nu, size=(L.shape[0], n)) / nu)[..., None]
        return der["means"][r][:, None, :] + x

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict (lists of floats) of parameters and sufficient statistics."""
        self._check_fitted()
        pairs = []
        for p in self._pairs:
            d, r = self._where[p]
            grp = self._groups[d]
            entry: dict[str, Any] = {"pair": p, "columns": self._columns[p].tolist()}
            for name in _STATS:
                entry[name] = getattr(grp, name)[r].tolist()
            pairs.append(entry)
        return {
            "type": "PairBeliefs",
            "version": 1,
            "params": self.get_params(),
            "classes": self.classes_.tolist(),
            "n_features_in": int(self.n_features_in_),
            "pairs": pairs,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PairBeliefs:
        """Inverse of :meth:`to_dict`; the result predicts exactly as the original."""
        if data.get("type") != "PairBeliefs":
            raise InputError(f"expected type 'PairBeliefs', got {data.get('type')!r}", field="type")
        try:
            self = cls(**dict(data["params"]))
            self._check_params()
            self.classes_ = np.asarray(data["classes"])
            self.n_features_in_ = int(data["n_features_in"])
            self._pairs, self._columns, self._where, self._groups, self._derived = (
                [],
                {},
                {},
                {},
                {},
            )
            K = len(self.classes_)
            entries = [
                (str(e["pair"]), np.asarray(e["columns"], dtype=int), e) for e in data["pairs"]
            ]
            by_d: dict[int, list[str]] = {}
            for p, cols, _ in entries:
                by_d.setdefault(int(cols.size), []).append(p)
            for d, ps in by_d.items():
                first = self._groups.setdefault(d, _Group(d, K)).add_pairs(ps)
                self._where.update({p: (d, first + i) for i, p in enumerate(ps)})
            for p, cols, entry in entries:
                d, r = self._where[p]
                grp = self._groups[d]
                for name in _STATS:
                    arr = getattr(grp, name)
                    arr[r] = np.asarray(entry[name], dtype=arr.dtype).reshape(arr.shape[1:])
                self._columns[p] = cols
                self._pairs.append(p)
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"malformed beliefs: {exc}", field="pairs") from None
        for d, grp in self._groups.items():
            self._refresh(d, np.arange(len(grp.pairs)))
        return self

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"PairBeliefs({params})"


def _split_by(keys: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """(key, row indices) per unique key, sorted by key, in one sort instead of one scan per key."""
    uniq, inv = np.unique(keys, return_inverse=True)
    order = np.argsort(inv, kind="stable")
    ends = np.cumsum(np.bincount(inv, minlength=len(uniq))).tolist()
    # slices, not np.split: this runs once per belief update and np.split costs µs per piece
    return [(k, order[a:b]) for k, a, b in zip(uniq.tolist(), [0, *ends[:-1]], ends, strict=True)]


@dataclass(frozen=True)
class _Batch:
    """Rows of several pairs of one feature width, concatenated pair after pair."""

    pairs: list[str]
    rows: np.ndarray  # (N,) indices into the caller's rows
    lens: list[int]  # rows per pair

    def repeat(self, per_pair: Any) -> np.ndarray:
        """One value (or row) per pair -> one per batch row."""
        return np.repeat(np.asarray(per_pair), self.lens, axis=0)

    def pair_of(self, i: int) -> str:
        """The pair that batch row ``i`` belongs to."""
        return self.pairs[int(np.searchsorted(np.cumsum(self.lens), i, side="right"))]


def _batches(split: list[tuple[str, np.ndarray]], width: Callable[[str], int]) -> dict[int, _Batch]:
    """:func:`_split_by`'s groups batched by feature width, pairs in the order given."""
    by_d: dict[int, list[tuple[str, np.ndarray]]] = {}
    for p, rows in split:
        by_d.setdefault(width(p), []).append((p, rows))
    return {
        d: _Batch(
            [p for p, _ in items],
            np.concatenate([rows for _, rows in items]),
            [len(rows) for _, rows in items],
        )
        for d, items in by_d.items()
    }


def _view(a: np.ndarray, copy: bool) -> np.ndarray:
    if copy:
        return a.copy()
    v = a.view()
    v.flags.writeable = False
    return v


def session_weights(
    sessions: Any, half_life: float, order: Sequence[Any] | None = None
) -> np.ndarray:
    """(N,) weights ``0.5 ** (age / half_life)`` for trials labelled with ``sessions`` (N,).

    Age counts sessions back from the newest (age 0 = newest, weight 1). ``order`` lists the
    sessions oldest to newest; by default sorted, numerically if every label is a number.
    """
    s = np.asarray(sessions).astype(str)
    if not half_life > 0:
        raise InputError(f"expected half_life > 0, got {half_life!r}", field="half_life")
    if order is None:
        labels = list(dict.fromkeys(s.tolist()))
        try:
            labels.sort(key=float)
        except ValueError:
            labels.sort()
    else:
        labels = [str(o) for o in order]
    rank = {lab: i for i, lab in enumerate(labels)}
    missing = sorted(set(s.tolist()) - set(rank))
    if missing:
        raise InputError(f"sessions {missing} are not in order", field="order")
    age = (len(labels) - 1) - np.asarray([rank[v] for v in s.tolist()], dtype=float)
    return 0.5 ** (age / half_life)


# ---------------------------------------------------------------------- features tables and files
BELIEFS_FORMAT = "tacticli.beliefs"


def fit_table(
    table: Any, task: str, *, half_life: float | None = None, **params: Any
) -> PairBeliefs:
    """Beliefs for ``task`` fitted on a features table (:class:`tacticli.features.FeatureTable`).

    Rows without a label for ``task`` are skipped. ``half_life`` (sessions) weights trials by
    :func:`session_weights`; ``params`` go to :class:`PairBeliefs`.
    """
    y = np.asarray(table.y_for(task)).astype(str)
    keep = y != ""
    if not keep.any():
        raise InputError(
            f"no trial has a label for task {task!r}", path=table.source or None, field=task
        )
    w = None
    if half_life is not None:
        w = session_weights(np.asarray(table.session)[keep], half_life)
    pair = np.asarray(table.pair).astype(str)[keep]
    return PairBeliefs(**params).fit(np.asarray(table.X)[keep], y[keep], pair, sample_weight=w)


def classify_table(
    beliefs: PairBeliefs, table: Any, task: str | None = None, *, per_object: bool = False
) -> dict[str, Any]:
    """Posterior class of every trial of a features table, or of every object (``per_object``:
    the log-likelihoods of all the object's trials add up, as in Xu's sequential identification).

    Returns JSON-ready ``{"classes", "rows": [{id, pairs, true, predicted, p, posterior}],
    "accuracy"}`` (``posterior`` over ``classes``, ``p`` its largest entry); ``true`` and
    ``accuracy`` come from the table's ``task`` column when it has one.
    """
    beliefs._check_fitted()
    pair = np.asarray(table.pair).astype(str)
    unknown = sorted(set(pair.tolist()) - set(beliefs.pairs_.tolist()))
    if unknown:
        raise InputError(
            f"the beliefs know no pair(s) {unknown} (they have {beliefs.pairs_.tolist()})",
            path=getattr(table, "source", None) or None,
            field="pair",
        )
    X = np.asarray(table.X)
    if X.shape[1] != beliefs.n_features_in_:  # a table narrower/wider than the fit one: pad/crop
        W = np.full((len(X), beliefs.n_features_in_), np.nan)
        c = min(X.shape[1], beliefs.n_features_in_)
        W[:, :c] = X[:, :c]
        X = W
    ll = beliefs.log_likelihood(X, pair)
    true = None
    if task is not None and task in getattr(table, "labels", {}):
        true = np.asarray(table.y_for(task)).astype(str)
    if per_object:
        groups = _split_by(np.asarray(table.object).astype(str))
        ids = [g for g, _ in groups]
        ll = np.stack([ll[r].sum(axis=0) for _, r in groups])
        pairs_of = [sorted(set(pair[r].tolist())) for _, r in groups]
        if true is not None:
            true = np.asarray([_single(true[r]) for _, r in groups])
    else:
        ids = np.asarray(table.trial_id).astype(str).tolist()
        pairs_of = [[p] for p in pair.tolist()]
    lp = ll - logsumexp(ll, axis=1, keepdims=True)
    post = np.exp(lp)
    best = np.argmax(lp, axis=1)
    classes = beliefs.classes_.astype(str)
    rows = [
        {
            "id": ids[i],
            "pairs": pairs_of[i],
            "true": None if true is None or true[i] == "" else str(true[i]),
            "predicted": str(classes[best[i]]),
            "p": float(post[i, best[i]]),
            "posterior": post[i].tolist(),
        }
        for i in range(len(ids))
    ]
    scored = [r for r in rows if r["true"] is not None]
    acc = None if not scored else float(np.mean([r["true"] == r["predicted"] for r in scored]))
    return {"classes": classes.tolist(), "rows": rows, "accuracy": acc}


def _single(values: np.ndarray) -> str:
    vals = {v for v in values.tolist() if v != ""}
    return vals.pop() if len(vals) == 1 else ""


def write_beliefs(path: Any, beliefs: PairBeliefs, **meta: Any) -> None:
    """Write fitted beliefs with ``meta`` (e.g. task, source, durations_s) beside them.

    The extension chooses the format: ``.npz`` writes a numpy archive (one JSON member,
    ``header``, plus the statistics of each feature dimension stacked in arrays; much faster
    to read than JSON for large belief sets), anything else JSON. The file appears whole or
    not at all: it is written to a temporary file in the same folder, then renamed.
    """
    if _is_npz(path):
        members = _npz_members(beliefs, meta)
        _write_atomic(path, lambda fh: np.savez(fh, allow_pickle=False, **members), binary=True)
    else:
        doc = {"format": BELIEFS_FORMAT, "meta": meta, "beliefs": beliefs.to_dict()}
        # dumps, not dump: same text, but json.dump never uses the C encoder (2x slower)
        text = json.dumps(doc, allow_nan=False)
        _write_atomic(path, lambda fh: fh.write(text), binary=False)


def read_beliefs(path: Any) -> tuple[PairBeliefs, dict[str, Any]]:
    """(beliefs, meta) from a file written by :func:`write_beliefs` (``.npz`` or JSON)."""
    doc = _read_npz(path) if _is_npz(path) else _read_json(path)
    try:
        beliefs = PairBeliefs.from_dict(doc["beliefs"])
    except InputError as exc:
        raise FormatError(str(exc), path=path, field="beliefs") from None
    except KeyError:
        raise FormatError("missing", path=path, field="beliefs") from None
    return beliefs, dict(doc.get("meta") or {})


def read_prior(path: Any, classes: Sequence[Any]) -> dict[str, float]:
    """A prior over ``classes`` from a JSON file, as class -> probability (unnormalised).

    Accepted: ``{"copper": 0.5, ...}``; a list aligned with ``classes``; ``{"classes": [...],
    "posterior": [...]}`` (or ``"prior"``); or ``tacticli classify --json`` output holding one
    row (``--per-object`` on one object gives that).
    """
    doc = _load_json(path)
    names = [str(c) for c in classes]
    field = "prior"
    if isinstance(doc, dict) and isinstance(doc.get("rows"), list):
        if len(doc["rows"]) != 1:
            raise FormatError(
                f"holds {len(doc['rows'])} rows; expected one (classify --per-object on one "
                "object, or a file with one posterior)",
                path=path,
                field="rows",
            )
        doc = {"classes": doc.get("classes"), "posterior": doc["rows"][0].get("posterior")}
    if isinstance(doc, dict) and "classes" in doc:
        field = "posterior" if "posterior" in doc else "prior"
        values, keys = doc.get(field), doc["classes"]
        if not isinstance(keys, list) or not isinstance(values, list) or len(keys) != len(values):
            raise FormatError(
                "expected equally long lists 'classes' and 'posterior' (or 'prior')",
                path=path,
                field=field,
            )
        doc = dict(zip(map(str, keys), values, strict=True))
    elif isinstance(doc, list):
        if len(doc) != len(names):
            raise FormatError(
                f"expected {len(names)} probabilities, one per class ({', '.join(names)}), "
                f"got {len(doc)}",
                path=path,
                field=field,
            )
        doc = dict(zip(names, doc, strict=True))
    if not isinstance(doc, dict):
        raise FormatError("expected a mapping class -> probability", path=path, field=field)
    unknown = sorted(set(map(str, doc)) - set(names))
    if unknown:
        raise FormatError(
            f"unknown classes {unknown}; the beliefs have {', '.join(names)}",
            path=path,
            field=field,
        )
    out = {}
    for k, v in doc.items():
        if not isinstance(v, int | float) or isinstance(v, bool) or not np.isfinite(v) or v < 0:
            raise FormatError(
                f"expected a probability >= 0 for {k!r}, got {v!r}", path=path, field=field
            )
        out[str(k)] = float(v)
    if not any(out.values()):
        raise FormatError("every probability is 0", path=path, field=field)
    return out


_NPZ_HEADER = "header"


def _is_npz(path: Any) -> bool:
    return str(path).lower().endswith(".npz")


def _write_atomic(path: Any, write: Any, binary: bool) -> None:
    try:
        write_atomic(path, write, binary=binary)
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror or exc}", path=path) from None


def _npz_members(beliefs: PairBeliefs, meta: dict[str, Any]) -> dict[str, np.ndarray]:
    """Arrays for :func:`write_beliefs`: ``header`` (UTF-8 JSON bytes: format, meta and
    :meth:`PairBeliefs.to_dict` without the statistics) and ``<stat>_<d>`` (P_d, K, ...) per
    feature dimension d, rows in the order the d-dimensional pairs appear in ``pairs``."""
    beliefs._check_fitted()
    order = beliefs._pairs
    header = {
        "format": BELIEFS_FORMAT,
        "meta": meta,
        "beliefs": {
            "type": "PairBeliefs",
            "version": 1,
            "params": beliefs.get_params(),
            "classes": beliefs.classes_.tolist(),
            "n_features_in": int(beliefs.n_features_in_),
            "pairs": [{"pair": p, "columns": beliefs._columns[p].tolist()} for p in order],
        },
    }
    # UTF-8 bytes: a numpy str array would take 4 bytes per character
    text = json.dumps(header, allow_nan=False).encode("utf-8")
    members = {_NPZ_HEADER: np.frombuffer(text, dtype=np.uint8)}
    rows: dict[int, list[int]] = {}
    for p in order:
        d, r = beliefs._where[p]
        rows.setdefault(d, []).append(r)
    for d, rs in rows.items():
        grp = beliefs._groups[d]
        same = rs == list(range(len(grp.pairs)))  # fit keeps rows in pair order: no copy
        for name in _STATS:
            a = getattr(grp, name)
            members[f"{name}_{d}"] = a if same else a[rs]
    return members


def _load_json(path: Any) -> Any:
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=path) from None
    except ValueError as exc:
        raise FormatError(f"not JSON: {exc}", path=path) from None
    return doc


def _read_json(path: Any) -> dict[str, Any]:
    doc = _load_json(path)
    _check_marker(doc, path)
    return doc


def _check_marker(doc: Any, path: Any) -> None:
    if not isinstance(doc, dict) or doc.get("format") != BELIEFS_FORMAT:
        raise FormatError(
            f"expected a {BELIEFS_FORMAT} file (written by `tacticli fit`)",
            path=path,
            field="format",
        )


def _read_npz(path: Any) -> dict[str, Any]:
    """The document :func:`_read_json` would return, its per-pair statistics array rows."""
    try:
        with open(path, "rb") as fh:
            return _parse_npz(fh, path)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=path) from None


def _parse_npz(fh: Any, path: Any) -> dict[str, Any]:
    # a damaged archive raises any of these, depending on where it is cut
    damaged = (OSError, ValueError, EOFError, zipfile.BadZipFile, NotImplementedError, RuntimeError)
    try:
        z = np.load(fh, allow_pickle=False)
    except damaged as exc:
        z = exc
    if not isinstance(z, np.lib.npyio.NpzFile):
        fh.seek(0)
        head = fh.read(4)
        if head == b"PK\x03\x04":
            msg = f"damaged .npz archive ({z}); expected a whole one"
        else:
            msg = "expected an .npz archive (numpy.savez)"
            msg += "; it looks like JSON: name it .json" if head[:1] == b"{" else ""
        raise FormatError(msg, path=path, field="format")
    with z:
        header = _npz_member(z, _NPZ_HEADER, None, np.uint8, path, damaged)
        try:
            doc = json.loads(header.tobytes().decode("utf-8"))
        except ValueError as exc:  # UnicodeDecodeError is a ValueError too
            raise FormatError(f"not JSON: {exc}", path=path, field=_NPZ_HEADER) from None
        _check_marker(doc, path)
        try:
            data = doc["beliefs"]
            k = len(data["classes"])
            dims = [len(e["columns"]) for e in data["pairs"] if "pair" in e]
        except (KeyError, TypeError):
            dims = None
        if dims is None or len(dims) != len(data["pairs"]):
            raise FormatError(
                "expected {classes, pairs: [{pair, columns}, ...], ...}",
                path=path,
                field="beliefs",
            )
        by_d: dict[int, list[int]] = {}  # rows of each d-dimensional member: pairs in order
        for i, d in enumerate(dims):
            by_d.setdefault(d, []).append(i)
        for d, idx in by_d.items():
            empty = _Group(d, k)  # shapes and dtypes of the statistics
            for name in _STATS:
                want = getattr(empty, name)
                a = _npz_member(
                    z,
                    f"{name}_{d}",
                    (len(idx), *want.shape[1:]),
                    want.dtype,
                    path,
                    damaged,
                )
                for row, i in enumerate(idx):
                    data["pairs"][i][name] = a[row]
    return doc


def _npz_member(
    z: Any, name: str, shape: tuple[int, ...] | None, dtype: Any, path: Any, damaged: tuple
) -> np.ndarray:
    """Member ``name`` of an open archive, checked for shape (None: any 1-D) and dtype."""
    try:
        a = z[name]
    except KeyError:
        raise FormatError("missing member", path=path, field=name) from None
    except damaged as exc:
        raise FormatError(f"unreadable member: {exc}", path=path, field=name) from None
    ok_shape = a.ndim == 1 if shape is None else a.shape == shape
    if not ok_shape or a.dtype != dtype:
        want = "(n,)" if shape is None else str(shape)
        raise FormatError(
            f"expected shape {want} of {np.dtype(dtype).name}, got {a.shape} of {a.dtype}",
            path=path,
            field=name,
        )
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise FormatError("expected finite values, got NaN or inf", path=path, field=name)
    return a
