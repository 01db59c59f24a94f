"""The :class:`PairBeliefs` estimator (the model described in :mod:`tacticli.beliefs`)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tacticli.beliefs._grouping import _Batch, _batches, _split_by, _view
from tacticli.beliefs.covariance import COVARIANCES, estimate, estimate_many
from tacticli.beliefs.densities import DENSITIES, rows_log_density
from tacticli.beliefs.selection import CALIBRATIONS, candidates, select, spec
from tacticli.beliefs.statistics import _STATS, _STATS_V1, _Group, add_rows
from tacticli.errors import InputError, NotFittedError

_LL_CHUNK = 1 << 20  # gathered factor entries per log_likelihood chunk (8 MB)
VERSION = 2  # 2: fourth moments Q3/Q4, per-pair choice and temperature
_LABELS = ("full", "diag", "pooled", "shrunk", "student", "student-diag")


@dataclass(frozen=True)
class BeliefGroup:
    """Beliefs of all pairs sharing one feature dimension d, stacked.

    ``pairs``: (P_g,) pair ids; ``index``: (P_g,) positions in ``PairBeliefs.pairs_``;
    ``means``: (P_g, K, d); ``covariances``: (P_g, K, d, d); ``counts``: (P_g, K) trials.
    The density factors the log-likelihoods use: ``linv`` (P_g, K, d, d) inverse lower Cholesky
    factor of each shape matrix, ``logdet`` (P_g, K) its log-determinant, ``dof`` (P_g, K)
    Student-t degrees of freedom (inf for Gaussian beliefs). ``beta`` (P_g,) each pair's inverse
    calibration temperature (calibrated log-likelihoods are ``beta`` x the densities').
    """

    n_features: int
    pairs: tuple[str, ...]
    index: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    counts: np.ndarray
    linv: np.ndarray | None = None
    logdet: np.ndarray | None = None
    dof: np.ndarray | None = None
    beta: np.ndarray | None = None


class PairBeliefs:
    """Class-conditional densities per (movement, morphology) pair; see the module docstring.

    Parameters: ``covariance`` in {"auto", "full", "diag", "pooled", "shrunk"} ("auto": chosen
    per pair by cross-validation, :mod:`tacticli.beliefs.selection`); ``shrinkage`` None
    (Ledoit-Wolf) or a float in [0, 1] (only for "shrunk"); ``reg`` ridge relative to each
    feature's variance; ``density`` "gaussian" or "student" (with "auto": only Student-t
    candidates); ``classes`` the label set and its order (default: sorted labels seen in
    ``fit``); ``prior_kappa`` and ``prior_dof`` the NIW prior; ``calibration`` "temperature"
    (a cross-validated temperature per pair, applied by :meth:`log_posterior`) or "none";
    ``cv_folds`` the folds of both choices.

    Learned per pair (``choice_``, ``temperature_``, ``cv_scores_``): fixed when the pair first
    appears (in ``fit``, or in the ``partial_fit`` that brings it), from those trials only.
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
        calibration: str = "temperature",
        cv_folds: int = 5,
    ):
        self.covariance = covariance
        self.shrinkage = shrinkage
        self.reg = reg
        self.density = density
        self.classes = classes
        self.prior_kappa = prior_kappa
        self.prior_dof = prior_dof
        self.calibration = calibration
        self.cv_folds = cv_folds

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
            "calibration": self.calibration,
            "cv_folds": self.cv_folds,
        }

    def _check_params(self) -> None:
        if self.covariance not in COVARIANCES:
            raise InputError(
                f"expected one of {COVARIANCES}, got {self.covariance!r}", field="covariance"
            )
        if self.density not in DENSITIES:
            raise InputError(f"expected one of {DENSITIES}, got {self.density!r}", field="density")
        if self.density == "student" and self.covariance not in ("auto", "full", "diag"):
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
        if self.calibration not in CALIBRATIONS:
            raise InputError(
                f"expected one of {CALIBRATIONS}, got {self.calibration!r}", field="calibration"
            )
        if not (isinstance(self.cv_folds, int | np.integer) and self.cv_folds >= 2):
            raise InputError(f"expected an integer >= 2, got {self.cv_folds!r}", field="cv_folds")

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
        # what the last fit's fast paths remembered: its classes' order, its pairs' columns
        self.__dict__.pop("_class_order", None)
        self.__dict__.pop("_colsig", None)
        self.n_features_in_ = X.shape[1]
        self._pairs: list[str] = []
        self._columns: dict[str, np.ndarray] = {}
        self._where: dict[str, tuple[int, int]] = {}
        self._groups: dict[int, _Group] = {}
        self._derived: dict[int, dict[str, np.ndarray]] = {}
        self._choice: dict[str, str] = {}
        self._beta: dict[str, float] = {}
        self._scores: dict[str, dict[str, float]] = {}
        self._stale: dict[int, set[int]] = {}
        self._accumulate(X, y, pairs, w, sign=1.0, eager=True)
        return self

    def partial_fit(
        self, X: Any, y: Any, pair: Any, sample_weight: Any | None = None
    ) -> PairBeliefs:
        """Add trials to the current statistics (``fit`` if not fitted yet); returns self.

        New pairs are allowed; labels must be in ``classes_``; ``X`` has the width used in ``fit``.
        """
        if not hasattr(self, "classes_"):
            return self.fit(X, y, pair, sample_weight)
        known = self._known_rows(X, y, pair, sample_weight)
        if known is not None:  # a replay's update: rows of fitted pairs, nothing new to check
            d, r, Z, k, one = known
            with np.errstate(over="ignore", invalid="ignore"):
                add_rows(self._groups[d], one if r is None else r, Z, k, None, 1.0)
            stale = self._stale.setdefault(d, set())
            if one is not None:
                stale.add(one)
            else:
                stale.update(np.unique(r).tolist())
            return self
        X, y, pairs, w = self._validate(X, y, pair, sample_weight)
        self._accumulate(X, y, pairs, w, sign=1.0)
        return self

    def _known_rows(self, X: Any, y: Any, pair: Any, sample_weight: Any | None):
        """(d, group rows (N,) or None, features Z (N, d), class indices (N,), the group row
        when all rows are of one pair else None: :meth:`_rows_of`'s) when every row is a valid
        unweighted trial of a fitted pair, all pairs of one width using the same columns; else
        None (the general path then checks and says what is wrong). :func:`add_rows` sums each
        (pair, class) over its rows in their given order, so it gets the same numbers as by the
        general path, which first groups the rows by pair."""
        if sample_weight is not None:
            return None
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_ or X.shape[0] == 0:
            return None
        n = X.shape[0]
        rows = self._rows_of(pair, n)
        if rows is None or isinstance(y, str) or not isinstance(y, Sequence | np.ndarray):
            return None
        d, r, cols, one = rows
        if len(y) != X.shape[0]:
            return None
        y = np.asarray(y)
        if y.dtype.kind == "O" and self.classes_.dtype.kind == "U":
            ys = y.astype(str)  # labels handed over as Python strings, if they all are
            if not (ys == y).all():
                return None
            y = ys
        if y.dtype.kind != self.classes_.dtype.kind:
            return None
        order = self.__dict__.get("_class_order")
        if order is None:
            order = np.argsort(self.classes_)
            self._class_order = order = False if (order[1:] > order[:-1]).all() else order
        if order is False:  # sorted classes (fit sorts the labels it sees)
            k = np.minimum(np.searchsorted(self.classes_, y), len(self.classes_) - 1)
        else:
            k = order[np.minimum(np.searchsorted(self.classes_, y, sorter=order), len(order) - 1)]
        if not (self.classes_[k] == y).all():  # a label outside classes_
            return None
        Z = X[:, cols]
        if not np.isfinite(Z).all() or (len(cols) < X.shape[1] and np.isinf(X).any()):
            return None
        return d, r, Z, k, one

    def _rows_of(
        self, pair: Any, n: int
    ) -> tuple[int, np.ndarray | None, np.ndarray, int | None] | None:
        """(d, group row of each of the n rows (None if all are of one pair), columns, the group
        row if all n rows are of one pair else None) when ``pair`` (one id or (n,) ids) names
        fitted pairs of one width that use the same columns, else None."""
        if isinstance(pair, str):
            p, many = pair, None
        else:
            pa = np.asarray(pair)
            if pa.shape != (n,) or n == 0:
                return None
            many = None if (pa == pa[0]).all() else pa.tolist()
            p = pa[0]
        where = self._where.get(p) if isinstance(p, str) else None
        if where is None:
            return None
        cols = self._columns[p]
        if many is None:  # rows of one pair: its group row (N,) only on demand
            return where[0], None, cols, where[1]
        locs = {q: self._where.get(q) for q in set(many)}
        sig = self.__dict__.setdefault("_colsig", {})  # a pair's columns never change
        if p not in sig:
            sig[p] = cols.tobytes()
        for q, loc in locs.items():
            if not isinstance(q, str) or loc is None or loc[0] != where[0]:
                return None
            if q not in sig:
                sig[q] = self._columns[q].tobytes()
            if sig[q] != sig[p]:
                return None
        return where[0], np.fromiter((locs[q][1] for q in many), np.intp, n), cols, None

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
            for name in ("W", "S1", "S2", "Q3", "Q4"):
                getattr(grp, name)[rows] *= factor
            grp.W2[rows] *= factor * factor
            self._stale.setdefault(g, set()).update(rows)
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
        if isinstance(pair, np.ndarray) and pair.dtype.kind == "U":
            pairs = pair  # strings already (fit_table's): no round trip through objects
        else:
            pairs = (
                np.full(n, pair, dtype=object)
                if isinstance(pair, str)
                else np.asarray(pair, dtype=object)
            )
        if pairs.shape != (n,):
            raise InputError(f"expected shape ({n},) or one str, got {pairs.shape}", field="pair")
        pairs = pairs.astype(str, copy=False)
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
                    f"label {y[bad].tolist()[0]!r} is not among classes {self.classes_.tolist()}; "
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
        self,
        X: np.ndarray,
        y: np.ndarray,
        pairs: np.ndarray,
        w: np.ndarray,
        sign: float,
        eager: bool = False,
    ) -> None:
        """Add (``sign`` +1) or remove (-1) rows. The densities of the pairs they touch are
        derived again on their next use (:meth:`_fresh`), or here with ``eager`` (``fit``: its
        errors, such as moments that overflow, belong to the call that brought the data)."""
        k_all = self._class_index(y)
        K = len(self.classes_)
        # validate every pair before changing anything, then grow each group once
        split = _split_by(pairs)
        new: dict[int, list[str]] = {}
        new_cols: dict[str, np.ndarray] = {}
        fresh = [(p, rows) for p, rows in split if p not in self._columns]
        if fresh:  # the columns each new pair uses: one pass over their rows, not one per pair
            lens = np.fromiter((len(rows) for _, rows in fresh), np.intp, len(fresh))
            idx = np.concatenate([rows for _, rows in fresh])
            used = np.logical_or.reduceat(~np.isnan(X[idx]), np.cumsum(lens) - lens, axis=0)
        for i, (p, _) in enumerate(fresh):
            cols = np.flatnonzero(used[i])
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
            with np.errstate(over="ignore", invalid="ignore"):  # checked in _estimate_checked
                add_rows(self._groups[d], r_all, Z, k_all[b.rows], w[b.rows], sign)
            fresh = b.repeat([p in new_cols for p in b.pairs]).astype(bool)
            if fresh.any():
                self._select(d, r_all[fresh], Z[fresh], k_all[b.rows][fresh], w[b.rows][fresh])
            if eager:
                self._refresh(d, np.unique(r_all))
            else:
                self._stale.setdefault(d, set()).update(np.unique(r_all).tolist())

    def _select(self, d: int, r: np.ndarray, Z: np.ndarray, k: np.ndarray, w: np.ndarray) -> None:
        """Density choice and temperature of new pairs (group rows ``r``) from their trials."""
        grp = self._groups[d]
        rows, local = np.unique(r, return_inverse=True)
        stats = {name: getattr(grp, name)[rows] for name in _STATS}
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # the checked estimate says why
                chosen, beta, scores = select(stats, Z, local, k, w, self)
        except (np.linalg.LinAlgError, FloatingPointError):
            for lab in candidates(self):  # raises the InputError that names the pair
                self._estimate_checked(grp, rows, spec(self, lab))
            raise
        for j, row in enumerate(rows.tolist()):
            p = grp.pairs[row]
            self._choice[p], self._beta[p], self._scores[p] = chosen[j], float(beta[j]), scores[j]

    # ------------------------------------------------------------------ derived densities
    def _fresh(self, d: int) -> dict[str, np.ndarray]:
        """The derived densities of width ``d``, first brought up to date with the statistics
        (updates mark pairs stale instead of deriving them at once: a replay adds trials to one
        pair many times between two uses)."""
        stale = self._stale.get(d)
        if stale:
            rows = np.asarray(sorted(stale), dtype=np.intp)
            self._refresh(d, rows)
            stale.clear()
        return self._derived[d]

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
                "beta": np.ones(P),
            }
            if old is not None:
                n_old = old["means"].shape[0]
                for key in der:
                    der[key][:n_old] = old[key]
            self._derived[d] = der
        names = [grp.pairs[i] for i in rows.tolist()]
        labels = [self._choice_of(p) for p in names]
        der["beta"][rows] = [self._beta.get(p, 1.0) for p in names]
        uniq = sorted(set(labels))
        which = np.asarray([uniq.index(lab) for lab in labels]) if len(uniq) > 1 else None
        stats = [getattr(grp, name)[rows] for name in _STATS]
        try:  # every density at once; on trouble, one by one to name the pair
            with np.errstate(over="ignore", invalid="ignore"):
                res = estimate_many([spec(self, lab) for lab in uniq], which, *stats)
            ok = np.isfinite(res["logdet"]).all() and np.isfinite(res["means"]).all()
        except np.linalg.LinAlgError:
            ok = False
        if ok:
            for key, val in res.items():
                der[key][rows] = val
            return
        lab_arr = np.asarray(labels)
        for lab in uniq:
            self._estimate_rows(d, rows[lab_arr == lab], spec(self, lab))

    def _choice_of(self, pair: str) -> str:
        if pair not in self._choice:  # statistics read from a file without a choice
            (self._choice[pair],) = candidates(self) if self.covariance != "auto" else ("pooled",)
        return self._choice[pair]

    def _estimate_rows(self, d: int, rows: np.ndarray, params: Any) -> None:
        grp, der = self._groups[d], self._derived[d]
        res = self._estimate_checked(grp, rows, params)
        for key, val in res.items():
            der[key][rows] = val

    def _estimate_checked(self, grp: Any, rows: np.ndarray, params: Any) -> dict[str, np.ndarray]:
        """:func:`estimate` for ``rows``; an InputError naming the pair if its statistics are
        not finite (features too large for their moments) or a covariance is not definite."""
        stats = [getattr(grp, name)[rows] for name in _STATS]
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                res = estimate(params, *stats)
            ok = np.isfinite(res["logdet"]).all(axis=1) & np.isfinite(res["means"]).all(axis=(1, 2))
        except np.linalg.LinAlgError:
            res, ok = None, np.zeros(len(rows), dtype=bool)
        if res is not None and ok.all():
            return res
        for i, r in enumerate(np.asarray(rows).reshape(-1)):  # the error path: find the pair
            if res is not None and ok[i]:
                continue
            finite = all(np.isfinite(getattr(grp, name)[r]).all() for name in _STATS)
            try:
                with np.errstate(over="ignore", invalid="ignore"):
                    one = estimate(params, *[getattr(grp, name)[r : r + 1] for name in _STATS])
                finite = finite and bool(np.isfinite(one["logdet"]).all())
                if finite and np.isfinite(one["means"]).all():
                    continue
            except np.linalg.LinAlgError:
                pass
            why = (
                "a class covariance is not positive definite (a constant feature with reg=0, "
                "or a damaged file); fit with reg > 0"
                if finite
                else "its features are too large: their moments overflow float64; rescale them"
            )
            raise InputError(f"pair {grp.pairs[r]!r}: {why}", field="reg" if finite else "X")
        raise InputError("the belief statistics are not finite", field="X")  # pragma: no cover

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
        return self._fresh(d)["means"][r].copy()

    def covariance_of(self, pair: str) -> np.ndarray:
        """(K, d_p, d_p) class covariances of ``pair`` (``covariance`` is the constructor param)."""
        d, r = self._locate(pair)
        return self._fresh(d)["covs"][r].copy()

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
            grp, der = self._groups[d], self._fresh(d)
            out.append(
                BeliefGroup(
                    n_features=d,
                    pairs=tuple(grp.pairs),
                    index=np.asarray([pos[p] for p in grp.pairs], dtype=int),
                    means=_view(der["means"], copy),
                    covariances=_view(der["covs"], copy),
                    counts=_view(grp.n, copy),
                    linv=_view(der["linv"], copy),
                    logdet=_view(der["logdet"], copy),
                    dof=_view(der["dof"], copy),
                    beta=_view(der["beta"], copy),
                )
            )
        return out

    # ------------------------------------------------------------------ inference
    def _embed(self, x: np.ndarray, pair: str) -> np.ndarray:
        full = np.full((x.shape[0], self.n_features_in_), np.nan)
        full[:, self._columns[pair]] = x
        return full

    def log_likelihood(self, X: Any, pair: Any, calibrated: bool = False) -> np.ndarray:
        """(N, K) log densities log p(x_n | class k, pair_n).

        ``X`` is (N, D) table rows or (N, d_p) already-selected features of one pair; ``pair`` is
        one id or (N,) ids. ``calibrated``: multiplied by each pair's ``1 / temperature_`` (what
        :meth:`log_posterior` adds up; sums over several trials stay calibrated per trial).
        """
        self._check_fitted()
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            X = X.reshape(1, -1)
        n = X.shape[0]
        K = len(self.classes_)
        rows = self._rows_of(pair, n)
        if rows is not None:  # rows of pairs of one width: no grouping by pair
            d, r_all, cols, one = rows
            if r_all is None:
                r_all = np.full(n, one)
            Z = X[:, cols] if X.shape[1] == self.n_features_in_ else X
            if Z.shape[1] == d and np.isfinite(Z).all():
                der = self._fresh(d)
                ll = rows_log_density(Z, r_all, der, _LL_CHUNK)
                return der["beta"][r_all][:, None] * ll if calibrated else ll
        pairs = (
            np.full(n, str(pair), dtype=object)
            if isinstance(pair, str)
            else np.asarray(pair).astype(str)
        )
        if pairs.shape != (n,):
            raise InputError(f"expected shape ({n},) or one str, got {pairs.shape}", field="pair")
        out = np.empty((n, K))
        split = _split_by(pairs)
        where = {p: self._locate(p) for p, _ in split}
        for d, b in _batches(split, lambda p: where[p][0]).items():  # one width at once
            r_all = b.repeat([where[p][1] for p in b.pairs])
            Z = self._gather(X, d, b)
            der = self._fresh(d)
            ll = rows_log_density(Z, r_all, der, _LL_CHUNK)
            out[b.rows] = der["beta"][r_all][:, None] * ll if calibrated else ll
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

    def log_posterior(
        self, X: Any, pair: Any, log_prior: Any | None = None, calibrated: bool = True
    ) -> np.ndarray:
        """(N, K) log P(class | x, pair); ``log_prior`` (K,) or (N, K), default uniform.

        Chain several movements by passing the previous log posterior as ``log_prior``. The
        pair's calibration temperature applies unless ``calibrated=False``.
        """
        ll = self.log_likelihood(X, pair, calibrated=calibrated)
        if log_prior is not None:
            lp = np.asarray(log_prior, dtype=float)
            if lp.shape not in ((ll.shape[1],), ll.shape):
                raise InputError(
                    f"expected shape ({ll.shape[1]},) or {ll.shape}, got {lp.shape}",
                    field="log_prior",
                )
            ll = ll + lp
        from scipy.special import logsumexp  # on use: scipy.special is slow to import

        return ll - logsumexp(ll, axis=1, keepdims=True)

    def predict_proba(
        self, X: Any, pair: Any, log_prior: Any | None = None, calibrated: bool = True
    ) -> np.ndarray:
        """(N, K) posterior probabilities over ``classes_``."""
        return np.exp(self.log_posterior(X, pair, log_prior, calibrated))

    def predict(self, X: Any, pair: Any, log_prior: Any | None = None) -> np.ndarray:
        """(N,) most probable class labels."""
        return self.classes_[np.argmax(self.log_posterior(X, pair, log_prior), axis=1)]

    def sample(self, pair: str, n: int, rng: np.random.Generator) -> np.ndarray:
        """(K, n, d_p) draws from each class density of ``pair`` (Gaussian or Student-t)."""
        d, r = self._locate(pair)
        der = self._fresh(d)
        L = np.linalg.inv(der["linv"][r])  # (K, d, d) lower factor of the shape matrix
        z = rng.standard_normal((L.shape[0], n, d))
        x = np.einsum("kij,knj->kni", L, z)
        if np.isfinite(der["dof"][r]).all():  # Student-t
            nu = der["dof"][r][:, None]
            x = x / np.sqrt(rng.chisquare(nu, size=(L.shape[0], n)) / nu)[..., None]
        return der["means"][r][:, None, :] + x

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict (lists of floats) of parameters and sufficient statistics."""
        self._check_fitted()
        pairs = []
        # one tolist per statistic and width (the same floats as one per pair, ~10x faster)
        lists = {
            d: {name: getattr(g, name).tolist() for name in _STATS} for d, g in self._groups.items()
        }
        for p in self._pairs:
            d, r = self._where[p]
            stats = lists[d]
            entry: dict[str, Any] = {"pair": p, "columns": self._columns[p].tolist()}
            for name in _STATS:
                entry[name] = stats[name][r]
            entry.update(self._learned(p))
            pairs.append(entry)
        return {
            "type": "PairBeliefs",
            "version": VERSION,
            "params": self.get_params(),
            "classes": self.classes_.tolist(),
            "n_features_in": int(self.n_features_in_),
            "pairs": pairs,
        }

    def _learned(self, p: str) -> dict[str, Any]:
        """What fitting learned about pair ``p`` beyond its statistics (kept in files)."""
        return {
            "choice": self._choice_of(p),
            "temperature": 1.0 / self._beta.get(p, 1.0),
            "cv_scores": dict(self._scores.get(p, {})),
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
            self._choice, self._beta, self._scores = {}, {}, {}
            self._stale = {}
            version = int(data.get("version", 1))
            names = _STATS if version >= 2 else _STATS_V1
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
                for name in names:
                    arr = getattr(grp, name)
                    arr[r] = np.asarray(entry[name], dtype=arr.dtype).reshape(arr.shape[1:])
                self._read_learned(p, entry)
                self._columns[p] = cols
                self._pairs.append(p)
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"malformed beliefs: {exc}", field="pairs") from None
        lw = self.shrinkage is None and "shrunk" in [self._choice_of(p) for p in self._pairs]
        if version < 2 and lw:
            raise InputError(
                "beliefs version 1 with Ledoit-Wolf shrinkage: the file lacks the fourth "
                "moments that its unit-free intensity needs; fit the beliefs again",
                field="version",
            )
        for d, grp in self._groups.items():
            self._refresh(d, np.arange(len(grp.pairs)))
        return self

    def _read_learned(self, p: str, entry: Mapping[str, Any]) -> None:
        if "choice" not in entry:  # version 1: the parameters named the density
            return
        choice, temp = entry["choice"], float(entry["temperature"])
        if (choice not in candidates(self) and self.covariance != "auto") or choice not in _LABELS:
            raise ValueError(f"pair {p!r}: choice {choice!r} is not one of {candidates(self)}")
        if not (np.isfinite(temp) and temp > 0):
            raise ValueError(f"pair {p!r}: temperature must be > 0, got {temp!r}")
        scores = {str(k): float(v) for k, v in dict(entry.get("cv_scores") or {}).items()}
        self._choice[p], self._beta[p], self._scores[p] = str(choice), 1.0 / temp, scores

    # ------------------------------------------------------------------ learned per pair
    @property
    def choice_(self) -> dict[str, str]:
        """Per pair, the density used: "full", "diag", "pooled", "shrunk", "student", ..."""
        self._check_fitted()
        return {p: self._choice_of(p) for p in self._pairs}

    @property
    def temperature_(self) -> dict[str, float]:
        """Per pair, the calibration temperature T (posteriors use log-likelihoods / T)."""
        self._check_fitted()
        return {p: 1.0 / self._beta.get(p, 1.0) for p in self._pairs}

    @property
    def cv_scores_(self) -> dict[str, dict[str, float]]:
        """Per pair, {candidate: cross-validated mean log-probability of the true class}."""
        self._check_fitted()
        return {p: dict(self._scores.get(p, {})) for p in self._pairs}

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"PairBeliefs({params})"
