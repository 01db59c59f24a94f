"""What an acquisition records: the sensors, a trial's labels (:class:`TrialSpec`), a plan of trials
from YAML (:func:`load_plan`) and the operator's prompt before each trial (:class:`Prompter`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from tacticli.errors import InputError
from tacticli.records import NO_MORPHOLOGY, Morphology, Movement
from tacticli.yamlfile import load_yaml

SENSORS = ("biotac", "biotac-sp", "cyskin")
RATES_HZ = {"biotac": 100.0, "biotac-sp": 100.0, "cyskin": 50.0}


@dataclass(frozen=True)
class TrialSpec:
    """The labels of one planned trial; ``duration_s`` overrides the trigger's trial length."""

    object: str
    movement: Movement
    morphology: Morphology = field(default_factory=Morphology)
    labels: Mapping[str, str] = field(default_factory=dict)
    duration_s: float | None = None

    def describe(self) -> str:
        return f"{self.object} / {self.movement.id} / {self.morphology.id}"


@dataclass(frozen=True)
class Plan:
    """Planned trials (repeats expanded) and plan-level defaults."""

    trials: tuple[TrialSpec, ...]
    session: str | None = None
    sensor: str | None = None


def load_plan(path: str | Path) -> Plan:
    """Read a plan YAML: ``trials: [{object, movement, morphology, labels, repeats, duration_s}]``.

    ``movement`` is an id or a mapping (id, kind, params, duration_s); optional top-level
    ``movements: {id: {kind, params, duration_s}}`` and ``morphologies: {id: description}``
    define them once. ``session`` and ``sensor`` set defaults for the command.
    """
    p = Path(path)
    doc = load_yaml(p, "plan")
    if not isinstance(doc, dict) or not isinstance(doc.get("trials"), list) or not doc["trials"]:
        raise InputError(
            "expected a mapping with a non-empty list `trials`", path=p, field="trials"
        )
    movements = doc.get("movements") or {}
    morphs = doc.get("morphologies") or {}
    if not isinstance(movements, dict) or not isinstance(morphs, dict):
        raise InputError("expected mappings for `movements` and `morphologies`", path=p)
    specs: list[TrialSpec] = []
    for i, entry in enumerate(doc["trials"]):
        where = f"trials[{i}]"
        if not isinstance(entry, dict):
            raise InputError("expected a mapping", path=p, field=where)
        obj = entry.get("object")
        if not isinstance(obj, str | int) or str(obj) == "":
            raise InputError("expected an object name", path=p, field=f"{where}.object")
        mv = entry.get("movement")
        if isinstance(mv, dict):
            if "id" not in mv:
                raise InputError("expected an id", path=p, field=f"{where}.movement.id")
            movement = Movement.from_dict(mv)
        elif isinstance(mv, str | int) and str(mv):
            d = movements.get(str(mv)) or {}
            if not isinstance(d, dict):
                raise InputError("expected a mapping", path=p, field=f"movements.{mv}")
            movement = Movement.from_dict({**d, "id": str(mv)})
        else:
            raise InputError("expected a movement id or mapping", path=p, field=f"{where}.movement")
        mo = entry.get("morphology", NO_MORPHOLOGY)
        if isinstance(mo, dict):
            morphology = Morphology.from_dict(mo)
        else:
            morphology = Morphology(str(mo), str(morphs.get(str(mo), "")))
        labels = entry.get("labels") or {}
        if not isinstance(labels, dict):
            raise InputError("expected a mapping task: class", path=p, field=f"{where}.labels")
        repeats = entry.get("repeats", 1)
        if not isinstance(repeats, int) or repeats < 1:
            raise InputError("expected a positive integer", path=p, field=f"{where}.repeats")
        dur = entry.get("duration_s")
        if dur is not None and (not isinstance(dur, int | float) or dur <= 0):
            raise InputError("expected a positive number", path=p, field=f"{where}.duration_s")
        spec = TrialSpec(
            str(obj),
            movement,
            morphology,
            {str(k): str(v) for k, v in labels.items()},
            None if dur is None else float(dur),
        )
        specs += [spec] * repeats
    session = doc.get("session")
    sensor = doc.get("sensor")
    if sensor is not None and sensor not in SENSORS:
        raise InputError(f"expected one of {', '.join(SENSORS)}", path=p, field="sensor")
    return Plan(tuple(specs), None if session is None else str(session), sensor)


class Prompter:
    """Operator prompts between trials, one line each: Enter starts, ``r`` redoes, ``q`` quits.

    Reads ``stdin`` (any text stream, so tests drive it with a string) and writes to ``out``.
    End of input counts as ``q``.
    """

    def __init__(self, stdin: IO[str], out: Callable[[str], Any]) -> None:
        self.stdin = stdin
        self.out = out

    def ask(self, text: str, can_redo: bool) -> str:
        choices = "Enter: start, r: redo previous, q: quit" if can_redo else "Enter: start, q: quit"
        while True:
            self.out(f"{text} — {choices} > ")
            line = self.stdin.readline()
            if not line:
                return "q"
            answer = line.strip().lower()
            if answer in ("", "s", "start"):
                return "start"
            if answer in ("q", "quit"):
                return "q"
            if answer in ("r", "redo") and can_redo:
                return "r"
            self.out(f"unknown answer {answer!r}\n")
