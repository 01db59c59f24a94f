"""The features table: one row per trial, read and written as Parquet or CSV by extension.

Columns (names are the on-disk format; a hand-written CSV only needs the required ones):

- ``object`` (required): the object's own name.
- ``pair`` or ``movement`` (one required) and ``morphology`` (optional, default ``none``):
  a pair is ``<movement>@<morphology>``; when both are given they must agree.
- Features, one column per (pair, feature), named ``<pair>:<feature>`` (``a0@3mm:pc1``,
  ``press@none:compliance``): a column holds values on its own pair's rows and is empty (NaN)
  on every other row, so that one column means one thing; in Parquet each carries field
  metadata (``pair``, ``feature``, ``description``). This is what tacticli writes: pandas,
  polars and DuckDB read the file with every column named (DuckDB: quote the names,
  ``SELECT "a0@3mm:pc1" FROM 'x.parquet'``).
- Hand-written tables may instead give ``f0``, ``f1``, ... (at least ``f0``): float features
  whose meaning depends on the row's pair; tacticli writes this compact layout itself only for
  tables too large to widen (more than ``WIDE_MAX_CELLS`` cells, e.g. thousands of pairs).
  A pair uses the columns that hold a value for any of its rows, and its unused columns are
  empty (NaN). Tables of earlier versions read this way.
  Either way, a pair's used columns must be filled for all of its rows.
- ``trial_id`` (optional, default ``row<i>``), ``session`` (default ``0``), ``duration_s``
  (the movement's robot time, default NaN), ``sensor`` (default empty).
- Task labels: every other column is a task, named plainly (``texture``, ``stiffness``), its
  values the class names; ``label:<task>`` is accepted as well and read as ``<task>``.
  An empty cell means the trial has no label for that task.

Fitted encoders travel with the table so new trials encode the same way: in Parquet as the
key-value metadata ``tacticli.encoder`` (JSON), for CSV in a sidecar ``<name>.encoder.json``
beside the file (``xu.features.csv`` -> ``xu.features.encoder.json``).
``tacticli.feature_names`` (JSON: pair -> names of its columns) is stored the same way, and
``tacticli.fingerprint``: a short hash of the encoder (:func:`encoding_fingerprint`), which
``fit`` saves in the beliefs so that ``classify`` can refuse a table encoded another way.
"""

from __future__ import annotations

import csv
import functools
import hashlib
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
FINGERPRINT_KEY = "tacticli.fingerprint"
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

    @functools.cached_property
    def pair(self) -> np.ndarray:
        """(N,) pair ids ``<movement>@<morphology>`` (built once: a table's columns never change,
        and per-pair loops over a rebuilt column made ``fit`` quadratic in pairs)."""
        names, codes = self._pair_codes
        pair = np.array(names, dtype=object)[codes] if len(codes) else np.empty(0, object)
        pair.flags.writeable = False
        return pair

    @functools.cached_property
    def _pair_codes(self) -> tuple[list[str], np.ndarray]:
        """(sorted distinct pairs, (N,) index of each row's pair among them)."""
        mov, cm = _factorize(self.movement)
        mor, ch = _factorize(self.morphology)
        combos, codes = np.unique(cm * max(len(mor), 1) + ch, return_inverse=True)
        names = [pair_id(mov[c // max(len(mor), 1)], mor[c % max(len(mor), 1)]) for c in combos]
        rank = np.argsort(np.array(names, dtype=str)) if names else np.empty(0, np.intp)
        where = np.empty_like(rank)
        where[rank] = np.arange(len(rank))
        return [names[i] for i in rank], where[codes.ravel()]

    @functools.cached_property
    def _groups(self) -> dict[str, np.ndarray]:
        """Row indices (ascending) of each pair, pairs sorted, from one stable sort."""
        names, codes = self._pair_codes
        order = np.argsort(codes, kind="stable")
        bounds = np.cumsum(np.bincount(codes, minlength=len(names)))[:-1]
        return dict(zip(names, np.split(order, bounds), strict=True)) if names else {}

    @property
    def pairs(self) -> list[str]:
        """Sorted distinct pairs."""
        return list(self._groups)

    def indices(self, pair: str) -> np.ndarray:
        """(N_p,) ascending row indices of ``pair`` (empty if the table has none)."""
        return self._groups.get(pair, np.empty(0, np.intp))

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
        return int(_used_columns(self.X[self.indices(pair)]))

    def X_for(self, pair: str) -> np.ndarray:
        """(N_p, d_p) features of the rows of ``pair``, without the padding columns."""
        mask = self.indices(pair)
        if not len(mask):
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
            return y if pair is None else y[self.indices(pair)]
        if task not in self.labels:
            raise InputError(
                f"no task {task!r} in the table (tasks: {', '.join(self.tasks) or 'none'})",
                path=self.source or None,
                field=task,
            )
        y = self.labels[task]
        return y if pair is None else y[self.indices(pair)]

    def duration_of(self, pair: str) -> float | None:
        """Median robot time (s) of a pair's trials, None if the table does not say."""
        d = self.duration_s[self.indices(pair)]
        return float(np.nanmedian(d)) if np.isfinite(d).any() else None

    def durations(self, pairs: Sequence[str] | None = None) -> dict[str, float]:
        """``duration_of`` of every pair (or of ``pairs``) that has one, in one sorted pass."""
        groups = self._groups
        names = list(groups) if pairs is None else [p for p in pairs if p in groups]
        if not names:
            return {}
        rows = [groups[p] for p in names]
        gid = np.repeat(np.arange(len(names)), [len(r) for r in rows])
        d = self.duration_s[np.concatenate(rows)]
        has = np.bincount(gid[np.isfinite(d)], minlength=len(names)) > 0
        keep = ~np.isnan(d)  # as nanmedian: NaN ignored, inf counts
        gid, d = gid[keep], d[keep]
        order = np.lexsort((d, gid))
        gid, d = gid[order], d[order]
        n = np.bincount(gid, minlength=len(names))
        start = np.cumsum(n) - n
        lo, hi = start + (n - 1) // 2, start + n // 2
        ok = has & (n > 0)
        med = (d[lo[ok]] + d[hi[ok]]) / 2
        return dict(zip(np.asarray(names, dtype=object)[ok].tolist(), med.tolist(), strict=True))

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

    def to_pandas(self) -> Any:
        """A pandas DataFrame, one row per trial: the id columns, one column per task, and one
        column per (pair, feature) named ``<pair>:<feature>`` (e.g. ``a0@3mm:pc1``,
        ``press@none:compliance``), empty (NaN) on the rows of other pairs, so that each
        column means one thing."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise InputError("to_pandas needs pandas: pip install pandas") from exc
        cols: dict[str, Any] = {
            "trial_id": self.trial_id,
            "object": self.object,
            "movement": self.movement,
            "morphology": self.morphology,
            "pair": self.pair,
            "session": self.session,
            "sensor": self.sensor,
            "duration_s": self.duration_s,
        }
        for task in self.tasks:
            cols[task if task not in cols else f"label:{task}"] = self.labels[task]
        pair = self.pair
        for p in self.pairs:
            rows = pair == p
            for j, name in enumerate(self.names_for(p)):
                v = np.full(len(self), np.nan)
                v[rows] = self.X[rows, j]
                cols[f"{p}:{name}"] = v
        return pd.DataFrame(cols)

    @functools.cached_property
    def fingerprint(self) -> str | None:
        """:func:`encoding_fingerprint` of the table's encoder; None without one (hand-written)."""
        return encoding_fingerprint(self.encoder)

    def summary(self) -> dict[str, Any]:
        """Counts for a CLI summary."""
        return {
            "trials": len(self),
            "pairs": len(self.pairs),
            "objects": len(self.objects),
            "tasks": self.tasks,
            "dims": {p: self.n_features(p) for p in self.pairs},
        }


def encoding_fingerprint(encoder: Mapping[str, Any] | None) -> str | None:
    """16 hex digits of the sha256 of the encoder's canonical JSON (kind, parameters, fitted
    state, the source column names); None without an encoder. The feature names of each pair
    follow from it; they are not hashed on their own because a table of new trials names only
    the pairs it holds, a subset of the training table's."""
    if not encoder:
        return None
    text = json.dumps(encoder, sort_keys=True, separators=(",", ":"), default=_plain)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _plain(value: Any) -> Any:
    """A numpy scalar or array as the JSON value it is written as (so the hash survives a
    write and read)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON: {type(value).__name__}")


def describe_encoder(encoder: Mapping[str, Any] | None) -> str:
    """``pca(n_components=3; fit on 48 trials)``: kind and a short summary of the parameters."""
    if not encoder:
        return "no encoder"
    params = dict(encoder.get("params") or {})
    shown = ", ".join(f"{k}={v}" for k, v in sorted(params.items()) if v is not None)
    if len(shown) > 60:
        shown = shown[:57] + "..."
    n = len(encoder.get("fit_trial_ids") or ())
    fitted = f"; fit on {n} trials" if n else ""
    return f"{encoder.get('kind', '?')}({shown}{fitted})"


def check_encoding(
    table: FeatureTable, meta: Mapping[str, Any], beliefs_path: Any = None
) -> str | None:
    """Check that ``table`` was encoded as the beliefs' training table (``meta`` of the beliefs).

    Raises InputError when the fingerprints differ; returns a one-line warning when the table
    has none (hand-written); None when they agree or the beliefs predate fingerprints.
    """
    expected = meta.get("fingerprint")
    if not expected:
        return None
    where = table.source or "the table"
    if table.fingerprint is None:
        return (
            f"warning: {where} carries no encoding fingerprint (hand-written?); "
            "its columns are taken to mean what the beliefs' training table's meant"
        )
    if table.fingerprint == expected:
        return None
    ours, theirs = describe_encoder(table.encoder), describe_encoder(meta.get("encoder"))
    same = " (same kind and parameters, fitted on other trials)" if ours == theirs else ""
    training = meta.get("source") or "TRAINING.features.parquet"
    kind = (meta.get("encoder") or {}).get("kind", "<kind>")
    raise InputError(
        f"encoded with {ours} [{table.fingerprint}], but the beliefs"
        f"{' ' + str(beliefs_path) if beliefs_path else ''} were fit on a table encoded with "
        f"{theirs} [{expected}]{same}: the columns mean other things; "
        f"re-encode with the training table's encoder: tacticli encode {kind} NEW.mcap "
        f"--using {training} -o new.features.parquet",
        path=table.source or None,
    )


def _str_array(values: Any, n: int, name: str, default: str | None = None) -> np.ndarray:
    if values is None:
        if default is None:
            raise FormatError(f"column {name!r} is required")
        return np.full(n, default, dtype=object)
    arr = np.empty(len(values), dtype=object)
    arr[:] = _strs(values)
    if len(arr) != n:
        raise FormatError(f"column {name!r} has {len(arr)} rows, expected {n}")
    return arr


def _factorize(values: Any) -> tuple[list[Any], np.ndarray]:
    """(distinct values in order of appearance, (N,) index of each value among them): a dict
    pass, far faster than sorting Python objects."""
    index = {v: i for i, v in enumerate(dict.fromkeys(values))}
    return list(index), np.fromiter(map(index.__getitem__, values), np.intp, len(values))


def _strs(values: Any) -> list[str]:
    """``values`` as strings, None as ''; a list that already holds only str is kept as it is."""
    if isinstance(values, list | np.ndarray) and set(map(type, values)) <= {str}:
        return list(values)
    return ["" if v is None else str(v) for v in values]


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
def not_a_table_message(path: str | os.PathLike[str]) -> str:
    """What to say of a file given where a features table was expected."""
    if str(path).lower().endswith((".beliefs.json", ".beliefs.npz", ".json", ".npz")):
        return (
            "is a beliefs file, not a features table: rank and classify take beliefs; fit, "
            "evaluate and replay take a table (.parquet or .csv) from `tacticli encode`"
        )
    return "expected a .parquet or .csv features table; run `tacticli encode` first"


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
        raise InputError(not_a_table_message(p), path=p)
    return _from_columns(columns, meta, p)


def _read_parquet(p: Path) -> tuple[dict[str, list[Any]], dict[str, Any]]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:  # ParquetFile, not pq.read_table: that imports pyarrow.dataset, which imports pandas
        with pq.ParquetFile(p) as fh:
            # label and id columns repeat a few values over many rows: read as dictionaries
            # (each distinct string made once); trial ids are distinct, read them plainly
            text = [
                f.name
                for f in fh.schema_arrow
                if f.name != "trial_id" and pa.types.is_string(f.type)
            ]
        with pq.ParquetFile(p, read_dictionary=text) as fh:
            tbl = fh.read()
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
    return {name: _arrow_values(name, tbl.column(name)) for name in tbl.column_names}, meta


def _arrow_values(name: str, col: Any) -> Any:
    """A float feature column as an array (nulls -> NaN, no Python objects), others as a list."""
    import pyarrow as pa

    if pa.types.is_floating(col.type) and (
        name == "duration_s" or _FEATURE_RE.match(name) or _wide_columns({name: 0})
    ):
        return _float_values(col)
    if pa.types.is_dictionary(col.type):
        return _dictionary_values(col)
    return col.to_pylist()


def _dictionary_values(col: Any) -> list[Any]:
    """The values of a dictionary-encoded column as a list (nulls as None)."""
    import pyarrow as pa

    out: list[Any] = []
    for chunk in col.chunks:
        if chunk.null_count or not len(chunk):
            out += chunk.to_pylist()
            continue
        words = np.empty(len(chunk.dictionary), dtype=object)
        words[:] = chunk.dictionary.to_pylist()
        ind = chunk.indices
        sign = "u" if pa.types.is_unsigned_integer(ind.type) else "i"  # uint8 codes past 127
        dtype = np.dtype(f"{sign}{ind.type.bit_width // 8}")
        codes = np.frombuffer(ind.buffers()[1], dtype, len(ind), ind.offset * dtype.itemsize)
        out += words[codes].tolist()
    return out


def _float_values(col: Any) -> np.ndarray:
    """(N,) float64 of a floating-point Arrow column, nulls as NaN, read from its buffers:
    ``to_numpy`` would import pandas (pyarrow's pandas shim checks every conversion)."""
    out = np.empty(len(col))
    i = 0
    for chunk in col.chunks:
        n = len(chunk)
        if not n:
            continue
        validity, data = chunk.buffers()[:2]
        dtype = np.dtype(f"f{chunk.type.bit_width // 8}")
        out[i : i + n] = np.frombuffer(data, dtype, n, chunk.offset * dtype.itemsize)
        if chunk.null_count:
            bits = np.unpackbits(
                np.frombuffer(validity, np.uint8), count=chunk.offset + n, bitorder="little"
            )
            out[i : i + n][bits[chunk.offset :] == 0] = np.nan
        i += n
    return out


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


def _wide_columns(columns: Mapping[str, Any]) -> list[str]:
    """``<pair>:<feature>`` columns (a ``label:`` column is a task, not a feature)."""
    return [
        c
        for c in columns
        if ":" in c
        and not c.startswith(LABEL_PREFIX)
        and c.partition(":")[0]
        and c.partition(":")[2]
    ]


def _wide_block(
    columns: dict[str, Any], wide: list[str], pair_of_row: np.ndarray, p: Path
) -> tuple[np.ndarray, dict[str, tuple[str, ...]]]:
    """(N, d_max) features and each pair's names from ``<pair>:<feature>`` columns."""
    by_pair: dict[str, list[str]] = {}
    for c in wide:
        by_pair.setdefault(c.partition(":")[0], []).append(c)
    unknown = sorted(set(by_pair) - set(pair_of_row.tolist()))
    if unknown:
        raise FormatError(
            f"feature column of pair {unknown[0]!r}, which no row has",
            path=p,
            field=by_pair[unknown[0]][0],
        )
    d = max((len(v) for v in by_pair.values()), default=0)
    X = np.full((len(pair_of_row), d), np.nan)
    for pr, cols in by_pair.items():
        rows = pair_of_row == pr
        for j, c in enumerate(cols):
            v = _floats(columns[c], p, c)
            stray = np.flatnonzero(~rows & ~np.isnan(v))
            if len(stray):
                raise FormatError(
                    f"row {stray[0] + 2} holds a value, but its pair is "
                    f"{pair_of_row[stray[0]]} (a <pair>:<feature> column is empty on other "
                    "pairs' rows)",
                    path=p,
                    field=c,
                )
            X[rows, j] = v[rows]
    names = {pr: tuple(c.partition(":")[2] for c in cols) for pr, cols in by_pair.items()}
    return X, names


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
    wide = _wide_columns(columns)
    if wide and not fcols:
        return _from_wide(columns, meta, p, wide)
    if not fcols or fcols[0][0] != 0:
        raise FormatError(
            "expected feature columns <pair>:<feature> (e.g. a0@3mm:pc1), or f0, f1, ... "
            "(none named f0)",
            path=p,
            field="f0",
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
    names = {str(k): tuple(v) for k, v in dict(meta.get(NAMES_KEY, {})).items()}
    return _build(columns, meta, p, X, names, {c for _, c in fcols})


def _from_wide(
    columns: dict[str, list[Any]], meta: dict[str, Any], p: Path, wide: list[str]
) -> FeatureTable:
    if "object" not in columns:
        raise FormatError("missing required column (the object's name)", path=p, field="object")
    n = len(columns["object"])
    movement, morphology = _pairs(columns, n, p)
    pair = np.array([pair_id(m, h) for m, h in zip(movement, morphology, strict=True)])
    X, names = _wide_block(columns, wide, pair, p)
    return _build(columns, meta, p, X, names, set(wide))


def _build(
    columns: dict[str, list[Any]],
    meta: dict[str, Any],
    p: Path,
    X: np.ndarray,
    names: dict[str, tuple[str, ...]],
    feature_cols: set[str],
) -> FeatureTable:
    n = len(columns["object"])
    obj = _strings(columns["object"], p, "object", required=True)
    movement, morphology = _pairs(columns, n, p)
    labels = {}
    for c in columns:
        if c in META_COLUMNS or c in feature_cols:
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
        feature_names=names,
        encoder=meta.get(ENCODER_KEY),
        source=str(p),
    )
    _check_filled(table, p)
    return table


def _floats(values: list[Any], p: Path, col: str) -> np.ndarray:
    if not any(isinstance(v, bool) for v in values[:1]):
        try:  # numbers, numeric strings and None (-> NaN) in one C loop; errors named below
            return np.array(values, dtype=float)
        except (TypeError, ValueError):
            pass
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
    out = _strs(values)
    if required and "" in out:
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
        # split each distinct pair once: tables repeat a few pairs over many rows
        names, inverse = _factorize(_strings(columns["pair"], p, "pair", required=True))
        split = [split_pair(v) for v in names]
        pm = np.array([m for m, _ in split], dtype=object)[inverse]
        ph = np.array([h for _, h in split], dtype=object)[inverse]
        if has_mov:
            bad = np.flatnonzero(
                (pm != np.asarray(movement, object)) | (ph != np.asarray(morph, object))
            )
            if len(bad):
                i = int(bad[0])
                raise FormatError(
                    f"row {i + 2}: pair {pm[i]}@{ph[i]} disagrees with movement "
                    f"{movement[i]!r} and morphology {morph[i]!r}",
                    path=p,
                    field="pair",
                )
        else:
            movement, morph = pm.tolist(), ph.tolist()
    return movement, morph


def _check_filled(table: FeatureTable, p: Path) -> None:
    if (problem := _hole(table)) is not None:
        field, what, row = problem
        raise FormatError(what if row is None else f"row {row + 2} {what}", path=p, field=field)


def _hole(table: FeatureTable) -> tuple[str, str, int | None] | None:
    """The first reason ``table`` cannot be read back: (field, what, row). ``row`` is the table
    row of a trial without a value where other trials of its pair have one, else None (no
    rows, or a pair without values)."""
    if not len(table):
        return "trial_id", "the table has no rows", None
    for pr in table.pairs:
        idx = table.indices(pr)
        Xp = table.X[idx]
        d = _used_columns(Xp)
        if d == 0:
            return "f0", f"pair {pr!r} has no feature values", None
        holes = np.argwhere(~np.isfinite(Xp[:, :d]))
        if len(holes):
            r, c = holes[0]
            what = f"(pair {pr}) has no value while other trials of the pair do"
            return f"f{c}", what, int(idx[r])
    return None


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
    clash += [t for t in table.labels if ":" in t and not t.startswith(LABEL_PREFIX)]
    if clash:
        raise InputError(f"task name {clash[0]!r} clashes with a feature column", field=clash[0])
    for task in table.tasks:
        cols[task] = table.labels[task].tolist()
    if wide_layout(table):
        cols.update(_feature_columns(table))
    else:
        for j in range(table.X.shape[1]):
            cols[f"f{j}"] = table.X[:, j].tolist()
    return cols


# A wide table holds N x (features of all pairs) cells, mostly empty: 2,700 pairs x 2 PCs x 216k
# trials would be 1.2e9 cells (9 GB in memory) for 432k values. Past this many cells tables are
# written in the compact f0.. layout (feature names still in the metadata).
WIDE_MAX_CELLS = 20_000_000


def wide_layout(table: FeatureTable) -> bool:
    """Whether ``table`` is written with one column per (pair, feature)."""
    n_cols = sum(table.n_features(p) for p in table.pairs)
    return len(table) * n_cols <= WIDE_MAX_CELLS


def feature_column(pair: str, name: str) -> str:
    """The on-disk name of feature ``name`` of ``pair``: ``<pair>:<name>``."""
    return f"{pair}:{name}"


def _feature_columns(table: FeatureTable) -> dict[str, list[float]]:
    """One column per (pair, feature), NaN on other pairs' rows."""
    out: dict[str, np.ndarray] = {}
    pair = table.pair
    for p in table.pairs:
        rows = pair == p
        for j, name in enumerate(table.names_for(p)):
            col = feature_column(p, name)
            if col in out:
                raise InputError(f"pair {p}: two features named {name!r}", field=col)
            v = np.full(len(table), np.nan)
            v[rows] = table.X[rows, j]
            out[col] = v.tolist()
    return out


# what each BioTac feature means (tacticli.encode.biotac.FEATURES): the Parquet field
# description of a biotac column; here, as the encoders import this module, not it them
BIOTAC_FEATURES: dict[str, str] = {
    "compliance": "ln((ΔE + 1) / (Δdisp_mm + 0.001)) over the configured electrodes, onset to "
    "compliance_s (needs a robot/* disp_<unit> stream)",
    "texture": "log10 var(PAC band-passed 20-500 Hz) over the middle of the contact, counts²",
    "thermal": "ΔTAC from contact onset to thermal_s, counts",
    "thermal_mean": "mean TAC over the thermal window minus the onset value, counts",
    "tdc_delta": "ΔTDC from contact onset to thermal_s, counts",
    "roughness": "log10 PAC power in the band (Welch PSD over the span), counts²",
    "fineness": "spectral centroid of PAC in the band, Hz",
    "traction": "mean tangential / mean normal force over the span (needs a force_n field)",
    "pac_bands": "log10 PAC power per band: band_20_50, band_50_100, band_100_200, band_200_500",
    "pdc_delta": "PDC at compliance_s minus its pre-contact baseline, counts",
    "electrodes_total": "sum of |ΔE| over all electrodes (19; 24 on a BioTac SP) at "
    "compliance_s, counts",
    "electrode_deltas": "each electrode's change at compliance_s: e1_delta..e19_delta "
    "(..e24_delta on a BioTac SP), counts",
}


def _describe(table: FeatureTable, pair: str, name: str) -> dict[bytes, bytes]:
    """Parquet field metadata of one feature column: its pair, feature and a description."""
    kind = (table.encoder or {}).get("kind", "")
    text = {
        "pca": "principal component of the pair's frames minus the first, min-max scaled with "
        "training statistics (Scimeca eq. 1-4); dimensionless",
        "lda": "linear discriminant of the pair's features (training classes); dimensionless",
        "standard": "the feature standardised with training mean and deviation; dimensionless",
    }.get(kind, "")
    if kind == "biotac":
        base = name.split("[", 1)[0]  # fingers=each names columns texture[F0], ...
        if base.startswith("band_"):
            base = "pac_bands"
        elif re.fullmatch(r"e\d+_delta", base):
            base = "electrode_deltas"
        text = BIOTAC_FEATURES.get(base, "")
    meta = {"pair": pair, "feature": name, "encoder": kind, "description": text}
    return {k.encode(): v.encode() for k, v in meta.items()}


def write_table(table: FeatureTable, path: str | os.PathLike[str]) -> Path:
    """Write ``table`` as Parquet or CSV (by extension), with its encoder and feature names."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise InputError("expected an output name ending in .parquet or .csv", path=p)
    if (problem := _hole(table)) is not None:
        # read_table refuses such a file: say so now, not at the next command
        field, what, row = problem
        if row is not None:
            what = f"trial {table.trial_id[row]!r} {what}"
        raise InputError(f"{what}: not written, it could not be read back", path=p, field=field)
    cols = _columns(table)
    names = {k: list(v) for k, v in table.feature_names.items()}
    p.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        wide = (
            {feature_column(pr, nm): (pr, nm) for pr in table.pairs for nm in table.names_for(pr)}
            if wide_layout(table)
            else {}
        )
        fields, arrays = [], []
        for k, v in cols.items():
            if k in wide:  # empty cells (other pairs' rows) are nulls
                arrays.append(_float_array(v, nan_is_null=True))
                fields.append(pa.field(k, pa.float64(), metadata=_describe(table, *wide[k])))
            else:
                floats = k == "duration_s" or _FEATURE_RE.match(k)
                arrays.append(_float_array(v) if floats else _string_array(v))
                fields.append(pa.field(k, arrays[-1].type))
        meta = {NAMES_KEY: json.dumps(names)}
        if table.encoder is not None:
            meta[ENCODER_KEY] = json.dumps(table.encoder)
        if table.fingerprint is not None:
            meta[FINGERPRINT_KEY] = table.fingerprint
        schema = pa.schema(fields, metadata=meta)
        with atomic_output(p, binary=True) as fh:
            pq.write_table(pa.Table.from_arrays(arrays, schema=schema), fh)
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
        side_doc = {
            "encoder": table.encoder,
            "feature_names": names,
            "fingerprint": table.fingerprint,
            "rows": len(table.trial_id),
        }
        write_pair([(sidecar_path(p), json.dumps(side_doc, indent=1).encode()), (p, data)])
    return p


# Arrow arrays are built from their buffers: pa.array() asks pyarrow's pandas shim whether the
# values are a pandas object, and that imports pandas (0.35-0.5 s of CPU) in every command that
# writes a table.
def _float_array(values: Sequence[float], *, nan_is_null: bool = False) -> Any:
    """A float64 Arrow array of ``values``; NaN becomes null with ``nan_is_null`` (as
    ``pa.array(..., from_pandas=True)``), else it stays a NaN value (as ``pa.array``)."""
    import pyarrow as pa

    v = np.ascontiguousarray(values, dtype=np.float64)
    empty = np.isnan(v) if nan_is_null else None
    if empty is None or not empty.any():
        return pa.Array.from_buffers(pa.float64(), len(v), [None, pa.py_buffer(v)], null_count=0)
    bitmap = np.packbits(~empty, bitorder="little")
    return pa.Array.from_buffers(
        pa.float64(),
        len(v),
        [pa.py_buffer(bitmap), pa.py_buffer(np.where(empty, 0.0, v))],
        null_count=int(empty.sum()),
    )


def _string_array(values: Sequence[str]) -> Any:
    """A UTF-8 Arrow string array of ``values`` (no nulls): offsets and bytes built by numpy;
    ``large_string`` only past 2 GiB of text, where 32-bit offsets end."""
    import pyarrow as pa

    text = "".join(values)
    if text.isascii():  # one character is one byte: no per-value encoding
        data = text.encode("ascii")
        lengths = np.fromiter(map(len, values), np.int64, len(values))
    else:
        encoded = [v.encode("utf-8") for v in values]
        data = b"".join(encoded)
        lengths = np.fromiter(map(len, encoded), np.int64, len(encoded))
    offsets = np.zeros(len(values) + 1, np.int64)
    np.cumsum(lengths, out=offsets[1:])
    typ = pa.large_string()
    if offsets[-1] <= np.iinfo(np.int32).max:
        typ, offsets = pa.string(), offsets.astype(np.int32)
    return pa.Array.from_buffers(
        typ, len(values), [None, pa.py_buffer(offsets), pa.py_buffer(data)], null_count=0
    )
