"""Importers: recordings made elsewhere -> tacticli MCAP sessions (DESIGN §2, issue 2 part 4).

- ``scimeca``: Scimeca, Maiolino & Iida 2020 HDF5 folders (CySkin, 8 objects x 27 pairs).
- ``phac``: PHAC-2 ``.mat`` files (BioTac on a PR2 gripper).
- ``csv``: generic per-trial CSV files with labels parsed from the path.

Every importer has a lazy reader (``read_*``: yields Trials) and a writer (``import_*``: writes
MCAP and returns an ``ImportSummary``). Each trial keeps its source file in ``Trial.source``; the
session metadata records the source dataset, the importer and the number of files read.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from tacticli.records import Trial
from tacticli.store import write_session

T = TypeVar("T")

# ``progress(items, length=n, label=...)`` returning a context manager that yields an iterable;
# ``tacticli.cli._common.progress`` has this signature. The library never imports click.
Progress = Callable[..., AbstractContextManager[Iterable[Any]]]


@dataclass
class SessionSummary:
    """What one imported session holds."""

    session: str
    path: str
    trials: int = 0
    objects: set[str] = field(default_factory=set)
    pairs: set[str] = field(default_factory=set)
    morphologies: set[str] = field(default_factory=set)

    def add(self, trial: Trial) -> None:
        self.trials += 1
        self.objects.add(trial.object)
        self.pairs.add(trial.pair)
        self.morphologies.add(trial.morphology.id)

    def row(self) -> dict[str, Any]:
        return {
            "session": self.session,
            "output": self.path,
            "trials": self.trials,
            "objects": len(self.objects),
            "pairs": len(self.pairs),
            "morphologies": len(self.morphologies),
        }


@dataclass
class ImportSummary:
    """Result of an import: one entry per (session, output file), plus totals."""

    importer: str
    source: str
    files_read: int = 0
    seconds: float = 0.0
    sessions: list[SessionSummary] = field(default_factory=list)

    @property
    def trials(self) -> int:
        return sum(s.trials for s in self.sessions)

    @property
    def outputs(self) -> list[str]:
        return sorted({s.path for s in self.sessions})

    def rows(self) -> list[dict[str, Any]]:
        return [s.row() for s in self.sessions]

    def as_dict(self) -> dict[str, Any]:
        return {
            "importer": self.importer,
            "source": self.source,
            "files_read": self.files_read,
            "trials": self.trials,
            "seconds": round(self.seconds, 3),
            "outputs": self.outputs,
            "sessions": [
                {
                    **s.row(),
                    "object_names": sorted(s.objects),
                    "pair_names": sorted(s.pairs),
                    "morphology_names": sorted(s.morphologies),
                }
                for s in self.sessions
            ],
        }


def with_progress(
    items: Iterable[T], progress: Progress | None, length: int, label: str
) -> AbstractContextManager[Iterable[T]]:
    """``items`` under the caller's progress bar, or as they are."""
    if progress is None:
        return nullcontext(items)
    return progress(items, length=length, label=label)


def write_counted(
    path: str | os.PathLike[str],
    trials: Iterable[Trial],
    summary: ImportSummary,
    *,
    metadata: Mapping[str, Any],
) -> None:
    """Write ``trials`` to one file and record, per session, what went into it."""
    per_session: dict[str, SessionSummary] = {}

    def counted() -> Iterator[Trial]:
        for t in trials:
            s = per_session.get(t.session)
            if s is None:
                s = per_session[t.session] = SessionSummary(t.session, str(path))
            s.add(t)
            yield t

    # write_session writes beside the target under a unique name and renames at the end: a
    # failed import leaves no file that looks like a finished session, and the previous one
    write_session(path, counted(), metadata=metadata)
    summary.sessions.extend(per_session.values())


class Timer:
    """Wall time of an import, for the summary (never asserted in tests)."""

    def __enter__(self) -> Timer:
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.seconds = time.perf_counter() - self.t0


def source_str(path: str | os.PathLike[str]) -> str:
    """How a source file is recorded in ``Trial.source``: its absolute path."""
    return str(Path(path).resolve())


__all__ = [
    "ImportSummary",
    "Progress",
    "SessionSummary",
    "Timer",
    "source_str",
    "with_progress",
    "write_counted",
]
