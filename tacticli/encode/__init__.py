"""Encoders: trials or feature tables in, a FeatureTable out (scikit-learn estimator contract).

- :class:`PairPCA` — per-pair PCA of baseline-subtracted frames (Scimeca eq. 1–4)
- :class:`BioTacFeatures` — compliance, texture, thermal and richer BioTac features (Xu eq. 1–3)
- :class:`PairLDA` — supervised per-pair projection (needs a task)
- :class:`PairStandardizer` — per-pair z-scores

A fitted encoder's ``to_dict()`` is stored with the table it wrote; :func:`encoder_from_dict`
rebuilds it so new trials encode the same way.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from tacticli.encode.base import PairEncoder, PairMap, flatten_trials, trial_frames
from tacticli.encode.biotac import BioTacFeatures
from tacticli.encode.lda import PairLDA
from tacticli.encode.pca import PairPCA
from tacticli.encode.standard import PairStandardizer
from tacticli.errors import FormatError

ENCODERS: dict[str, type] = {
    "pca": PairPCA,
    "biotac": BioTacFeatures,
    "lda": PairLDA,
    "standard": PairStandardizer,
}


def encoder_from_dict(d: Mapping[str, Any]) -> PairEncoder | BioTacFeatures:
    """Rebuild a fitted encoder from its ``to_dict()`` (as saved with a features table)."""
    kind = d.get("kind") if isinstance(d, Mapping) else None
    if kind not in ENCODERS:
        raise FormatError(
            f"unknown encoder kind {kind!r} (known: {', '.join(ENCODERS)})", field="encoder"
        )
    return ENCODERS[kind].from_dict(d)


__all__ = [
    "ENCODERS",
    "BioTacFeatures",
    "PairEncoder",
    "PairLDA",
    "PairMap",
    "PairPCA",
    "PairStandardizer",
    "encoder_from_dict",
    "flatten_trials",
    "trial_frames",
]
