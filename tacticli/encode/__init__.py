"""Encoders: trials or feature tables in, a FeatureTable out (scikit-learn estimator contract).

- :class:`PairPCA` — per-pair PCA of baseline-subtracted frames (Scimeca eq. 1–4)
- :class:`BioTacFeatures` — compliance, texture, thermal and richer BioTac features (Xu eq. 1–3)
- :class:`PairLDA` — supervised per-pair projection (needs a task)
- :class:`PairStandardizer` — per-pair z-scores

A fitted encoder's ``to_dict()`` is stored with the table it wrote; :func:`encoder_from_dict`
rebuilds it so new trials encode the same way.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from tacticli.encode.base import PairEncoder, PairMap, flatten_trials, trial_frames
from tacticli.encode.pca import PairPCA
from tacticli.encode.standard import PairStandardizer
from tacticli.errors import FormatError, InputError

if TYPE_CHECKING:
    from tacticli.encode.biotac import BioTacFeatures
    from tacticli.encode.lda import PairLDA

# imported on use: scipy.signal and sklearn's LDA cost `encode pca` half a second
_LAZY = {"BioTacFeatures": "tacticli.encode.biotac", "PairLDA": "tacticli.encode.lda"}
_CLASS_OF = {
    "pca": "PairPCA",
    "biotac": "BioTacFeatures",
    "lda": "PairLDA",
    "standard": "PairStandardizer",
}
ENCODERS = tuple(_CLASS_OF)  # the kinds, in the order the CLI lists them


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _encoder_class(kind: str) -> type:
    name = _CLASS_OF[kind]
    return globals().get(name) or __getattr__(name)


def make_encoder(method: str, **options: Any) -> PairEncoder | BioTacFeatures:
    """An unfitted encoder from the options of ``tacticli encode METHOD`` (and of a recipe's
    encode step), spelled as there: ``components`` (n_components), ``length`` "truncate",
    "resample" or a frame count, ``electrodes`` "18", "E7,E8" or "all". None keeps a default.
    """
    if method not in ENCODERS:
        raise InputError(f"expected one of {', '.join(ENCODERS)}, got {method!r}", field="method")
    kw = {("n_components" if k == "components" else k): v for k, v in options.items()}
    kw = {k: v for k, v in kw.items() if v is not None}
    length = kw.get("length")
    if isinstance(length, str) and length.strip().isdigit():
        kw["length"] = int(length)
    electrodes = kw.get("electrodes")
    if isinstance(electrodes, int):
        kw["electrodes"] = (electrodes,)
    elif isinstance(electrodes, str) and electrodes.strip().lower() == "all":
        kw["electrodes"] = "all"
    elif isinstance(electrodes, str):
        try:
            kw["electrodes"] = tuple(
                int(e.strip()) for e in electrodes.upper().replace("E", "").split(",")
            )
        except ValueError:
            raise InputError(
                f"expected 1-based electrode numbers such as 18 or E7,E8, or 'all', got "
                f"{electrodes!r}",
                field="electrodes",
            ) from None
    return _encoder_class(method)(**kw)


def encoder_from_dict(d: Mapping[str, Any]) -> PairEncoder | BioTacFeatures:
    """Rebuild a fitted encoder from its ``to_dict()`` (as saved with a features table)."""
    kind = d.get("kind") if isinstance(d, Mapping) else None
    if kind not in ENCODERS:
        raise FormatError(
            f"unknown encoder kind {kind!r} (known: {', '.join(ENCODERS)})", field="encoder"
        )
    return _encoder_class(kind).from_dict(d)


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
    "make_encoder",
    "trial_frames",
]
