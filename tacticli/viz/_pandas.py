"""Keep pandas out of tacticli's Rerun logging (one place, guarded: :func:`deferred`).

rerun-sdk builds its Arrow arrays with ``pa.array(numpy_array)``. Before converting, pyarrow
asks its lazy pandas shim whether the array is a pandas Series, and the shim's first question
imports pandas: 0.35-0.5 s of CPU in every ``--rrd`` with pandas installed, as much as the rest
of a small ``info --rrd``, although rerun never hands pyarrow a pandas object. pyarrow has no
switch for it; what it does define is how it works without pandas, and no pandas object can
exist in a process that has not imported pandas.

So the first time a :class:`tacticli.viz.Sink` opens in a process that has not imported
pandas, the shim's first check is made with ``import pandas`` failing (for that one call
only), and the shim keeps its "no pandas" answer. The moment anything imports pandas later,
the shim is re-armed through pyarrow's public API (a post-import hook), so ``pa.array(series)``,
``pa.table(df)`` and ``to_pandas`` behave as in any other process. A process that has already
imported pandas is left alone. Not deferred: pyarrow's C++ type inference of Python sequences
(``pa.array(["a"])`` without a type, ``pa.scalar("a")``) imports pandas too and would keep a
failed import for good, so it is never blocked; tacticli's raw logging gives rerun typed arrays.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import sys
import threading
from types import ModuleType
from typing import Any

__all__ = ["deferred"]

_installed = False
_checking = False  # the shim's check is running (its lock held): the hook must not call it


def deferred() -> bool:
    """Let pyarrow's pandas shim answer "no pandas" until pandas is imported (see above);
    True if it was set up now. Idempotent; never raises."""
    if "pandas" in sys.modules or _installed:
        return False
    _install()
    return True


def _install() -> None:
    """The shim's first check made while ``import pandas`` fails (the shim keeps that answer),
    with the hook that re-arms it when pandas comes already in place behind the block.

    Another thread may import pandas during the check: the block lets it through, and the
    hook leaves the re-arming to this thread (the shim's lock is held here, and that import
    holds pandas' module lock, which the check may wait for), done once the check is over."""
    global _installed, _checking
    _installed = True
    rearm = _Rearm()
    sys.meta_path.insert(0, rearm)
    block = _Block(threading.get_ident())
    sys.meta_path.insert(0, block)
    _checking = True
    try:
        import numpy as np
        import pyarrow as pa

        pa.array(np.zeros(0))
    except Exception:  # no pyarrow, or one that fails without pandas: leave things as they are
        with contextlib.suppress(ValueError):
            sys.meta_path.remove(rearm)
        return
    finally:
        sys.meta_path.remove(block)
        _checking = False
    if "pandas" in sys.modules:  # came during the check (its hook saw _checking)
        _rearm()


def _rearm() -> None:
    """Tell pyarrow's shim that pandas is here: a public call that needs pandas makes the shim
    import it again (it is loaded now) and use it from then on."""
    with contextlib.suppress(Exception):  # a pandas pyarrow cannot use: nothing to restore
        import pyarrow as pa

        pa.array([], pa.float64()).to_pandas()


class _Block(importlib.abc.MetaPathFinder):
    """In place only during the shim's check in :func:`_install`, and only for the thread
    making it (the GIL passes between threads mid-import: another thread's ``import pandas``
    in that moment must still work)."""

    def __init__(self, thread: int):
        self._thread = thread

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> None:
        if name == "pandas" and threading.get_ident() == self._thread:
            raise ModuleNotFoundError("No module named 'pandas' (deferred by tacticli)", name=name)
        return None


class _Rearm(importlib.abc.MetaPathFinder):
    """On the first real ``import pandas``: its own spec, with a loader that re-arms the shim
    after pandas has run (a post-import hook through importlib's finder/loader protocol). It
    stays in place until pandas has actually run: ``importlib.util.find_spec("pandas")``, an
    availability check many libraries make, asks the finders too and loads nothing."""

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        if name != "pandas":
            return None
        spec = None
        for finder in sys.meta_path:  # the finders after us, as the import system would
            find = getattr(finder, "find_spec", None)
            if isinstance(finder, (_Block, _Rearm)) or find is None:
                continue
            spec = find(name, path, target)
            if spec is not None:
                break
        if spec is not None and spec.loader is not None:
            spec.loader = _RearmLoader(spec.loader)
        return spec


class _RearmLoader(importlib.abc.Loader):
    def __init__(self, loader: Any):
        self._loader = loader

    def create_module(self, spec: Any) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._loader.exec_module(module)
        module.__loader__ = self._loader  # pandas keeps no trace of the hook
        if module.__spec__ is not None:
            module.__spec__.loader = self._loader
        for finder in [f for f in sys.meta_path if isinstance(f, _Rearm)]:
            with contextlib.suppress(ValueError):
                sys.meta_path.remove(finder)
        if not _checking:  # else the thread making the check re-arms once it is over
            _rearm()

    def __getattr__(self, name: str) -> Any:  # get_source, resource readers, ...
        return getattr(self._loader, name)
