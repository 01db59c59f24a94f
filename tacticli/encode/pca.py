"""Per-pair PCA (Scimeca et al. 2020, eq. 1–4).

Per (movement, morphology) pair: each trial's frames minus its first frame, flattened to D
values, min-max scaled with the training trials' statistics, projected on the top principal
components of the training trials (2 by default). The fit is scikit-learn's ``MinMaxScaler``
then ``PCA`` (which also centres; eq. 4 projects uncentred rows, a constant shift of every point
that changes no classification). Stored as the equivalent affine map (see ``base``).

"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from sklearn.decomposition import PCA
from sklearn.preprocessing import MinMaxScaler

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
        scaler = MinMaxScaler().fit(X)
        pca = PCA(n_components=k, svd_solver="full").fit(scaler.transform(X))
        # z = ((x * scale + min) - mean) @ Cᵀ, the two fitted steps as one affine map
        matrix = scaler.scale_[:, None] * pca.components_.T
        bias = (scaler.min_ - pca.mean_) @ pca.components_.T
        info = {
            "explained_variance_ratio": pca.explained_variance_ratio_.tolist(),
            "data_min": scaler.data_min_.tolist(),
            "data_max": scaler.data_max_.tolist(),
        }
        return (matrix, bias), info
