"""Where shared datasets and caches live."""

from __future__ import annotations

import os
import stat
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


def private_dir(path: str | os.PathLike[str]) -> Path:
    """``path`` as a folder only this user may write: created with mode 0700 (parents too);
    a StoreError if it exists but another user owns it or others may write to it, because
    what tacticli reads back from its caches must be what it wrote itself."""
    from tacticli.errors import StoreError

    p = Path(path).expanduser()
    try:
        p.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = p.lstat()
    except OSError as exc:
        raise StoreError(f"cannot create cache folder: {exc.strerror}", path=p) from exc
    getuid = getattr(os, "getuid", None)
    if not stat.S_ISDIR(st.st_mode):
        raise StoreError("cache folder is not a folder (a link or a file)", path=p)
    if getuid is not None and st.st_uid != getuid():
        raise StoreError("cache folder belongs to another user", path=p)
    if st.st_mode & 0o022:
        raise StoreError("cache folder is writable by others (chmod 700 it)", path=p)
    return p
