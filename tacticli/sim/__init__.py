"""Simulated rigs (CySkin after Scimeca 2020, BioTac after Xu 2013), object sets, keyed seeds.

``simulate_cyskin`` and ``simulate_biotac`` are pure generators of ``Trial`` records;
``record_simulation`` writes them to MCAP session files.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from tacticli.errors import InputError
from tacticli.records import BIOTAC_FRAME_HZ, CYSKIN_FRAME_HZ, Movement, Trial
from tacticli.sim.biotac import (
    XU2013_MOVEMENTS,
    session_names,
    simulate_biotac,
    xu_movements,
)
from tacticli.sim.cyskin import simulate_cyskin, sinusoid_grid, sinusoid_movement
from tacticli.sim.objects import (
    SCIMECA2020_MORPHOLOGIES,
    SCIMECA2020_OBJECTS,
    XU2013_OBJECTS,
    BioTacObject,
    CySkinObject,
    FilterMorphology,
    parse_morphology,
    resolve_objects,
)

__all__ = [
    "SCIMECA2020_MORPHOLOGIES",
    "SCIMECA2020_OBJECTS",
    "XU2013_MOVEMENTS",
    "XU2013_OBJECTS",
    "BioTacObject",
    "CySkinObject",
    "FilterMorphology",
    "parse_morphology",
    "record_simulation",
    "resolve_objects",
    "simulate_biotac",
    "simulate_cyskin",
    "sinusoid_grid",
    "sinusoid_movement",
    "xu_movements",
]


def _tap(trials: Iterable[Trial], rows: dict[str, Any], on_trial: Callable[[], None] | None):
    for t in trials:
        rows["trials"] += 1
        rows["frames"] += sum(len(s) for s in t.streams.values())
        if on_trial is not None:
            on_trial()
        yield t


def record_simulation(
    sensor: str,
    output: str | os.PathLike[str],
    *,
    objects: Sequence[Any] | None = None,
    movements: Sequence[Movement] | None = None,
    morphologies: Sequence[FilterMorphology] | None = None,
    repeats: int = 10,
    sessions: int = 1,
    seed: int = 0,
    session: str = "day1",
    displacement: bool = False,
    model: str = "biotac",
    on_trial: Callable[[], None] | None = None,
) -> list[dict[str, Any]]:
    """Simulate a study and write it as MCAP; one summary row per file written.

    CySkin: ``repeats`` touches per object and (movement, morphology) pair, one session.
    BioTac: ``repeats`` trials per object and movement on each of ``sessions`` days; ``output``
    is one file holding every day, or, if it is an existing folder or has no ``.mcap`` suffix,
    a folder with one ``<day>.mcap`` per day. ``on_trial`` is called after each trial (progress).
    """
    from tacticli.store import write_session

    out = Path(output)
    if sensor == "cyskin":
        objs = list(objects) if objects is not None else list(SCIMECA2020_OBJECTS)
        movs = list(movements) if movements is not None else list(sinusoid_grid())
        morphs = list(morphologies) if morphologies is not None else list(SCIMECA2020_MORPHOLOGIES)
        meta = {
            "sensor": "cyskin",
            "rates_hz": {"cyskin/0": CYSKIN_FRAME_HZ},
            "simulator": "tacticli.sim.cyskin",
            "seed": seed,
            "objects": [o.name for o in objs],
            "morphologies": [m.id for m in morphs],
            "movements": [m.id for m in movs],
            "repeats": repeats,
        }
        trials = simulate_cyskin(
            objs, movs, morphs, repeats, seed, session=session, displacement=displacement
        )
        plan: list[tuple[Path, Iterator[Trial], dict[str, Any]]] = [(out, trials, meta)]
        pairs = len(movs) * len(morphs)
    elif sensor == "biotac":
        objs = list(objects) if objects is not None else list(XU2013_OBJECTS)
        movs = list(movements) if movements is not None else list(XU2013_MOVEMENTS)
        meta = {
            "sensor": "biotac-sp" if model == "sp" else "biotac",
            "model": model,
            "rates_hz": {"biotac/F0": BIOTAC_FRAME_HZ, "robot/displacement": BIOTAC_FRAME_HZ},
            "simulator": "tacticli.sim.biotac",
            "seed": seed,
            "objects": [o.name for o in objs],
            "movements": [m.id for m in movs],
            "trials_per_object": repeats,
            "sessions": sessions,
        }
        pairs = len(movs)
        if out.is_dir() or out.suffix.lower() != ".mcap":
            plan = [
                (
                    out / f"{day}.mcap",
                    simulate_biotac(
                        objs, movs, repeats, sessions, seed, only_sessions=[day], model=model
                    ),
                    {**meta, "session": day},
                )
                for day in session_names(sessions)
            ]
        else:
            plan = [(out, simulate_biotac(objs, movs, repeats, sessions, seed, model=model), meta)]
    else:
        raise InputError(f"unknown sensor {sensor!r}; expected cyskin or biotac", field="sensor")

    rows = []
    for path, items, md in plan:
        row: dict[str, Any] = {"file": str(path), "sensor": sensor, "trials": 0, "frames": 0}
        write_session(path, _tap(items, row, on_trial), metadata=md)
        row.update(objects=len(objs), pairs=pairs, mib=round(path.stat().st_size / 2**20, 2))
        rows.append(row)
    return rows
