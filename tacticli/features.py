"""The features table: one row per trial, read and written as Parquet or CSV by extension.

Columns (names are the on-disk format; a hand-written CSV only needs the required ones):

- ``object`` (required): the object's own name.
- ``pair`` or ``movement`` (one required) and ``morphology`` (optional, default ``none``):
  a pair is ``<movement>@<morphology>``; when both are given they must agree.
- ``f0``, ``f1``, ... (at least ``f0`` required): float features. Pairs may use different
  numbers of dimensions: a pair uses the columns that hold a value for any of its rows, and its
  unused columns are empty (NaN). A pair's used columns must be filled for all of its rows.
- ``trial_id`` (optional, default ``row<i>``), ``session`` (default ``0``), ``duration_s``
  (the movement's robot time, default NaN), ``sensor`` (default empty).
- Task labels: every other column is a task, named plainly (``texture``, ``stiffness``), its
  values the class names; ``label:<task>`` is accepted as well and read as ``<task>``.
  An empty cell means the trial has no label for that task.

Fitted encoders travel with the table so new trials encode the same way: in Parquet as the
key-value metadata ``tacticli.encoder`` (JSON), for CSV in a sidecar ``<name>.encoder.json``
beside the file (``xu.features.csv`` -> ``xu.features.encoder.json``).
``tacticli.feature_names`` (JSON: pair -> names of its columns) is stored the same way.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.errors import FormatError, InputError
from tacticli.fileio import atomic_output, write_pair
from tacticli.records import NO_MORPHOLOGY, pair_id, split_pair

META_COLUMNS = (
    "trial_id",
    "object",
    "movement",
    "morphology",
    "pair",
    "session",
    "duration_s",
    "sensor",
)
LABEL_PREFIX = "label:"
ENCODER_KEY = "tacticli.encoder"
NAMES_KEY = "tacticli.feature_names"
_FEATURE_RE = re.compile(r"^f(\d+)$")


@dataclass(frozen=True)
class FeatureTable:
    """Per-trial features. Every array has one row per trial (N rows).

    ``X`` (N, d_max) float: NaN in the columns a row's pair does not use. ``labels`` maps a task
    to (N,) class names ('' = unlabelled). ``feature_names`` maps a pair to the names of its
    columns (e.g. ``("compliance",)``); ``encoder`` is the fitted encoder's ``to_dict()`` or None.
    """

    trial_id: np.ndarray
    object: np.ndarray
    movement: np.ndarray
    morphology: np.ndarray
    X: np.ndarray
    labels: Mapping[str, np.ndarray] = field(default_factory=dict)
    session: np.ndarray | None = None
    duration_s: np.ndarray | None = None
    sensor: np.ndarray | None = None
    feature_names: Mapping[str, Sequence[str]] = field(default_factory=dict)
    encoder: Mapping[str, Any] | None = None
    source: str = ""

    def __post_init__(self) -> None:
        n = len(self.trial_id)
        X = np.asarray(self.X, dtype=float)
        if X.ndim != 2 or X.shape[0] != n:
            raise FormatError(
                f"X must be (N, d) with N={n}, got shape {X.shape}", path=self.source or None
            )
        object.__setattr__(self, "X", X)
        for name in ("trial_id", "object", "movement", "morphology"):
            object.__setattr__(self, name, _str_array(getattr(self, name), n, name))
        object.__setattr__(self, "session", _str_array(self.session, n, "session", "0"))
        object.__setattr__(self, "sensor", _str_array(self.sensor, n, "sensor", ""))
        dur = np.full(n, np.nan) if self.duration_s is None else np.asarray(self.duration_s, float)
        object.__setattr__(self, "duration_s", dur)
        object.__setattr__(
            self, "labels", {str(k): _str_array(v, n, k) for k, v in dict(self.labels).items()}
        )

    # ------------------------------------------------------------------ shape
    def __len__(self) -> int:
        return len(self.trial_id)

    @property
    def pair(self) -> np.ndarray:
        """(N,) pair ids ``<movement>@<morphology>``."""
        return np.array(
            [pair_id(m, h) for m, h in zip(self.movement, self.morphology, strict=True)],
            dtype=object,
        )

    @property
    def pairs(self) -> list[str]:
        """Sorted distinct pairs."""
        return sorted(set(self.pair.tolist()))

    @property
    def tasks(self) -> list[str]:
        """Label columns (tasks), sorted."""
        return sorted(self.labels)

    @property
    def objects(self) -> list[str]:
        return sorted(set(self.object.tolist()))

    def rows(self, pair: str) -> np.ndarray:
        """(N,) boolean mask of the rows of ``pair``."""
        return self.pair == pair

    def n_features(self, pair: str) -> int:
        """Number of columns ``pair`` uses."""
        return int(_used_columns(self.X[self.rows(pair)]))

    def X_for(self, pair: str) -> np.ndarray:
        """(N_p, d_p) features of the rows of ``pair``, without the padding columns."""
        mask = self.rows(pair)
        if not mask.any():
            raise InputError(
                f"no trials of pair {pair!r} (pairs: {', '.join(self.pairs)})",
                path=self.source or None,
                field="pair",
            )
        Xp = self.X[mask]
        return Xp[:, : _used_columns(Xp)]

    def y_for(self, task: str, pair: str | None = None) -> np.ndarray:
        """(N,) or (N_p,) class labels of ``task``, '' where unlabelled; the task ``object``
        is the object column itself (identification)."""
        if task == "object" and task not in self.labels:
            y = np.asarray(self.object, dtype=object)
            return y if pair is None else y[self.rows(pair)]
        if task not in self.labels:
            raise InputError(
                f"no task {task!r} in the table (tasks: {', '.join(self.tasks) or 'none'})",
                path=self.source or None,
                field=task,
            )
        y = self.labels[task]
        return y if pair is None else y[self.rows(pair)]

    def duration_of(self, pair: str) -> float | None:
        """Median robot time (s) of a pair's trials, None if the table does not say."""
        d = self.duration_s[self.rows(pair)]
        return float(np.nanmedian(d)) if np.isfinite(d).any() else None

    def names_for(self, pair: str) -> list[str]:
        """Names of the columns of ``pair`` (``f0``... when the encoder gave none)."""
        d = self.n_features(pair)
        names = list(self.feature_names.get(pair, ()))
        return names if len(names) == d else [f"f{i}" for i in range(d)]

    def subset(self, mask: np.ndarray) -> FeatureTable:
        """The rows where ``mask`` is True (boolean mask or index array)."""
        m = np.asarray(mask)
        return replace(
            self,
            trial_id=self.trial_id[m],
            object=self.object[m],
            movement=self.movement[m],
            morphology=self.morphology[m],
            X=self.X[m],
            labels={k: v[m] for k, v in self.labels.items()},
            session=self.session[m],
            duration_s=self.duration_s[m],
            sensor=self.sensor[m],
        )

    def summary(self) -> dict[str, Any]:
        """Counts for a CLI summary."""
        return {
            "trials": len(self),
            "pairs": len(self.pairs),
            "objects": len(self.objects),
            "tasks": self.tasks,
            "dims": {p: self.n_features(p) for p in self.pairs},
        }


def _str_array(values: Any, n: int, name: str, default: str | None = None) -> np.ndarray:
    if values is None:
        if default is None:
            raise FormatError(f"column {name!r} is required")
        return np.full(n, default, dtype=object)
    arr = np.array(["" if v is None else str(v) for v in values], dtype=object)
    if len(arr) != n:
        raise FormatError(f"column {name!r} has {len(arr)} rows, expected {n}")
    return arr


def _used_columns(Xp: np.ndarray) -> int:
    """Number of leading columns holding a value in any row (columns past it are padding)."""
    used = ~np.all(np.isnan(Xp), axis=0) if len(Xp) else np.zeros(Xp.shape[1], bool)
    return int(np.flatnonzero(used)[-1] + 1) if used.any() else 0


def concat_features(blocks: Mapping[str, np.ndarray], pair: np.ndarray) -> np.ndarray:
    """(N, d_max) matrix from per-pair blocks (N_p, d_p) placed at the rows of each pair.

    ``blocks`` must be in the same order as the pair's rows in ``pair``; padding is NaN.
    """
    d = max((b.shape[1] for b in blocks.values()), default=0)
    X = np.full((len(pair), d), np.nan)
    for p, block in blocks.items():
        X[np.flatnonzero(pair == p), : block.shape[1]] = block
    return X


# ---------------------------------------------------------------------------------------- read
def read_table(path: str | os.PathLike[str]) -> FeatureTable:
    """Read a features table (``.parquet`` or ``.csv``); errors name the file and the column."""
    p = Path(path)
    if not p.exists():
        raise InputError("no such file", path=p)
    suffix = p.suffix.lower()
    if suffix == ".parquet":
        columns, meta = _read_parquet(p)
    elif suffix == ".csv":
        columns, meta = _read_csv(p)
    else:
        raise InputError("expected a .parquet or .csv features table", path=p)
    return _from_columns(columns, meta, p)


def _read_parquet(p: Path) -> tuple[dict[str, list[Any]], dict[str, Any]]:
    import pyarrow.parquet as pq

    try:
        tbl = pq.read_table(p)
    except Exception as exc:  # pyarrow raises several unrelated types for a bad file
        raise FormatError(f"not a readable Parquet file ({exc})", path=p) from exc
    raw = tbl.schema.metadata or {}
    meta = {}
    for key in (ENCODER_KEY, NAMES_KEY):
        if key.encode() in raw:
            try:
                meta[key] = json.loads(raw[key.encode()])
            except json.JSONDecodeError as exc:
                raise FormatError(f"metadata is not JSON ({exc})", path=p, field=key) from exc
    return {name: tbl.column(name).to_pylist() for name in tbl.column_names}, meta


def _read_csv(p: Path) -> tuple[dict[str, list[Any]], dict[str, Any]]:
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if not header:
                raise FormatError("empty CSV (no header row)", path=p)
            header = [h.strip() for h in header]
            rows = list(reader)
    except UnicodeDecodeError as exc:
        raise FormatError("not a UTF-8 text CSV", path=p) from exc
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise FormatError(f"duplicate column(s) {', '.join(dup)}", path=p)
    rows = [r for r in rows if any(c.strip() for c in r)]
    for i, r in enumerate(rows):
        if len(r) != len(header):
            raise FormatError(
                f"row {i + 2} has {len(r)} cells, the header has {len(header)}", path=p
            )
    columns = {h: [r[j].strip() for r in rows] for j, h in enumerate(header)}
    meta: dict[str, Any] = {}
    side = sidecar_path(p)
    if side.exists():
        try:
            data = json.loads(side.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise FormatError(f"not JSON ({exc})", path=side) from exc
        _check_pinned(p, data, len(rows))
        meta = {k: data[k] for k in ("encoder", "feature_names") if k in data}
        meta = {ENCODER_KEY if k == "encoder" else NAMES_KEY: v for k, v in meta.items()}
    return columns, meta


def _check_pinned(p: Path, side: dict[str, Any], n_rows: int) -> None:
    """A CSV written by tacticli carries its row count and hash in the sidecar."""
    if "rows" in side and side["rows"] != n_rows:
        raise FormatError(
            f"has {n_rows} rows, its sidecar {sidecar_path(p).name} says {side['rows']}: "
            "the file is cut short or was replaced without its sidecar",
            path=p,
        )
    if "rows" in side:
        with open(p, "rb") as fh:
            fh.seek(max(0, p.stat().st_size - 1))
            if fh.read(1) not in (b"\n", b""):
                raise FormatError("is cut short (its last row does not end)", path=p)


def _from_columns(columns: dict[str, list[Any]], meta: dict[str, Any], p: Path) -> FeatureTable:
    fcols = sorted(
        ((int(m.group(1)), c) for c in columns if (m := _FEATURE_RE.match(c))), key=lambda t: t[0]
    )
    if not fcols or fcols[0][0] != 0:
        raise FormatError(
            "expected feature columns f0, f1, ... (none named f0)", path=p, field="f0"
        )
    gaps = [f"f{i}" for i, (j, _) in enumerate(fcols) if i != j]
    if gaps:
        raise FormatError(
            f"feature columns must be f0..f{len(fcols) - 1} without gaps", path=p, field=gaps[0]
        )
    if "object" not in columns:
        raise FormatError("missing required column (the object's name)", path=p, field="object")
    n = len(columns["object"])
    X = np.empty((n, len(fcols)))
    for j, (_, c) in enumerate(fcols):
        X[:, j] = _floats(columns[c], p, c)
    obj = _strings(columns["object"], p, "object", required=True)
    movement, morphology = _pairs(columns, n, p)
    labels = {}
    for c in columns:
        if c in META_COLUMNS or _FEATURE_RE.match(c):
            continue
        task = c[len(LABEL_PREFIX) :] if c.startswith(LABEL_PREFIX) else c
        if not task:
            raise FormatError("empty task name", path=p, field=c)
        labels[task] = _strings(columns[c], p, c)
    trial_id = (
        _strings(columns["trial_id"], p, "trial_id", required=True)
        if "trial_id" in columns
        else [f"row{i}" for i in range(n)]
    )
    table = FeatureTable(
        trial_id=trial_id,
        object=obj,
        movement=movement,
        morphology=morphology,
        X=X,
        labels=labels,
        session=_strings(columns["session"], p, "session") if "session" in columns else None,
        duration_s=_floats(columns["duration_s"], p, "duration_s")
        if "duration_s" in columns
        else None,
        sensor=_strings(columns["sensor"], p, "sensor") if "sensor" in columns else None,
        feature_names={str(k): tuple(v) for k, v in dict(meta.get(NAMES_KEY, {})).items()},
        encoder=meta.get(ENCODER_KEY),
        source=str(p),
    )
    _check_filled(table, p)
    return table


def _floats(values: list[Any], p: Path, col: str) -> np.ndarray:
    out = np.empty(len(values))
    for i, v in enumerate(values):
        if v is None or (isinstance(v, str) and v.strip().lower() in ("", "nan", "na")):
            out[i] = np.nan
            continue
        try:
            out[i] = float(v)
        except (TypeError, ValueError):
            raise FormatError(
                f"row {i + 2}: expected a number, got {v!r}", path=p, field=col
            ) from None
    return out


def _strings(values: list[Any], p: Path, col: str, required: bool = False) -> list[str]:
    out = ["" if v is None else str(v) for v in values]
    if required:
        empty = [i for i, v in enumerate(out) if not v]
        if empty:
            raise FormatError(f"row {empty[0] + 2}: empty value", path=p, field=col)
    return out


def _pairs(columns: dict[str, list[Any]], n: int, p: Path) -> tuple[list[str], list[str]]:
    has_pair, has_mov = "pair" in columns, "movement" in columns
    if not (has_pair or has_mov):
        raise FormatError(
            "missing required column: give 'pair' or 'movement'", path=p, field="pair"
        )
    if has_mov:
        movement = _strings(columns["movement"], p, "movement", required=True)
        morph = (
            [m or NO_MORPHOLOGY for m in _strings(columns["morphology"], p, "morphology")]
            if "morphology" in columns
            else [NO_MORPHOLOGY] * n
        )
    if has_pair:
        split = [split_pair(v) for v in _strings(columns["pair"], p, "pair", required=True)]
        if has_mov:
            for i, (pm, ph) in enumerate(split):
                if (pm, ph) != (movement[i], morph[i]):
                    raise FormatError(
                        f"row {i + 2}: pair {pm}@{ph} disagrees with movement {movement[i]!r} "
                        f"and morphology {morph[i]!r}",
                        path=p,
                        field="pair",
                    )
        else:
            movement, morph = [m for m, _ in split], [h for _, h in split]
    return movement, morph


def _check_filled(table: FeatureTable, p: Path) -> None:
    if not len(table):
        raise FormatError("the table has no rows", path=p)
    pair = table.pair
    for pr in table.pairs:
        idx = np.flatnonzero(pair == pr)
        Xp = table.X[idx]
        d = _used_columns(Xp)
        if d == 0:
            raise FormatError(f"pair {pr!r} has no feature values", path=p, field="f0")
        holes = np.argwhere(~np.isfinite(Xp[:, :d]))
        if len(holes):
            r, c = holes[0]
            raise FormatError(
                f"row {idx[r] + 2} (pair {pr}) has no value while other trials of the pair do",
                path=p,
                field=f"f{c}",
            )


# --------------------------------------------------------------------------------------- write
def sidecar_path(path: str | os.PathLike[str]) -> Path:
    """``x.features.csv`` -> ``x.features.encoder.json``."""
    p = Path(path)
    return (
        p.with_name(p.name[: -len(p.suffix)] + ".encoder.json")
        if p.suffix
        else p.with_name(p.name + ".encoder.json")
    )


def _columns(table: FeatureTable) -> dict[str, list[Any]]:
    cols: dict[str, list[Any]] = {
        "trial_id": table.trial_id.tolist(),
        "object": table.object.tolist(),
        "movement": table.movement.tolist(),
        "morphology": table.morphology.tolist(),
        "pair": table.pair.tolist(),
        "session": table.session.tolist(),
        "sensor": table.sensor.tolist(),
        "duration_s": table.duration_s.tolist(),
    }
    clash = sorted(set(table.labels) & set(META_COLUMNS)) + [
        t for t in table.labels if _FEATURE_RE.match(t)
    ]
    if clash:
        raise InputError(f"task name {clash[0]!r} clashes with a reserved column", field=clash[0])
    for task in table.tasks:
        cols[task] = table.labels[task].tolist()
    for j in range(table.X.shape[1]):
        cols[f"f{j}"] = table.X[:, j].tolist()
    return cols


def write_table(table: FeatureTable, path: str | os.PathLike[str]) -> Path:
    """Write ``table`` as Parquet or CSV (by extension), with its encoder and feature names."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise InputError("expected an output name ending in .parquet or .csv", path=p)
    cols = _columns(table)
    names = {k: list(v) for k, v in table.feature_names.items()}
    p.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        arrays = {
            k: pa.array(
                v, type=pa.float64() if (k == "duration_s" or _FEATURE_RE.match(k)) else pa.string()
            )
            for k, v in cols.items()
        }
        meta = {NAMES_KEY: json.dumps(names)}
        if table.encoder is not None:
            meta[ENCODER_KEY] = json.dumps(table.encoder)
        with atomic_output(p, binary=True) as fh:
            pq.write_table(pa.table(arrays).replace_schema_metadata(meta), fh)
    else:
        buf = io.StringIO(newline="")
        w = csv.writer(buf)
        w.writerow(list(cols))
        for row in zip(*cols.values(), strict=True):
            w.writerow(
                [
                    ""
                    if isinstance(v, float) and np.isnan(v)
                    else (repr(v) if isinstance(v, float) else v)
                    for v in row
                ]
            )
        data = buf.getvalue().encode("utf-8")
        # the sidecar pins the CSV's row count: a cut CSV is refused on reading
        side_doc = {"encoder": table.encoder, "feature_names": names, "rows": len(table.trial_id)}
        write_pair([(sidecar_path(p), json.dumps(side_doc, indent=1).encode()), (p, data)])
    return p
