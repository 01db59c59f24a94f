"""Writing a file so that readers see the old one or the whole new one, never a part."""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Callable
from typing import IO, Any


def write_atomic(
    path: str | os.PathLike[str], write: Callable[[IO[Any]], Any], *, binary: bool
) -> None:
    """``write(fh)`` into a temporary file beside ``path``, sync it, then rename it to ``path``.

    Any error, Ctrl-C included, removes the temporary file and leaves ``path`` as it was;
    an ``OSError`` reaches the caller, which knows what to call the file in its message.
    """
    target = os.path.abspath(os.fspath(path))
    folder, name = os.path.split(target)
    tmp = os.path.join(folder, f".{name}.{secrets.token_hex(4)}.tmp")
    # os.open rather than mkstemp: the file gets the umask's permissions, not 0600
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    try:
        with open(fd, "wb") if binary else open(fd, "w", encoding="utf-8") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())  # the rename must not overtake the data after a power cut
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
