"""Generic per-trial CSV files -> tacticli sessions.

One CSV file per trial, a header row, one row per frame. Columns are recognised by name
(case-insensitive, ``_`` optional before an index, leading zeros allowed):

=================  ======================================================================
field              recognised column names
=================  ======================================================================
time               ``t``/``time``/``timestamp`` (seconds, or ``--time-unit``),
                   ``t_s``/``t_ms``/``t_us``/``t_ns`` (and ``time_us``, ...)
electrodes         ``e1..eN``, ``ele1..eleN``, ``electrode_1..electrode_N`` (BioTac: 19)
pdc, tac, tdc      ``pdc``, ``tac``, ``tdc``
pac                ``pac1..pacN`` (BioTac: 22 per frame)
taxels             ``taxel1..taxelN`` (CySkin)
disp_<unit>        ``disp_mm``, ``disp_m``, ``disp_um`` or ``disp_mm_x``/``disp_mm_1``, ...
effort             ``effort``, ``effort_x``/``effort_1``, ...
=================  ======================================================================

Anything else needs ``--columns`` (``field=glob`` pairs, e.g. ``electrodes=E*,pdc=P``;
``ignore=glob`` drops columns); an unknown column is an error naming the file and the column.
Indexed columns are ordered by their number. Sensor values must be integers (they are raw ADC
counts) and are stored exactly; times are converted to integer ns exactly (decimal arithmetic).

Labels come from the path: ``--labels '{object}/{object}_{trial}_bio.csv'`` matches the end of
each path; every ``{name}`` becomes a label, ``*`` matches anything within one folder level;
``{name:d}`` matches digits and ``{name:a}`` letters (``{object}{trial:d}.csv`` reads
``mug12.csv``). ``--labels-regex`` takes a Python regex with named groups instead, and
``--labels-csv`` a mapping file (a ``file`` column, then one column per label) for names that
follow no pattern.
``{object}``, ``{movement}``, ``{morphology}``, ``{session}`` fill the trial's own fields
(``{object}`` is also kept as the ``object`` label) and ``{trial}`` only names the trial.
The trial id is the file's path relative to the glob's fixed prefix, without its suffix.

Timing: with a time column, its values (shifted to start at 0 if negative) are the device
times; trials keep their own times when they do not overlap the previous trial, and are placed
1 s after it otherwise. Without a time column, frames are ``1 / rate`` apart (BioTac 100 Hz,
CySkin 50 Hz unless ``--rate-hz``).
"""

from __future__ import annotations

import csv as stdcsv
import glob
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.errors import FormatError, InputError
from tacticli.importers import (
    ImportSummary,
    Progress,
    Timer,
    source_pattern,
    source_str,
    with_progress,
    write_counted,
)
from tacticli.importers.csvfile import (
    TIME_UNITS,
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
    NO_MORPHOLOGY,
    SENSORS,
    Morphology,
    Movement,
    Stream,
    Trial,
)
from tacticli.store import topic_for

SPECIAL = ("object", "movement", "morphology", "session", "trial")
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


# -- labels from paths ---------------------------------------------------------------------------
_PLACEHOLDER = re.compile(r"(\{[A-Za-z_][A-Za-z0-9_]*(?::[da])?\}|\*)")
_KIND = {"": "[^/]+", "d": "[0-9]+", "a": "[A-Za-z]+"}


def label_regex(pattern: str) -> re.Pattern[str]:
    """``{object}/{object}_{trial}_bio.csv`` -> a regex matching the end of a path.

    ``{name}`` matches within one folder level (as much as it can), ``{name:d}`` digits only,
    ``{name:a}`` letters only; a ``{name}`` directly followed by another field matches as little
    as it can, so ``{object}{trial:d}.csv`` reads ``mug12.csv`` as object ``mug``, trial ``12``.
    """
    out, seen = [], set()
    toks = [t for t in _PLACEHOLDER.split(pattern.replace(os.sep, "/")) if t]
    for i, tok in enumerate(toks):
        if tok == "*":
            out.append("[^/]*")
        elif _PLACEHOLDER.fullmatch(tok):
            name, _, kind = tok[1:-1].partition(":")
            nxt = toks[i + 1] if i + 1 < len(toks) else ""
            body = _KIND[kind]
            if not kind and nxt.startswith("{"):
                body += "?"
            out.append(f"(?P={name})" if name in seen else f"(?P<{name}>{body})")
            seen.add(name)
        else:
            if "{" in tok or "}" in tok:
                raise InputError(
                    f"bad field in the labels pattern near {tok!r}: use {{name}}, {{name:d}} "
                    "(digits) or {name:a} (letters)",
                    field="--labels",
                )
            out.append(re.escape(tok))
    return re.compile("(?:^|/)" + "".join(out) + "$")


def user_regex(text: str) -> re.Pattern[str]:
    """``--labels-regex``: a Python regex whose named groups are labels, searched in the path."""
    try:
        rx = re.compile(text)
    except re.error as exc:
        raise InputError(f"not a regular expression ({exc})", field="--labels-regex") from exc
    if not rx.groupindex:
        raise InputError(
            "the regex names no group; write e.g. '(?P<object>[a-z]+)(?P<trial>[0-9]+)[.]csv$'",
            field="--labels-regex",
        )
    return rx


def path_labels(
    path: str | os.PathLike[str], regex: re.Pattern[str], pattern: str, option: str = "--labels"
) -> dict[str, str]:
    m = regex.search(Path(path).as_posix())
    if m is None:
        raise FormatError(
            f"path does not match the labels pattern {pattern!r}", path=path, field=option
        )
    return {k: v for k, v in m.groupdict().items() if v is not None}


def read_labels_csv(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    """``--labels-csv``: a mapping file with a ``file`` column (a path relative to the mapping
    file's folder, or a bare file name) and one column per label."""
    p = Path(path)
    if not p.is_file():
        raise InputError("no such file", path=p, field="--labels-csv")
    try:
        with open(p, newline="", encoding="utf-8-sig") as fh:
            rows = list(stdcsv.reader(fh))
    except (UnicodeDecodeError, stdcsv.Error) as exc:
        raise FormatError(
            f"not a readable UTF-8 CSV ({exc})", path=p, field="--labels-csv"
        ) from exc
    if not rows:
        raise FormatError("empty file (expected a header with a 'file' column)", path=p)
    header = [h.strip() for h in rows[0]]
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    for n, r in enumerate(body):
        if len(r) != len(header):
            raise FormatError(
                f"line {n + 2} has {len(r)} values, the header has {len(header)}", path=p
            )
    cols = {h: [r[k] for r in body] for k, h in enumerate(header)}
    if "file" not in cols:
        raise FormatError("expected a 'file' column naming each CSV", path=p, field="file")
    out: dict[str, dict[str, str]] = {}
    for i, f in enumerate(cols["file"]):
        key = f.strip().replace(os.sep, "/")
        if not key:
            raise FormatError(f"line {i + 2}: empty file name", path=p, field="file")
        if key in out:
            raise FormatError(f"line {i + 2}: {key} is listed twice", path=p, field="file")
        out[key] = {k: v[i].strip() for k, v in cols.items() if k != "file" and v[i].strip()}
    return out


def mapped_labels(
    path: Path, table: Mapping[str, dict[str, str]], base: Path, source: str
) -> dict[str, str]:
    """The ``--labels-csv`` row of ``path``: by its path relative to the mapping file's
    folder, else by its file name."""
    try:
        rel = path.resolve().relative_to(base.resolve()).as_posix()
    except ValueError:
        rel = None
    for key in (rel, path.name):
        if key is not None and key in table:
            return dict(table[key])
    raise FormatError(f"{path.name} is not listed in the labels file", path=source, field="file")


# -- column plans ------------------------------------------------------------------------------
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


# -- trials ----------------------------------------------------------------------------------------
def csv_files(pattern: str) -> tuple[list[Path], Path]:
    """Files matching a glob (``**`` allowed), sorted, and the glob's fixed prefix folder."""
    p = Path(pattern)
    if p.is_dir():
        pattern = str(p / "*.csv")
    files = sorted(Path(f) for f in glob.glob(pattern, recursive=True) if Path(f).is_file())
    if not files:
        raise InputError("no files match", path=pattern)
    fixed = []
    for part in Path(pattern).parts:
        if glob.has_magic(part):
            break
        fixed.append(part)
    root = Path(*fixed) if fixed else Path(".")
    if root == Path(pattern):
        root = root.parent
    return files, root


def read_csv_trials(
    pattern: str,
    *,
    sensor: str,
    labels: str | None = None,
    labels_regex: str | None = None,
    labels_csv: str | os.PathLike[str] | None = None,
    columns: str | Mapping[str, Sequence[str]] | None = None,
    object: str | None = None,
    movement: str | None = None,
    morphology: str | None = None,
    session: str | None = None,
    time_unit: str | None = None,
    rate_hz: float | None = None,
    stream: str | None = None,
    delimiter: str | None = None,
    files: Sequence[Path] | None = None,
) -> Iterator[Trial]:
    """Trials of every CSV file matching ``pattern`` (see the module docstring)."""
    if sensor not in SENSORS:
        raise InputError(f"expected one of {', '.join(SENSORS)}", field="--sensor")
    if time_unit is not None and time_unit not in TIME_UNITS:
        raise InputError(f"expected one of {', '.join(TIME_UNITS)}", field="--time-unit")
    if rate_hz is not None and not rate_hz > 0:
        raise InputError("expected a positive rate", field="--rate-hz")
    if stream is not None:
        topic_for(stream)
        # one name after the sensor: 'biotac/a/b' would split into streams nobody reads back
        if not re.fullmatch(rf"{sensor}/[A-Za-z0-9_-]+", stream):
            raise InputError(
                f"expected a {sensor}/<name> stream (<name>: letters, digits, _ or -), "
                f"got {stream!r}",
                field="--stream",
            )
    if delimiter is not None and len(delimiter) != 1:
        raise InputError(f"expected one character, got {delimiter!r}", field="--delimiter")
    mapping = (
        parse_columns(columns) if isinstance(columns, str) or columns is None else dict(columns)
    )
    found, root = csv_files(pattern)
    files = list(found if files is None else files)
    if sum(x is not None for x in (labels, labels_regex, labels_csv)) > 1:
        raise InputError("give one of --labels, --labels-regex and --labels-csv", field="--labels")
    option = "--labels-regex" if labels_regex else "--labels"
    regex = label_regex(labels) if labels else user_regex(labels_regex) if labels_regex else None
    table = read_labels_csv(labels_csv) if labels_csv is not None else None
    has_object = (regex is not None and "object" in regex.groupindex) or (
        table is not None and all("object" in v for v in table.values())
    )
    if object is None and not has_object:
        raise InputError(
            "expected {object} in the labels pattern (or an object column), or --object",
            field=option if table is None else "--labels-csv",
        )

    prev_end: int | None = None
    for path in files:
        if table is not None:
            got = mapped_labels(path, table, Path(labels_csv).parent, str(labels_csv))
        elif regex is not None:
            got = path_labels(path, regex, labels or labels_regex or "", option)
        else:
            got = {}
        obj = got.get("object") or object or ""
        mov = got.get("movement") or movement or "unknown"
        mor = got.get("morphology") or morphology or NO_MORPHOLOGY
        ses = got.get("session") or session or "0"
        streams, _plan, pre = _read_streams(
            path,
            sensor=sensor,
            mapping=mapping,
            time_unit=time_unit,
            rate_hz=rate_hz,
            stream=stream,
            delimiter=delimiter,
        )
        first = next(iter(streams.values()))
        own = int(first.device_t_ns[0]) if first.device_t_ns is not None else 0
        start = own if prev_end is None or own > prev_end else prev_end + TRIAL_GAP_NS
        streams = {
            k: Stream(t_ns=start + s.t_ns, fields=s.fields, device_t_ns=s.device_t_ns)
            for k, s in streams.items()
        }
        duration = int(first.t_ns[-1]) / 1e9 if len(first) else 0.0
        try:
            rel = path.relative_to(root)
        except ValueError:
            rel = path
        trial_labels = {k: v for k, v in got.items() if k not in SPECIAL}
        if obj:
            trial_labels["object"] = obj
        trial = Trial(
            trial_id=rel.with_suffix("").as_posix(),
            sensor=sensor,
            object=obj,
            movement=Movement(
                mov, mov if mov in ("press", "slide", "static", "hold") else "other", {}, duration
            ),
            morphology=Morphology(mor),
            session=ses,
            labels=dict(sorted(trial_labels.items())),
            start_ns=start,
            streams=streams,
            # the hash of the bytes the parse read, not a second read of the file
            source=f"{source_str(path, root, digest=False)}#sha256:{pre.sha256}",
        )
        prev_end = trial.end_ns
        yield trial


def import_csv(
    pattern: str,
    out: str | os.PathLike[str],
    *,
    sensor: str,
    progress: Progress | None = None,
    **options: Any,
) -> ImportSummary:
    """Import per-trial CSV files into one MCAP file (options as in ``read_csv_trials``)."""
    files, root = csv_files(pattern)
    out = Path(out)
    summary = ImportSummary(importer="csv", source=pattern, files_read=len(files))
    meta = {
        "sensor": sensor,
        "source_dataset": "csv",
        "source": source_pattern(pattern, root),
        "importer": "tacticli.importers.csv",
        "file_count": len(files),
        "labels_pattern": options.get("labels") or "",
        "columns": options.get("columns") or "",
    }
    if options.get("rate_hz"):
        stream = options.get("stream") or DEFAULT_STREAM.get(sensor, sensor)
        meta["rates_hz"] = {stream: options["rate_hz"]}
    trials = read_csv_trials(pattern, sensor=sensor, files=files, **options)
    with Timer() as timer, with_progress(trials, progress, len(files), "csv") as bar:
        write_counted(out, bar, summary, metadata=meta)
    summary.seconds = timer.seconds
    return summary
