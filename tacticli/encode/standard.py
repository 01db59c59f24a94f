"""Per-pair standardisation: z-scores with the training trials' mean and standard deviation."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from tacticli.encode.base import PairEncoder
from tacticli.features import FeatureTable


class PairStandardizer(PairEncoder):
    """scikit-learn's ``StandardScaler`` per pair (a constant column stays constant: scale 1).

    On a FeatureTable the output columns keep their input names; on trials it standardises
    every flattened frame value (params as in :class:`PairPCA`)."""

    kind: ClassVar[str] = "standard"

    def __init__(
        self, baseline: str = "first", length: str | int = "truncate", stream: str | None = None
    ):
        self.baseline = baseline
        self.length = length
        self.stream = stream

    def _fit_pair(
        self, X: np.ndarray, y: np.ndarray | None, pair: str
    ) -> tuple[Any, dict[str, Any]]:
        from sklearn.preprocessing import StandardScaler  # on use: a second to import

        model = StandardScaler().fit(X)
        return model, {"mean": model.mean_.tolist(), "scale": model.scale_.tolist()}

    def _names(self, pair: str, k: int, source: FeatureTable | None) -> list[str]:
        names = (
            source.names_for(pair) if source is not None else list(self.source_names_.get(pair, ()))
        )
        return names if len(names) == k else [f"z{i + 1}" for i in range(k)]
