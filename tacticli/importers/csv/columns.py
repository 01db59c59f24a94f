"""Which CSV column is which field: the recognised names, ``--columns`` globs, the column plan of a
file, and reading a file's rows into streams (exact integers, times in ns)."""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tacticli.errors import FormatError, InputError
from tacticli.importers.csvfile import (
    UNIT_SPELLINGS,
    Preamble,
    floats,
    integer_block,
    read_values,
    scan,
    times_ns,
)
from tacticli.records import (
    BIOTAC_FRAME_HZ,
    CYSKIN_FRAME_HZ,
    Stream,
)

DEFAULT_RATE_HZ = {
    "biotac": BIOTAC_FRAME_HZ,
    "biotac-sp": BIOTAC_FRAME_HZ,
    "cyskin": CYSKIN_FRAME_HZ,
}
DEFAULT_STREAM = {"biotac": "biotac/F0", "biotac-sp": "biotac/F0", "cyskin": "cyskin/0"}
# A BioTac SP log often holds electrodes only: every other channel is optional there.
REQUIRED = {
    "biotac": ("electrodes", "pdc", "tac", "tdc", "pac"),
    "biotac-sp": ("electrodes",),
    "cyskin": ("taxels",),
}
SENSOR_DTYPE = {"biotac": np.uint16, "biotac-sp": np.uint16, "cyskin": np.int32}
# Shadow-hand fingertips, in the hand's own order: ff_e1 -> stream biotac/F0, th_pdc -> F4
FINGERS = ("ff", "mf", "rf", "lf", "th")
_FINGER = re.compile(r"(ff|mf|rf|lf|th|f[0-9])_(.+)")
MULTI = ("electrodes", "pac", "taxels", "effort")  # plus disp_<unit>
SCALAR = ("pdc", "tac", "tdc")
TRIAL_GAP_NS = 1_000_000_000

_TIME = re.compile(r"(?:t|time|timestamp)(?:_(s|ms|us|ns))?")
_INDEXED = {
    "electrodes": re.compile(r"(?:e|ele|electrode)_?0*(\d+)"),
    "pac": re.compile(r"pac_?0*(\d+)"),
    "taxels": re.compile(r"taxel_?0*(\d+)"),
}
_DISP = re.compile(r"disp_(m|mm|um)(?:_?([xyz]|\d+))?")
_EFFORT = re.compile(r"effort(?:_?([xyz]|\d+))?")
_AXIS = {"x": 1, "y": 2, "z": 3}
_EXPECTED = {
    "biotac": "t_us/timestamp/time, e1..e19, pdc, tac, tdc, pac1..pac22, disp_<unit>, effort",
    "cyskin": "t_us/timestamp/time, taxel1..taxelN, disp_<unit>, effort",
}
_EXPECTED["biotac-sp"] = (
    "t_us/timestamp/time, e1..e24 (or ff_e1.. per finger), pdc, tac, tdc, pac1..pacN (optional)"
)


def parse_columns(spec: str | None) -> dict[str, list[str]]:
    """``'electrodes=E*,pdc=P'`` -> {field: [glob, ...]}."""
    mapping: dict[str, list[str]] = {}
    if not spec:
        return mapping
    for part in spec.split(","):
        part = part.strip()
        if not part:
            continue
        key, eq, pat = part.partition("=")
        key, pat = key.strip(), pat.strip()
        if not eq or not key or not pat:
            raise InputError(f"expected field=column-glob, got {part!r}", field="--columns")
        if not _known_field(key):
            raise InputError(
                f"unknown field {key!r}; expected one of time, t_s, t_ms, t_us, t_ns, electrodes, "
                "pdc, tac, tdc, pac, taxels, disp_<unit>, effort, ignore",
                field="--columns",
            )
        mapping.setdefault(key, []).append(pat)
    return mapping


def _known_field(key: str) -> bool:
    return (
        key in (*MULTI, *SCALAR, "ignore", "time", "timestamp")
        or _TIME.fullmatch(key) is not None
        or re.fullmatch(r"disp_(m|mm|um)", key) is not None
    )


@dataclass
class ColumnPlan:
    """Which columns (by position) make which field."""

    time: tuple[int, str] | None = None  # (column, unit)
    fields: dict[str, list[int]] = field(default_factory=dict)
    names: list[str] = field(default_factory=list)

    def describe(self) -> dict[str, list[str]]:
        d = {k: [self.names[i] for i in v] for k, v in self.fields.items()}
        if self.time is not None:
            d[f"t_{self.time[1]}"] = [self.names[self.time[0]]]
        return d


def _number_key(name: str) -> tuple[int, str]:
    nums = re.findall(r"\d+", name)
    return (int(nums[-1]) if nums else -1, name)


def plan_columns(
    header: Sequence[str],
    sensor: str,
    mapping: Mapping[str, Sequence[str]],
    time_unit: str | None,
    path: object,
    units: Sequence[str] = (),
) -> ColumnPlan:
    """Assign every header column to a field, or fail naming the column. A time column's unit
    is its name's (``t_ms``), else its ``units`` entry (``time (ms)`` or a units row), else
    ``time_unit``, else seconds."""
    from fnmatch import fnmatchcase

    plan = ColumnPlan(names=list(header))

    def unit_of(col: int, named: str | None) -> str:
        if named:
            return named
        declared = units[col].strip().lower() if col < len(units) else ""
        if declared:
            if declared not in UNIT_SPELLINGS:
                raise FormatError(
                    f"unknown time unit {units[col]!r} (s, ms, us, ns)",
                    path=path,
                    field=header[col],
                )
            return UNIT_SPELLINGS[declared]
        return time_unit or "s"

    taken: dict[int, str] = {}
    groups: dict[str, list[tuple[int, int]]] = {}  # field -> [(index key, column)]

    def take(col: int, fld: str) -> None:
        if col in taken and taken[col] != fld:
            raise FormatError(
                f"column {header[col]!r} is mapped to both {taken[col]} and {fld}",
                path=path,
                field=header[col],
            )
        taken[col] = fld

    for key, pats in mapping.items():
        cols = [i for i, h in enumerate(header) for p in pats if fnmatchcase(h, p)]
        cols = list(dict.fromkeys(cols))
        if not cols:
            raise FormatError(
                f"--columns {key}={','.join(pats)} matches no column "
                f"(columns: {', '.join(header)})",
                path=path,
                field=key,
            )
        for c in cols:
            take(c, key)
        if key == "ignore":
            continue
        tm = _TIME.fullmatch(key)
        if tm or key in SCALAR:
            if len(cols) != 1:
                raise FormatError(
                    f"--columns {key} must match one column, matched {[header[c] for c in cols]}",
                    path=path,
                    field=key,
                )
            if tm:
                plan.time = (cols[0], unit_of(cols[0], tm.group(1)))
            else:
                plan.fields[key] = cols
        else:
            numbered = all(re.search(r"\d", header[c]) for c in cols)
            order = sorted(cols, key=lambda c: _number_key(header[c])) if numbered else cols
            plan.fields[key] = order

    for i, raw in enumerate(header):
        if i in taken:
            continue
        name = raw.strip().lower()
        fld, idx = _recognise(name, sensor)
        if fld is None:
            raise FormatError(
                f"unknown column; expected {_EXPECTED[sensor]} (or map it with --columns)",
                path=path,
                field=raw,
            )
        take(i, fld)
        if fld == "time":
            if plan.time is not None:
                raise FormatError("a second time column", path=path, field=raw)
            m = _TIME.fullmatch(name)
            plan.time = (i, unit_of(i, m.group(1) if m else None))
        elif fld.rpartition(":")[2] in SCALAR:
            if fld in plan.fields:
                raise FormatError(f"a second {fld} column", path=path, field=raw)
            plan.fields[fld] = [i]
        else:
            groups.setdefault(fld, []).append((idx, i))

    for fld, cols in groups.items():
        cols.sort()
        idxs = [k for k, _ in cols]
        if fld.rpartition(":")[2] in _INDEXED and idxs != list(range(1, len(idxs) + 1)):
            missing = sorted(set(range(1, max(idxs) + 1)) - set(idxs))
            raise FormatError(
                f"expected numbered columns 1..{max(idxs)} without gaps or repeats"
                + (f"; missing {missing}" if missing else ""),
                path=path,
                field=fld,
            )
        plan.fields[fld] = [c for _, c in cols]

    prefixed = sorted({f.partition(":")[0] for f in plan.fields if ":" in f})
    if prefixed and any(f in plan.fields for f in REQUIRED[sensor]):
        raise FormatError(
            "columns with and without a finger prefix (ff_, mf_, ...) in one file",
            path=path,
            field=next(f for f in REQUIRED[sensor] if f in plan.fields),
        )
    missing = [
        f"{s + ':' if s else ''}{f}"
        for s in (prefixed or [""])
        for f in REQUIRED[sensor]
        if (f"{s}:{f}" if s else f) not in plan.fields
    ]
    if missing:
        raise FormatError(
            f"expected {sensor} columns for {', '.join(missing)} ({_EXPECTED[sensor]})",
            path=path,
            field=",".join(missing),
        )
    return plan


def _finger_stream(prefix: str) -> str:
    return f"biotac/F{FINGERS.index(prefix) if prefix in FINGERS else int(prefix[1:])}"


def _recognise(name: str, sensor: str) -> tuple[str | None, int]:
    if _TIME.fullmatch(name):
        return "time", 0
    if sensor.startswith("biotac") and (m := _FINGER.fullmatch(name)) is not None:
        fld, idx = _recognise(m.group(2), sensor)
        if fld is not None and fld != "time" and not fld.startswith(("disp_", "effort")):
            return f"{_finger_stream(m.group(1))}:{fld}", idx
    if sensor.startswith("biotac"):
        if name in SCALAR:
            return name, 0
        for fld in ("electrodes", "pac"):
            m = _INDEXED[fld].fullmatch(name)
            if m:
                return fld, int(m.group(1))
    elif (m := _INDEXED["taxels"].fullmatch(name)) is not None:
        return "taxels", int(m.group(1))
    if (m := _DISP.fullmatch(name)) is not None:
        return f"disp_{m.group(1)}", _axis(m.group(2))
    if (m := _EFFORT.fullmatch(name)) is not None:
        return "effort", _axis(m.group(1))
    return None, 0


def _axis(tok: str | None) -> int:
    if tok is None:
        return 0
    return _AXIS.get(tok, 0) or int(tok)


def read_csv_streams(
    path: str | os.PathLike[str],
    *,
    sensor: str,
    mapping: Mapping[str, Sequence[str]] | None = None,
    time_unit: str | None = None,
    rate_hz: float | None = None,
    stream: str | None = None,
    delimiter: str | None = None,
) -> tuple[dict[str, Stream], ColumnPlan]:
    """One CSV trial's streams with times from 0 (device times kept) and its column plan.

    The time unit is the time column's own (``t_ms``, ``time (ms)``, a units row), else
    ``time_unit``, else seconds."""
    streams, plan, _pre = _read_streams(
        path,
        sensor=sensor,
        mapping=mapping,
        time_unit=time_unit,
        rate_hz=rate_hz,
        stream=stream,
        delimiter=delimiter,
    )
    return streams, plan


def _read_streams(
    path: str | os.PathLike[str],
    *,
    sensor: str,
    mapping: Mapping[str, Sequence[str]] | None,
    time_unit: str | None,
    rate_hz: float | None,
    stream: str | None,
    delimiter: str | None,
) -> tuple[dict[str, Stream], ColumnPlan, Preamble]:
    """``read_csv_streams`` and the file's preamble (which holds its content hash)."""
    path = Path(path)
    pre = scan(path, delimiter)
    plan = plan_columns(pre.header, sensor, mapping or {}, time_unit, path, pre.units)
    f = read_values(pre, text_columns=[plan.time[0]] if plan.time is not None else [])
    n = f.n_rows
    dtype = SENSOR_DTYPE[sensor]
    fields: dict[str, np.ndarray] = {}
    disp: dict[str, np.ndarray] = {}
    per_finger: dict[str, dict[str, np.ndarray]] = {}
    for fld, cols in plan.fields.items():
        if fld.startswith("disp_") or fld == "effort":
            disp[fld] = np.stack([floats(f, c) for c in cols], axis=1)
            continue
        finger, _, base = fld.rpartition(":")
        arr = integer_block(f, cols, dtype)
        (per_finger.setdefault(finger, {}) if finger else fields)[base] = (
            arr[:, 0] if base in SCALAR else arr
        )
    if plan.time is not None:
        col, unit = plan.time
        dev = times_ns(f, col, unit)
        back = np.flatnonzero(np.diff(dev) < 0)
        if back.size:
            raise FormatError(
                f"time goes backwards on line {f.line(int(back[0]) + 1)}",
                path=path,
                field=pre.header[col],
            )
        if dev[0] < 0:
            dev = dev - dev[0]
        rel = dev - dev[0]
    else:
        dev = None
        period = 1e9 / (rate_hz or DEFAULT_RATE_HZ[sensor])
        rel = np.round(np.arange(n) * period).astype(np.int64)
    name = stream or DEFAULT_STREAM[sensor]
    streams = (
        {k: Stream(t_ns=rel, fields=v, device_t_ns=dev) for k, v in sorted(per_finger.items())}
        if per_finger
        else {name: Stream(t_ns=rel, fields=fields, device_t_ns=dev)}
    )
    if disp:
        if "effort" in disp and not any(k.startswith("disp_") for k in disp):
            raise FormatError(
                "effort columns need a disp_<unit> column too", path=path, field="effort"
            )
        streams["robot/displacement"] = Stream(t_ns=rel, fields=disp, device_t_ns=dev)
    return streams, plan, pre
