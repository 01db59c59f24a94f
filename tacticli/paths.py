"""Where shared datasets and caches live."""

from __future__ import annotations

import os
from pathlib import Path

_PACKAGE_ROOT = Path(__file__).resolve().parent.parent


def shared_dir() -> Path:
    """The shared folder (``$TACTICLI_SHARED``, else ``../shared`` beside the checkout)."""
    env = os.environ.get("TACTICLI_SHARED")
    if env:
        return Path(env).expanduser()
    for candidate in (_PACKAGE_ROOT.parent / "shared", Path.cwd().parent / "shared"):
        if candidate.is_dir():
            return candidate
    return _PACKAGE_ROOT.parent / "shared"


def datasets_dir() -> Path:
    """The real datasets (``<shared>/datasets``)."""
    return shared_dir() / "datasets"


def cache_dir() -> Path:
    """Decoded-array cache (``$TACTICLI_CACHE``, else ``~/.cache/tacticli``)."""
    env = os.environ.get("TACTICLI_CACHE")
    base = Path(env).expanduser() if env else Path.home() / ".cache" / "tacticli"
    return base
