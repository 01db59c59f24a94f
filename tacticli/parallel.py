"""Fan independent runs out through joblib: in this process, local processes, or a Dask cluster.

A *runner* is ``runner(fn, tasks) -> [fn(*args) for args in tasks]`` with the results in task
order, whatever executes them; :mod:`tacticli.replay` takes one. Results do not depend on the
backend because every run carries its own seed (a ``numpy.random.SeedSequence`` child).

- ``backend="sequential"`` (the default for ``jobs=1``): a plain loop in this process.
- ``"loky"`` (the default for ``jobs != 1``): local worker processes, ``jobs`` of them (-1: one
  per core); ``"threading"``: threads (only useful when the work releases the GIL).
- ``"dask"``: joblib's Dask backend on a ``distributed.Client``: ``scheduler`` is an address
  (``tcp://host:8786``; a client is opened and closed around the runs), a ``Client`` (used as
  is), or None (the current default client, e.g. one made from an in-process ``LocalCluster``).

``on_result(result)`` is called once per finished run, in task order, as the results stream in
(joblib's ``return_as="generator"``), which is what drives a progress bar.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import joblib

from tacticli.errors import InputError

BACKENDS = ("sequential", "loky", "threading", "dask")
CONNECT_TIMEOUT_S = 10.0  # how long to wait for a Dask scheduler before giving up


def check_settings(jobs: int = 1, backend: str | None = None, scheduler: Any | None = None) -> str:
    """The backend these settings select; InputError if they do not make sense together."""
    if backend is None:
        backend = "dask" if scheduler is not None else ("sequential" if jobs == 1 else "loky")
    if backend not in BACKENDS:
        raise InputError(f"expected a backend among {BACKENDS}, got {backend!r}", field="backend")
    if jobs == 0 or jobs < -1:
        raise InputError(f"expected jobs >= 1 or -1 (all cores), got {jobs}", field="jobs")
    cap = 4 * (os.cpu_count() or 1)
    if jobs > cap:  # more workers than that only thrash (and each holds a copy of the data)
        raise InputError(
            f"expected at most 4 x {cap // 4} cores = {cap} jobs, got {jobs} (-1: all cores)",
            field="jobs",
        )
    if scheduler is not None and backend != "dask":
        raise InputError("a scheduler address needs --backend dask", field="scheduler")
    return backend


@contextlib.contextmanager
def _dask_client(scheduler: Any) -> Iterator[Any]:
    try:
        from distributed import Client, get_client
    except ImportError as exc:  # an optional extra
        raise InputError(
            "the dask backend needs dask[distributed]: pip install 'tacticli[dask]'",
            field="backend",
        ) from exc
    if isinstance(scheduler, Client):
        yield scheduler
        return
    if scheduler is None:
        try:
            yield get_client()
        except ValueError:
            raise InputError(
                "the dask backend needs a scheduler address (--scheduler tcp://host:8786) "
                "or a running client",
                field="scheduler",
            ) from None
        return
    try:
        client = Client(str(scheduler), timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise InputError(
            f"cannot reach the Dask scheduler at {scheduler} ({exc})", field="scheduler"
        ) from None
    try:
        yield client
    finally:
        client.close()


def run(
    fn: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    *,
    jobs: int = 1,
    backend: str | None = None,
    scheduler: Any | None = None,
    on_result: Callable[[Any], None] | None = None,
) -> list[Any]:
    """``[fn(*args) for args in tasks]`` on the chosen backend (module docstring)."""
    backend = check_settings(jobs, backend, scheduler)
    tasks = list(tasks)
    out: list[Any] = []
    if backend == "sequential":
        for args in tasks:
            out.append(fn(*args))
            if on_result is not None:
                on_result(out[-1])
        return out
    call = joblib.delayed(fn)
    if backend == "dask":
        with (
            _dask_client(scheduler) as client,
            joblib.parallel_config(backend="dask", client=client),
        ):
            results = joblib.Parallel(n_jobs=-1, return_as="generator")(call(*a) for a in tasks)
            for r in results:
                out.append(r)
                if on_result is not None:
                    on_result(r)
        return out
    results = joblib.Parallel(n_jobs=jobs, backend=backend, return_as="generator")(
        call(*a) for a in tasks
    )
    for r in results:
        out.append(r)
        if on_result is not None:
            on_result(r)
    return out


def runner(
    jobs: int = 1,
    backend: str | None = None,
    scheduler: Any | None = None,
    on_result: Callable[[Any], None] | None = None,
) -> Callable[[Callable[..., Any], Sequence[tuple[Any, ...]]], list[Any]]:
    """A runner for :mod:`tacticli.replay` with these settings (see :func:`run`).

    The settings are checked now, before any work starts."""
    check_settings(jobs, backend, scheduler)

    def _run(fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> list[Any]:
        return run(fn, tasks, jobs=jobs, backend=backend, scheduler=scheduler, on_result=on_result)

    return _run
