"""Summaries of a dataset for ``tacticli info``: what is in it and how well it was read."""

from __future__ import annotations

import os
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import Any

from tacticli.store.reader import ReadReport, iter_trials


@dataclass(frozen=True)
class StreamSummary:
    """One stream (``biotac/F0``, ``cyskin/0``, ...) across the dataset."""

    name: str
    frames: int
    rate_hz: float
    trials: int


@dataclass(frozen=True)
class DatasetInfo:
    """Counts, labels and rates of a dataset; ``reports`` say how each file was read."""

    path: str
    trials: int
    sensors: dict[str, int]
    objects: dict[str, int]
    movements: dict[str, int]
    morphologies: dict[str, int]
    pairs: int
    sessions: dict[str, int]
    tasks: dict[str, list[str]]
    streams: list[StreamSummary]
    duration_s: float
    reports: list[ReadReport] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "trials": self.trials,
            "sensors": self.sensors,
            "objects": self.objects,
            "movements": self.movements,
            "morphologies": self.morphologies,
            "pairs": self.pairs,
            "sessions": self.sessions,
            "tasks": self.tasks,
            "streams": [s.__dict__ for s in self.streams],
            "duration_s": self.duration_s,
            "files": [r.as_dict() for r in self.reports],
        }


def summarize(path: str | os.PathLike[str]) -> DatasetInfo:
    """Read every trial header (frames are counted, not decoded) and summarise the dataset."""
    reports: list[ReadReport] = []
    sensors: Counter[str] = Counter()
    objects: Counter[str] = Counter()
    movements: Counter[str] = Counter()
    morphologies: Counter[str] = Counter()
    sessions: Counter[str] = Counter()
    pairs: set[tuple[str, str, str]] = set()
    tasks: dict[str, set[str]] = defaultdict(set)
    frames: Counter[str] = Counter()
    frames_in_spans: Counter[str] = Counter()
    stream_trials: Counter[str] = Counter()
    spans: Counter[str] = Counter()  # device-time span per stream (host times can coincide)
    duration_ns = 0
    n = 0
    for t in iter_trials(path, reports=reports, decode=False):
        n += 1
        sensors[t.sensor] += 1
        objects[t.object] += 1
        movements[t.movement.id] += 1
        morphologies[t.morphology.id] += 1
        sessions[t.session] += 1
        pairs.add((t.session, t.movement.id, t.morphology.id))
        for task, cls in t.labels.items():
            tasks[task].add(cls)
        span = 0
        for name, s in t.streams.items():
            frames[name] += len(s)
            stream_trials[name] += 1
            if len(s) > 1:
                dev = s.device_t_ns if s.device_t_ns is not None else s.t_ns
                spans[name] += int(dev[-1] - dev[0])
                frames_in_spans[name] += len(s) - 1
                span = max(span, int(s.t_ns[-1] - s.t_ns[0]))
        duration_ns += span
    streams = [
        StreamSummary(
            name=k,
            frames=frames[k],
            rate_hz=round(1e9 * frames_in_spans[k] / spans[k], 3) if spans[k] > 0 else 0.0,
            trials=stream_trials[k],
        )
        for k in sorted(frames)
    ]
    per_session = Counter(s for s, _, _ in pairs)
    return DatasetInfo(
        path=str(path),
        trials=n,
        sensors=dict(sensors),
        objects=dict(sorted(objects.items())),
        movements=dict(sorted(movements.items())),
        morphologies=dict(sorted(morphologies.items())),
        pairs=max(per_session.values(), default=0),
        sessions=dict(sorted(sessions.items())),
        tasks={k: sorted(v) for k, v in sorted(tasks.items())},
        streams=streams,
        duration_s=duration_ns / 1e9,
        reports=reports,
    )
