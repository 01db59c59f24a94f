"""Row grouping shared by the beliefs: rows split by pair, pairs batched by feature width."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


def _split_by(keys: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """(key, row indices) per unique key, sorted by key, in one sort instead of one scan per key."""
    uniq, inv = np.unique(keys, return_inverse=True)
    order = np.argsort(inv, kind="stable")
    ends = np.cumsum(np.bincount(inv, minlength=len(uniq))).tolist()
    # slices, not np.split: this runs once per belief update and np.split costs µs per piece
    return [(k, order[a:b]) for k, a, b in zip(uniq.tolist(), [0, *ends[:-1]], ends, strict=True)]


@dataclass(frozen=True)
class _Batch:
    """Rows of several pairs of one feature width, concatenated pair after pair."""

    pairs: list[str]
    rows: np.ndarray  # (N,) indices into the caller's rows
    lens: list[int]  # rows per pair

    def repeat(self, per_pair: Any) -> np.ndarray:
        """One value (or row) per pair -> one per batch row."""
        return np.repeat(np.asarray(per_pair), self.lens, axis=0)

    def pair_of(self, i: int) -> str:
        """The pair that batch row ``i`` belongs to."""
        return self.pairs[int(np.searchsorted(np.cumsum(self.lens), i, side="right"))]


def _batches(split: list[tuple[str, np.ndarray]], width: Callable[[str], int]) -> dict[int, _Batch]:
    """:func:`_split_by`'s groups batched by feature width, pairs in the order given."""
    by_d: dict[int, list[tuple[str, np.ndarray]]] = {}
    for p, rows in split:
        by_d.setdefault(width(p), []).append((p, rows))
    return {
        d: _Batch(
            [p for p, _ in items],
            np.concatenate([rows for _, rows in items]),
            [len(rows) for _, rows in items],
        )
        for d, items in by_d.items()
    }


def _view(a: np.ndarray, copy: bool) -> np.ndarray:
    if copy:
        return a.copy()
    v = a.view()
    v.flags.writeable = False
    return v
