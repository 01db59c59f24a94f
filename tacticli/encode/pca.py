"""Per-pair PCA (Scimeca et al. 2020, eq. 1–4).

Per (movement, morphology) pair: each trial's frames minus its first frame, flattened to D
values, min-max scaled with the training trials' statistics, projected on the top principal
components of the training trials (2 by default). The fit is exactly scikit-learn's
``MinMaxScaler`` then ``PCA(svd_solver="full")`` (which also centres; eq. 4 projects uncentred
rows, a constant shift of every point that changes no classification), written out in numpy:
two column reductions and one ``numpy.linalg.svd`` (LAPACK gesdd, the routine scikit-learn calls
through scipy), with scikit-learn's sign convention (each component's largest entry positive).
Importing scikit-learn costs about a second (``sklearn.base`` pulls in scipy.stats and pandas),
twice the whole fit on the real Scimeca data; ``tests/encode/test_pca.py`` checks the result
against scikit-learn. Stored as the equivalent affine map (see ``base``).

"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from tacticli.encode.base import PairEncoder
from tacticli.errors import InputError


class PairPCA(PairEncoder):
    """One PCA per pair.

    ``n_components``: dimensions kept (2); ``baseline``: ``"first"`` subtracts each trial's first
    frame (eq. 1's input), ``"none"`` keeps the frames as recorded; ``length``: how trials of
    different lengths are brought to one (see ``tacticli.encode.base``); ``stream``: one stream
    key to use instead of every sensor stream. On a FeatureTable it is a plain min-max + PCA of
    the feature columns.
    """

    kind: ClassVar[str] = "pca"
    prefix: ClassVar[str] = "pc"

    def __init__(
        self,
        n_components: int = 2,
        baseline: str = "first",
        length: str | int = "truncate",
        stream: str | None = None,
    ):
        self.n_components = n_components
        self.baseline = baseline
        self.length = length
        self.stream = stream

    def _fit_pair(
        self, X: np.ndarray, y: np.ndarray | None, pair: str
    ) -> tuple[Any, dict[str, Any]]:
        k = int(self.n_components)
        if k < 1 or k > min(X.shape):
            raise InputError(
                f"pair {pair}: cannot keep {k} components from {X.shape[0]} trials "
                f"of {X.shape[1]} values",
                field="n_components",
            )
        if not np.isfinite(X).all():
            raise InputError(
                f"pair {pair}: values that are not finite (NaN or inf) in the training data",
                field="X",
            )
        scale, offset = min_max_scaling(X)
        Z = X * scale + offset
        mean = Z.mean(axis=0)
        _, s, vt = np.linalg.svd(Z - mean, full_matrices=False)
        vt *= np.sign(vt[np.arange(len(vt)), np.abs(vt).argmax(axis=1)])[:, None]
        components = vt[:k]
        variance = s**2 / (X.shape[0] - 1)
        # z = ((x * scale + offset) - mean) @ Cᵀ, the two fitted steps as one affine map
        matrix = scale[:, None] * components.T
        bias = (offset - mean) @ components.T
        info = {
            "explained_variance_ratio": (variance[:k] / variance.sum()).tolist(),
            "data_min": X.min(axis=0).tolist(),
            "data_max": X.max(axis=0).tolist(),
        }
        return (matrix, bias), info


def min_max_scaling(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(scale, offset) mapping each column of X (N, D) onto [0, 1] (``x * scale + offset``);
    a constant column (range below 10 machine epsilons) keeps scale 1, as scikit-learn's
    ``MinMaxScaler`` does."""
    lo = X.min(axis=0)
    span = X.max(axis=0) - lo
    span[span < 10 * np.finfo(float).eps] = 1.0
    scale = 1.0 / span
    return scale, -lo * scale
