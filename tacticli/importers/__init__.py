"""Importers: recordings made elsewhere -> tacticli MCAP sessions (DESIGN §2, issue 2 part 4).

- ``scimeca``: Scimeca, Maiolino & Iida 2020 HDF5 folders (CySkin, 8 objects x 27 pairs).
- ``phac``: PHAC-2 ``.mat`` files (BioTac on a PR2 gripper).
- ``csv``: generic per-trial CSV files with labels parsed from the path.

Every importer has a lazy reader (``read_*``: yields Trials) and a writer (``import_*``: writes
MCAP and returns an ``ImportSummary``). Each trial keeps its source file in ``Trial.source``; the
session metadata records the source dataset, the importer and the number of files read.
"""

from __future__ import annotations

import hashlib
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


def source_str(
    path: str | os.PathLike[str], root: str | os.PathLike[str], *, digest: bool = True
) -> str:
    """How a source file is recorded in ``Trial.source``: ``<path relative to root>#sha256:<16
    hex>``, the hash of the file's bytes (of a folder's files, names and bytes, for a folder
    such as a rosbag2 bag), never an absolute path (files get shared). ``root`` is the import
    root the user named: the folder given, a glob's fixed prefix, or a single file's folder.
    ``digest=False`` leaves the hash out (a whole dataset folder in the session metadata)."""
    p, r = Path(path).resolve(), Path(root).resolve()
    rel = Path(os.path.relpath(p, r)).as_posix() if p != r else p.name
    return f"{rel}#sha256:{content_hash(p)}" if digest else rel


def content_hash(path: str | os.PathLike[str]) -> str:
    """First 16 hex digits of the sha256 of a file's bytes (streamed), or of a folder's files
    (relative names and bytes, sorted by name)."""
    p = Path(path)
    h = hashlib.sha256()
    files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file())
    for f in files:
        if f != p:
            h.update(f.relative_to(p).as_posix().encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()[:16]


def source_pattern(pattern: str, root: str | os.PathLike[str]) -> str:
    """A glob as the session metadata records it: from its root's own name on, not absolute."""
    r = Path(root)
    try:
        rest = Path(pattern).relative_to(r)
    except ValueError:
        return pattern if not Path(pattern).is_absolute() else Path(pattern).name
    return (Path(r.resolve().name) / rest).as_posix()


__all__ = [
    "ImportSummary",
    "Progress",
    "SessionSummary",
    "Timer",
    "content_hash",
    "source_pattern",
    "source_str",
    "with_progress",
    "write_counted",
]
