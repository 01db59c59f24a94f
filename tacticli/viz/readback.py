"""Read an ``.rrd`` back with Rerun's own chunk reader (``rerun.chunk.RrdReader``).

Used by the tests and the browser check to assert on what a file holds: per entity path, its
static components and its temporal rows (index columns plus components) as one Arrow table.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

_CONTROL = "rerun.controls.RowId"


@dataclass
class EntityData:
    """One entity: ``static`` component -> value (last write wins), ``rows`` temporal rows."""

    path: str
    static: dict[str, Any] = field(default_factory=dict)
    batches: list[pa.Table] = field(default_factory=list)

    @property
    def rows(self) -> pa.Table:
        if not self.batches:
            return pa.table({})
        return pa.concat_tables(self.batches, promote_options="default")

    def sorted(self, *timelines: str) -> pa.Table:
        """Temporal rows sorted by the given index columns."""
        return self.rows.sort_by([(t, "ascending") for t in timelines])

    def values(self, component: str, *order: str) -> list[Any]:
        """A component's temporal values as Python lists, one per row (sorted by ``order``)."""
        t = self.sorted(*order) if order else self.rows
        return t.column(component).to_pylist()

    def array(self, component: str, *order: str) -> np.ndarray:
        """A numeric component as an (N, k) float array (each row's batch flattened)."""
        return np.asarray(self.values(component, *order), dtype=float)


@dataclass
class RrdContents:
    """What a file holds: application and recording ids, entities, number of blueprints."""

    application_id: str
    recording_id: str
    entities: dict[str, EntityData]
    blueprints: int

    def __getitem__(self, path: str) -> EntityData:
        return self.entities[path]

    def __contains__(self, path: str) -> bool:
        return path in self.entities

    def paths(self, prefix: str = "/") -> list[str]:
        return sorted(p for p in self.entities if p.startswith(prefix))

    def timelines(self, path: str) -> set[str]:
        return {
            f.name
            for b in self.entities[path].batches
            for f in b.schema
            if (f.metadata or {}).get(b"rerun:kind") == b"index"
        }


def read_rrd(path: str | os.PathLike[str]) -> RrdContents:
    """Every chunk of the file's first recording, grouped by entity path."""
    reader = RrdReader(path)
    recs = reader.recordings()
    if not recs:
        raise ValueError(f"{path}: no recording in the file")
    entities: dict[str, EntityData] = {}
    for chunk in reader.stream(store=recs[0]).collect().stream():
        ent = entities.setdefault(chunk.entity_path, EntityData(chunk.entity_path))
        batch = chunk.to_record_batch()
        keep = [i for i, f in enumerate(batch.schema) if f.name != _CONTROL]
        table = pa.Table.from_batches([batch]).select(keep)
        if chunk.is_static:
            for name in table.column_names:
                ent.static[name] = table.column(name).to_pylist()[-1]
        else:
            ent.batches.append(table)
    return RrdContents(
        application_id=recs[0].application_id,
        recording_id=recs[0].recording_id,
        entities=entities,
        blueprints=len(reader.blueprints()),
    )


def blueprint_views(path: str | os.PathLike[str]) -> list[tuple[str, str]]:
    """(kind, name) of every view in the file's blueprint, e.g. ``("TimeSeries", "accuracy")``."""
    reader = RrdReader(path)
    out: list[tuple[str, str]] = []
    for bp in reader.blueprints():
        for chunk in reader.stream(store=bp).collect().stream():
            batch = chunk.to_record_batch()
            names = batch.schema.names
            if "ViewBlueprint:class_identifier" not in names:
                continue
            kinds = batch.column(names.index("ViewBlueprint:class_identifier")).to_pylist()
            shown = (
                batch.column(names.index("ViewBlueprint:display_name")).to_pylist()
                if "ViewBlueprint:display_name" in names
                else [[""]] * len(kinds)
            )
            out += [(k[0], (n or [""])[0]) for k, n in zip(kinds, shown, strict=True)]
    return sorted(out)


def blueprint_parts(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Every blueprint entity of the file (``/time_panel``, ``/view/<id>``, its
    ``/view/<id>/PlotLegend``...) with its components (the last value of each)."""
    reader = RrdReader(path)
    out: dict[str, dict[str, Any]] = {}
    for bp in reader.blueprints():
        for chunk in reader.stream(store=bp).collect().stream():
            batch = chunk.to_record_batch()
            part = out.setdefault(chunk.entity_path, {})
            for i, name in enumerate(batch.schema.names):
                if ":" in name and not name.startswith("rerun."):
                    values = batch.column(i).to_pylist()
                    part[name] = values[-1] if values else None
    return out


def active_timeline(path: str | os.PathLike[str]) -> str | None:
    """The timeline the file's time panel opens on (None: none chosen)."""
    tl = blueprint_parts(path).get("/time_panel", {}).get("TimePanelBlueprint:timeline")
    return tl[0] if tl else None


def view_parts(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Per view display name: its blueprint components and those of its property entities
    (``PlotLegend:corner``, ``VisibleTimeRanges:ranges``...), merged into one mapping."""
    parts = blueprint_parts(path)
    out: dict[str, dict[str, Any]] = {}
    for key, comps in parts.items():
        if not key.startswith("/view/") or key.count("/") != 2:
            continue
        name = (comps.get("ViewBlueprint:display_name") or [""])[0]
        merged = dict(comps)
        for sub, subcomps in parts.items():
            if sub.startswith(key + "/"):
                merged.update(subcomps)
        out[name] = merged
    return out
