"""Record types shared by every layer: Movement, Morphology, Stream, Trial (DESIGN §3).

Time is integer nanoseconds; units are in names. Arrays are numpy; a record never copies them.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

Sensor = Literal["cyskin", "biotac", "biotac-sp"]
SENSORS: tuple[str, ...] = ("cyskin", "biotac", "biotac-sp")
MovementKind = Literal["sinusoid", "press", "slide", "static", "hold", "other"]
NO_MORPHOLOGY = "none"

BIOTAC_N_ELECTRODES = 19
BIOTAC_SP_N_ELECTRODES = 24
BIOTAC_CHANNELS = ("electrodes", "pdc", "tac", "tdc", "pac")
BIOTAC_N_PAC = 22
BIOTAC_FRAME_HZ = 100.0
CYSKIN_FRAME_HZ = 50.0


@dataclass(frozen=True)
class Movement:
    """An exploratory movement.

    ``kind`` is ``sinusoid`` (params Ax, Ay, Az in mm; wx, wy, wz), ``press``/``static``
    (``force_n``), ``slide`` (``speed_mm_s``, ``distance_mm``), ``hold`` or ``other``.
    ``duration_s`` is what the movement costs in robot time.
    """

    id: str
    kind: str = "other"
    params: Mapping[str, float] = field(default_factory=dict)
    duration_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "kind": self.kind,
            "params": {k: float(v) for k, v in self.params.items()},
            "duration_s": float(self.duration_s),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Movement:
        return cls(
            id=str(d["id"]),
            kind=str(d.get("kind", "other")),
            params={str(k): float(v) for k, v in dict(d.get("params", {})).items()},
            duration_s=float(d.get("duration_s", 0.0)),
        )


@dataclass(frozen=True)
class Morphology:
    """A sensor morphology (a soft filter), e.g. ``cone3mm``; ``none`` for bare sensors."""

    id: str = NO_MORPHOLOGY
    description: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "description": self.description}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> Morphology:
        if not d:
            return cls()
        return cls(id=str(d.get("id", NO_MORPHOLOGY)), description=str(d.get("description", "")))


@dataclass(frozen=True)
class Stream:
    """One sensor's frames within a trial.

    ``t_ns``: (T,) int64 host receive time (MCAP log_time); ``device_t_ns``: (T,) int64 device
    time mapped to ns (MCAP publish_time). ``fields`` maps a field name to a (T, ...) array, e.g.
    ``{"taxels": (T, 7)}`` for CySkin, ``{"electrodes": (T, 19), "pdc": (T,), "tac": (T,),
    "tdc": (T,), "pac": (T, 22)}`` for BioTac, ``{"disp_mm": (T, 3)}`` for displacement.
    """

    t_ns: np.ndarray
    fields: Mapping[str, np.ndarray]
    device_t_ns: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t_ns)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]


@dataclass(frozen=True)
class Trial:
    """One touch: labels, the movement and morphology used, and its streams.

    ``streams`` keys are the MCAP topic without the leading slash and trailing message name:
    ``cyskin/<module>``, ``biotac/<finger>``, ``robot/displacement``.
    ``labels`` maps a task to a class, e.g. ``{"texture": "rough"}``; ``object`` is always the
    object's own name. ``complete`` is False only for a trial recovered without its end.
    ``meta`` holds free-form strings a source wants kept (e.g. a recording index).
    """

    trial_id: str
    sensor: str
    object: str
    movement: Movement
    morphology: Morphology = field(default_factory=Morphology)
    session: str = "0"
    labels: Mapping[str, str] = field(default_factory=dict)
    start_ns: int = 0
    streams: Mapping[str, Stream] = field(default_factory=dict)
    source: str = ""
    complete: bool = True
    meta: Mapping[str, str] = field(default_factory=dict)

    @property
    def pair(self) -> str:
        """The (movement, morphology) pair as one string, ``<movement>@<morphology>``."""
        return pair_id(self.movement.id, self.morphology.id)

    @property
    def end_ns(self) -> int:
        ends = [int(s.t_ns[-1]) for s in self.streams.values() if len(s)]
        return max(ends, default=self.start_ns)

    def header(self) -> dict[str, Any]:
        """The JSON-serialisable part of the trial (everything but the arrays)."""
        return {
            "trial_id": self.trial_id,
            "sensor": self.sensor,
            "object": self.object,
            "labels": dict(self.labels),
            "movement": self.movement.to_dict(),
            "morphology": self.morphology.to_dict(),
            "session": self.session,
            "start_ns": int(self.start_ns),
            "source": self.source,
            **({} if self.complete else {"complete": False}),
            **({"meta": dict(self.meta)} if self.meta else {}),
        }

    @classmethod
    def from_header(cls, h: Mapping[str, Any], streams: Mapping[str, Stream]) -> Trial:
        return cls(
            trial_id=str(h["trial_id"]),
            sensor=str(h["sensor"]),
            object=str(h["object"]),
            movement=Movement.from_dict(h["movement"]),
            morphology=Morphology.from_dict(h.get("morphology")),
            session=str(h.get("session", "0")),
            labels={str(k): str(v) for k, v in dict(h.get("labels", {})).items()},
            start_ns=int(h.get("start_ns", 0)),
            streams=streams,
            source=str(h.get("source", "")),
            complete=bool(h.get("complete", True)),
            meta={str(k): str(v) for k, v in dict(h.get("meta", {})).items()},
        )


def pair_id(movement: str, morphology: str = NO_MORPHOLOGY) -> str:
    """The canonical name of a (movement, morphology) pair."""
    return f"{movement}@{morphology}"


def split_pair(pair: str) -> tuple[str, str]:
    movement, _, morphology = pair.rpartition("@")
    return (movement, morphology) if movement else (pair, NO_MORPHOLOGY)


def dumps(obj: Any) -> str:
    """Canonical compact JSON (sorted keys) used for hashing and for the trial channel."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))
