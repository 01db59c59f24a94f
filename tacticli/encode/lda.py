"""Per-pair linear discriminant analysis: a supervised projection (needs a task).

scikit-learn's ``LinearDiscriminantAnalysis`` per (movement, morphology) pair, fitted on the
trials labelled for ``task``; keeps ``n_components`` ≤ K−1 discriminant directions (default all).
Unlabelled trials are left out of the fit but still transformed. Evaluate an LDA encoding only with
re-encoding inside each split: an LDA fitted on all trials has seen the test labels.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis

from tacticli.encode.base import PairEncoder
from tacticli.errors import InputError


class PairLDA(PairEncoder):
    """One LDA per pair. ``solver`` and ``shrinkage`` are scikit-learn's (``lsqr`` cannot
    transform, so only ``svd`` and ``eigen``); the other params as in :class:`PairPCA`."""

    kind: ClassVar[str] = "lda"
    supervised: ClassVar[bool] = True
    prefix: ClassVar[str] = "ld"

    def __init__(
        self,
        task: str | None = None,
        n_components: int | None = None,
        solver: str = "svd",
        shrinkage: float | str | None = None,
        baseline: str = "first",
        length: str | int = "truncate",
        stream: str | None = None,
    ):
        self.task = task
        self.n_components = n_components
        self.solver = solver
        self.shrinkage = shrinkage
        self.baseline = baseline
        self.length = length
        self.stream = stream

    def _fit_pair(
        self, X: np.ndarray, y: np.ndarray | None, pair: str
    ) -> tuple[Any, dict[str, Any]]:
        if self.solver not in ("svd", "eigen"):
            raise InputError(
                "solver must be 'svd' or 'eigen' (lsqr has no transform)", field="solver"
            )
        classes = sorted(set(y.tolist()))
        k_max = min(len(classes) - 1, X.shape[1])
        k = k_max if self.n_components is None else int(self.n_components)
        if not 1 <= k <= k_max:
            raise InputError(
                f"pair {pair}: LDA keeps at most {k_max} components for {len(classes)} classes",
                field="n_components",
            )
        model = LinearDiscriminantAnalysis(
            n_components=k, solver=self.solver, shrinkage=self.shrinkage
        ).fit(X, y.astype(str))
        ratio = getattr(model, "explained_variance_ratio_", None)
        info = {"classes": classes}
        if ratio is not None:
            info["explained_variance_ratio"] = np.asarray(ratio)[:k].tolist()
        return model, info
