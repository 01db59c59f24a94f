"""Tiny benchmark harness: median timings and aligned tables of ratios measured in one run."""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tacticli.tables import format_table


def timeit_median(fn: Callable[[], Any], repeat: int = 5, warmup: int = 0) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeat`` runs (after ``warmup`` runs)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def cpu_time(fn: Callable[[], Any]) -> tuple[float, float]:
    """(wall, process CPU) seconds of one call."""
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def print_table(title: str, rows: Sequence[Mapping[str, Any]]) -> None:
    print(f"\n## {title}\n")
    print(format_table(rows))


def verdict(ok: bool) -> str:
    return "ok" if ok else "MISSED"
