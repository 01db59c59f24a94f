"""The records of an identification replay: the prepared table (:class:`IdentifyData`,
:func:`prepare_identify`), one presentation (:class:`Presentation`) and one run
(:class:`IdentifyRun`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tacticli.choices import DEFAULT_COVARIANCE
from tacticli.errors import InputError
from tacticli.features import FeatureTable

IDENTIFY_POLICIES = ("bayes", "random", "fixed", "infogain", "per_second")
LEARN = ("all", "wrong")


@dataclass(frozen=True)
class IdentifyData:
    """A features table prepared for identification replays.

    ``movements`` are the table's pairs and ``movement`` (N,) each row's index into them;
    ``classes`` the objects (or a task's classes) and ``object_class`` (O,) each object's class
    index; ``rows[(session, o, m)]`` row indices; ``obj`` (N,) each row's object index;
    ``durations`` (M,) seconds per movement (median of its trials' ``duration_s``, NaN if none).
    """

    movements: tuple[str, ...]
    classes: tuple[str, ...]
    objects: tuple[str, ...]
    object_class: np.ndarray
    X: np.ndarray
    y: np.ndarray
    movement: np.ndarray
    rows: Mapping[tuple[str, int, int], np.ndarray]
    durations: np.ndarray
    sessions: tuple[str, ...]
    task: str | None = None
    covariance: str = DEFAULT_COVARIANCE
    density: str = "gaussian"
    obj: np.ndarray | None = None


def prepare_identify(
    table: FeatureTable,
    *,
    sessions: Sequence[str],
    task: str | None = None,
    covariance: str = DEFAULT_COVARIANCE,
    density: str = "gaussian",
) -> IdentifyData:
    """Index ``table``: every object must have trials of every movement in each of ``sessions``."""
    src = table.source or None
    labels = table.object if task is None else table.y_for(task)
    keep = np.array([bool(v) for v in labels])
    t = table.subset(keep) if not keep.all() else table
    labels = np.asarray(labels[keep], dtype=object)
    objects = tuple(t.objects)
    seen: dict[str, str] = {}
    for o, c in zip(t.object.tolist(), labels.tolist(), strict=True):
        if seen.setdefault(o, c) != c:
            raise InputError(
                f"object {o!r} has trials of classes {seen[o]!r} and {c!r}",
                path=src,
                field=task or "object",
            )
    classes = tuple(sorted(set(seen.values())))
    if len(classes) < 2:
        raise InputError(
            f"need at least 2 classes to identify, found {list(classes)}",
            path=src,
            field=task or "object",
        )
    object_class = np.array([classes.index(seen[o]) for o in objects])
    movements = tuple(t.pairs)
    mi = {m: i for i, m in enumerate(movements)}
    oi = {o: i for i, o in enumerate(objects)}
    pair = np.array([mi[p] for p in t.pair.tolist()])
    obj = np.array([oi[o] for o in t.object.tolist()])
    known = set(t.session.tolist())
    rows: dict[tuple[str, int, int], np.ndarray] = {}
    for s in dict.fromkeys(str(x) for x in sessions):
        if s not in known:
            raise InputError(
                f"no trials of session {s!r} (sessions: {', '.join(sorted(known))})",
                path=src,
                field="session",
            )
        for o in range(len(objects)):
            for m in range(len(movements)):
                r = np.flatnonzero((t.session == s) & (obj == o) & (pair == m))
                if r.size == 0:
                    raise InputError(
                        f"session {s!r} has no trial of object {objects[o]!r} under movement "
                        f"{movements[m]!r}",
                        path=src,
                        field="session",
                    )
                rows[(s, o, m)] = r
    dur = t.duration_s
    durations = np.array(
        [
            float(np.nanmedian(dur[pair == m]))
            if np.isfinite(dur[pair == m]).any()
            else float("nan")
            for m in range(len(movements))
        ]
    )
    return IdentifyData(
        movements=movements,
        classes=classes,
        objects=objects,
        object_class=object_class,
        X=t.X,
        y=labels,
        movement=pair,
        rows=rows,
        durations=durations,
        sessions=tuple(dict.fromkeys(str(x) for x in sessions)),
        task=task,
        covariance=covariance,
        density=density,
        obj=obj,
    )


@dataclass(frozen=True)
class Presentation:
    """One identification: the true ``object`` and its class, the ``claim``, the movements made
    and the rows drawn, the final max posterior and whether it reached the threshold."""

    arm: str
    phase: str
    index: int
    object: str
    truth: str
    claim: str
    movements: tuple[str, ...]
    rows: tuple[int, ...]
    seconds: float
    max_posterior: float
    confident: bool
    reused: int = 0
    # (S + 1, K): row 0 the prior, row s the posterior after movement s
    posteriors: tuple[tuple[float, ...], ...] = ()

    @property
    def correct(self) -> bool:
        return self.claim == self.truth

    def as_dict(self) -> dict[str, Any]:
        return {
            "arm": self.arm,
            "phase": self.phase,
            "index": self.index,
            "object": self.object,
            "truth": self.truth,
            "claim": self.claim,
            "correct": self.correct,
            "n_movements": len(self.movements),
            "movements": " ".join(self.movements),
            "seconds": self.seconds,
            "max_posterior": self.max_posterior,
            "confident": self.confident,
            "reused": self.reused,
        }


@dataclass(frozen=True)
class IdentifyRun:
    """One identification replay: its presentations, and per arm the final memory's trial
    ``counts`` and ``weights`` per movement and class: ``{arm: {"counts": {movement: [K]}}}``."""

    policy: str
    seed: int
    presentations: tuple[Presentation, ...]
    memory: Mapping[str, Mapping[str, Mapping[str, list[float]]]] = field(default_factory=dict)
    fold: int | None = None  # k-fold replays (:mod:`tacticli.replay.folds`): the test fold

    def of(self, arm: str, phase: str) -> list[Presentation]:
        return [p for p in self.presentations if p.arm == arm and p.phase == phase]
