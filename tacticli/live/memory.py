"""The robot's memory during supervised live sessions: the beliefs file, updated atomically after
every labelled presentation, and an append-only journal beside it (``<beliefs>.journal``, one JSON
line per update, flushed to disk before the beliefs file is rewritten), so a crash loses no
labelled trial: :func:`open_memory` replays the journal lines the beliefs file does not hold yet.

A line is ``{"decay": f}`` (forgetting at a session's start, ``--half-life``) or ``{"session",
"presentation", "label", "trials", "pairs", "X"}`` (trials that join memory under ``label``).
The beliefs' meta counts the lines applied (``journal_applied``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.errors import FormatError


class Memory:
    """Beliefs in memory, their file and journal (module docstring)."""

    def __init__(self, path: Path, beliefs: Any, meta: dict[str, Any]) -> None:
        self.path = Path(path)
        self.beliefs = beliefs
        self.meta = meta
        self.journal = self.path.with_name(self.path.name + ".journal")

    @property
    def applied(self) -> int:
        return int(self.meta.get("journal_applied", 0))

    def _append(self, entry: dict[str, Any]) -> None:
        with open(self.journal, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(entry, allow_nan=False) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def _save(self) -> None:
        from tacticli.beliefs import write_beliefs

        write_beliefs(self.path, self.beliefs, **self.meta)

    def decay(self, factor: float, learn: Any = None) -> None:
        """Forget: every trial's weight times ``factor`` (journalled, then saved)."""
        self._append({"decay": factor})
        (learn or self.beliefs.decay)(factor)
        self.meta["journal_applied"] = self.applied + 1
        self._save()

    def add(self, entry: dict[str, Any], learn: Any = None) -> None:
        """Trials joining memory: journalled first, then learned, then the file rewritten."""
        self._append(entry)
        _learn(self.beliefs, entry, learn)
        self.meta["journal_applied"] = self.applied + 1
        self._save()


def _learn(beliefs: Any, entry: dict[str, Any], learn: Any = None) -> None:
    if "decay" in entry:
        beliefs.decay(float(entry["decay"]))
        return
    X = np.asarray(entry["X"], float)
    labels = np.full(len(X), entry["label"], dtype=object)
    pairs = np.asarray(entry["pairs"], dtype=object)
    if learn is not None:
        learn(X, labels, pairs)
    else:
        beliefs.partial_fit(X, labels, pairs)


def open_memory(path: str | Path) -> tuple[Memory, int]:
    """The beliefs at ``path`` with every journal line they miss applied (and saved); (memory,
    lines restored)."""
    from tacticli.beliefs import read_beliefs

    beliefs, meta = read_beliefs(path)
    mem = Memory(Path(path), beliefs, meta)
    if not mem.journal.exists():
        return mem, 0
    lines = mem.journal.read_text(encoding="utf-8").splitlines()
    entries = []
    for i, line in enumerate(lines):
        try:
            entries.append(json.loads(line))
        except ValueError:
            if i == len(lines) - 1:
                break  # a line cut by a crash while it was written: never applied
            raise FormatError("not a JSON line", path=mem.journal, field=f"line {i + 1}") from None
    todo = entries[mem.applied :]
    for e in todo:
        _learn(beliefs, e)
    if todo:
        meta["journal_applied"] = mem.applied + len(todo)
        mem._save()
    return mem, len(todo)
