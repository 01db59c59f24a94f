"""tacticli: tactile exploration studies from the shell, with results in Rerun.

From Python, ``import tacticli as tl`` gives the functions of :mod:`tacticli.api` (``tl.simulate``,
``tl.open_session``, ``tl.read_table``, ``tl.encode_trials``, ``tl.fit_beliefs``, ``tl.rank``,
``tl.classify``, ``tl.replay_coopt``, ``tl.replay_identify``), imported on first use so that the
command line starts fast.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

_API = (
    "Session",
    "classify",
    "encode_trials",
    "fit_beliefs",
    "open_session",
    "rank",
    "read_table",
    "replay_coopt",
    "replay_identify",
    "simulate",
    "write_table",
)
__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    if name in _API:
        from tacticli import api

        return getattr(api, name)
    raise AttributeError(f"module 'tacticli' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
