"""CSV files to trials and to a session: the files a glob names, their labels, streams and
times (:func:`read_csv_trials`), and ``import csv`` (:func:`import_csv`)."""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from tacticli.errors import InputError
from tacticli.importers import (
    ImportSummary,
    Progress,
    Timer,
    source_pattern,
    source_str,
    with_progress,
    write_counted,
)
from tacticli.importers.csv.columns import (
    DEFAULT_STREAM,
    TRIAL_GAP_NS,
    _read_streams,
    parse_columns,
)
from tacticli.importers.csv.labels import (
    SPECIAL,
    label_regex,
    mapped_labels,
    path_labels,
    read_labels_csv,
    user_regex,
)
from tacticli.importers.csvfile import (
    TIME_UNITS,
)
from tacticli.records import (
    NO_MORPHOLOGY,
    SENSORS,
    Morphology,
    Movement,
    Stream,
    Trial,
)
from tacticli.store import topic_for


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
