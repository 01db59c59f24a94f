"""Aligned plain-text tables, shared by the CLI, recipe reports and benchmarks."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np


def _fmt(v: Any) -> str:
    if isinstance(v, float | np.floating):
        return f"{v:.4g}"
    return str(v)


def format_table(rows: Sequence[Mapping[str, Any]], columns: Iterable[str] | None = None) -> str:
    """Rows of dicts as an aligned plain-text table (numbers right-aligned)."""
    if not rows:
        return "(no rows)"
    cols = list(columns) if columns is not None else list(rows[0])
    cells = [[_fmt(r.get(c, "")) for c in cols] for r in rows]
    numeric = [
        all(isinstance(r.get(c), int | float | np.number) for r in rows if r.get(c) is not None)
        for c in cols
    ]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]

    def line(values: Sequence[str]) -> str:
        return "  ".join(
            v.rjust(w) if num else v.ljust(w)
            for v, w, num in zip(values, widths, numeric, strict=True)
        ).rstrip()

    out = [line(cols), line(["-" * w for w in widths])]
    out += [line(row) for row in cells]
    return "\n".join(out)


def confusion_counts(rows: Sequence[Mapping[str, Any]], classes: Sequence[Any]) -> np.ndarray:
    """(K, K) int counts of ``classify`` rows, row = the true class, column = the predicted one;
    rows without a truth among ``classes`` are left out."""
    pos = {str(c): k for k, c in enumerate(classes)}
    counts = np.zeros((len(classes), len(classes)), dtype=np.int64)
    for r in rows:
        t, p = r.get("true"), r.get("predicted")
        if t is not None and str(t) in pos and str(p) in pos:
            counts[pos[str(t)], pos[str(p)]] += 1
    return counts


def confusion_rows(counts: np.ndarray, classes: Sequence[Any]) -> list[dict[str, Any]]:
    """A confusion matrix as table rows: ``true`` then one column per predicted class."""
    names = [str(c) for c in classes]
    return [
        {"true \\ predicted": t, **{p: int(n) for p, n in zip(names, row, strict=True)}}
        for t, row in zip(names, counts, strict=True)
    ]
