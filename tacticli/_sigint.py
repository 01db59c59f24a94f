"""Ctrl-C at any moment is one line, exit 130: the handler of the console script.

Python raises KeyboardInterrupt wherever SIGINT finds it, so a Ctrl-C while click, numpy or a
command module is still importing (or while the interpreter shuts down) used to print a
traceback from deep inside an import. :func:`tacticli._entry.main` installs a handler
(:func:`install`) before importing anything heavy: outside a command's body it prints
``interrupted`` and exits 130 at once (nothing has been written then). While a command runs
(:func:`command_body`, entered by the CLI), SIGINT raises KeyboardInterrupt as usual, so the
command finishes or removes what it was writing; the CLI turns it into ``interrupted`` and exit
130. Only the interpreter's own start-up, before :mod:`tacticli._entry`'s first line, is out of
reach.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_installed = False


def _exit_at_once(signum: int, frame: object) -> None:
    try:
        os.write(2, b"interrupted\n")
    finally:
        os._exit(130)


def install() -> None:
    """SIGINT exits 130 with one line, from now on (main thread only)."""
    global _installed
    signal.signal(signal.SIGINT, _exit_at_once)
    _installed = True


@contextmanager
def command_body() -> Iterator[None]:
    """SIGINT raises KeyboardInterrupt inside (the command cleans up); outside, exit at once."""
    if not _installed or threading.current_thread() is not threading.main_thread():
        yield
        return
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, _exit_at_once)
