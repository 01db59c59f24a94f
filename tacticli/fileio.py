"""Writing a file so that readers see the old one or the whole new one, never a part.

Every command that writes a file goes through here: ``write_atomic`` for content made in one
go, ``atomic_output`` for a file handle written as work proceeds, ``TempFile`` for writers that
own their file (the MCAP writer). Each writes a uniquely named temporary
file beside the target, syncs it and renames it onto the target; any failure, Ctrl-C included,
removes the temporary file and leaves the target as it was. ``check_output`` turns a target that
cannot be a file (a folder, a missing or unwritable place) into a one-line error before any work.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from tacticli.errors import InputError, OutputError


class TempFile:
    """A new file beside ``target`` under a unique name (``.<name>.<hex>.tmp``, or
    ``<name>.<hex><suffix>`` when ``suffix`` is given, for files a user may need to find after a
    crash); ``commit`` syncs it and renames it onto ``target``, ``discard`` removes it."""

    def __init__(self, target: str | os.PathLike[str], *, suffix: str | None = None):
        self.target = os.path.abspath(os.fspath(target))
        folder, name = os.path.split(self.target)
        tag = secrets.token_hex(4)
        tmp_name = f".{name}.{tag}.tmp" if suffix is None else f"{name}.{tag}{suffix}"
        self.path = os.path.join(folder, tmp_name)
        # os.open rather than mkstemp: the file gets the umask's permissions, not 0600
        self.fd = os.open(
            self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666
        )

    def commit(self, fh: IO[Any] | None = None) -> None:
        """Flush ``fh`` (the handle over ``fd``, if any), sync, rename onto the target."""
        if fh is not None:
            fh.flush()
        os.fsync(self.fd)  # the rename must not overtake the data after a power cut
        if fh is not None:
            fh.close()
        else:
            os.close(self.fd)
        os.replace(self.path, self.target)
        _sync_folder(os.path.dirname(self.target))

    def discard(self, fh: IO[Any] | None = None) -> None:
        """Close and remove the temporary file; never raises."""
        with contextlib.suppress(OSError):
            if fh is not None:
                fh.close()
            else:
                os.close(self.fd)
        with contextlib.suppress(OSError):
            os.unlink(self.path)


def _sync_folder(folder: str) -> None:
    """Make the rename itself durable (POSIX: sync the folder's entry table)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(fd)
    finally:
        os.close(fd)


def _open(tmp: TempFile, binary: bool, newline: str | None) -> IO[Any]:
    try:
        if binary:
            return open(tmp.fd, "wb")
        return open(tmp.fd, "w", encoding="utf-8", newline=newline)
    except BaseException:
        tmp.discard()
        raise


def write_atomic(
    path: str | os.PathLike[str],
    write: Callable[[IO[Any]], Any],
    *,
    binary: bool,
    newline: str | None = None,
) -> None:
    """``write(fh)`` into a temporary file beside ``path``, sync it, then rename it to ``path``.

    Any error, Ctrl-C included, removes the temporary file and leaves ``path`` as it was;
    an ``OSError`` reaches the caller, which knows what to call the file in its message.
    """
    made: list[tuple[TempFile, IO[Any] | None]] = []
    try:
        tmp, fh = _create(path, binary, newline, made)
        write(fh)
        tmp.commit(fh)
    except BaseException:
        _discard(made)
        raise


def _create(
    path: str | os.PathLike[str],
    binary: bool,
    newline: str | None,
    made: list[tuple[TempFile, IO[Any] | None]],
) -> tuple[TempFile, IO[Any]]:
    """A temporary file beside ``path`` and its handle, made with Ctrl-C held back and noted in
    ``made`` (the caller's ``try`` removes what it holds) before any Ctrl-C can land: one just
    after the file appeared, even between this return and the caller's next line, would
    otherwise leave it behind with nobody to remove it."""
    with _interrupts_held():
        tmp = TempFile(path)
        made.append((tmp, None))
        fh = _open(tmp, binary, newline)
        made[-1] = (tmp, fh)
    return tmp, fh


def _discard(made: list[tuple[TempFile, IO[Any] | None]]) -> None:
    for tmp, fh in made:
        tmp.discard(fh)


@contextlib.contextmanager
def atomic_output(
    path: str | os.PathLike[str],
    *,
    binary: bool = False,
    newline: str | None = None,
    what: str = "cannot write",
) -> Iterator[IO[Any]]:
    """``with atomic_output(p) as fh:`` writes ``p`` atomically (see ``write_atomic``); an
    ``OSError`` (disk full, no permission, no such folder) becomes a one-line
    :class:`OutputError` naming ``p``."""
    made: list[tuple[TempFile, IO[Any] | None]] = []
    try:
        tmp, fh = _create(path, binary, newline, made)
        yield fh
        tmp.commit(fh)
    except OSError as exc:
        _discard(made)
        raise output_error(exc, path, what) from None
    except BaseException:
        _discard(made)
        raise


def write_pair(files: list[tuple[str | os.PathLike[str], bytes]]) -> None:
    """Write files that belong together (a table and its sidecar) atomically each, renamed one
    after the other with Ctrl-C held back in between, so no interrupt leaves a mixed pair.
    The last one named is renamed last; an ``OSError`` becomes an :class:`OutputError`."""
    temps: list[TempFile] = []
    current: str | os.PathLike[str] = files[0][0]
    try:
        for path, data in files:
            current = path
            with _interrupts_held():  # the file is in ``temps`` (removed below) before Ctrl-C
                tmp = TempFile(path)
                temps.append(tmp)
            view = memoryview(data)
            while view:
                view = view[os.write(tmp.fd, view) :]
            os.fsync(tmp.fd)
        with _interrupts_held():
            for tmp in temps:
                current = tmp.target
                tmp.commit()
                temps = temps[1:]
    except OSError as exc:
        raise output_error(exc, current) from None
    finally:
        for tmp in temps:
            tmp.discard()


@contextlib.contextmanager
def _interrupts_held(*, raise_after: bool = True) -> Iterator[list[int]]:
    """Ctrl-C during the block is raised after it (main thread only; elsewhere a no-op).
    With ``raise_after=False`` it is only noted in the yielded list, for the caller to raise."""
    import signal
    import threading

    got: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield got
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    try:
        yield got
    finally:
        signal.signal(signal.SIGINT, previous)
    if got and raise_after:
        raise KeyboardInterrupt


def output_error(
    exc: OSError, path: str | os.PathLike[str], what: str = "cannot write"
) -> OutputError:
    """A one-line error for a failed write of ``path`` (disk full, permissions, a folder)."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.errno == errno.ENOSPC:
        reason = "no space left on device"
    err = OutputError(f"{what}: {reason}", path=path)
    err.reason = f"{what}: {reason}"
    return err


def check_output(path: str | os.PathLike[str], *, field: str = "-o", create: bool = True) -> Path:
    """``path`` as a file to write, checked before any work: not a folder, in a folder that
    exists or can be made (made when ``create``). Returns it as a Path."""
    p = Path(path)
    if p.is_dir():
        raise InputError("is a folder; expected a file name", path=p, field=field)
    if not p.name or p.name in (".", ".."):
        raise InputError("expected a file name", path=p, field=field)
    parent = p.parent
    existing = next((a for a in (parent, *parent.parents) if a.exists()), None)
    if existing is not None and not existing.is_dir():
        raise InputError("is not a folder", path=existing, field=field)
    if create:
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise output_error(exc, parent, "cannot create folder") from None
    return p


__all__ = ["TempFile", "atomic_output", "check_output", "output_error", "write_atomic"]
