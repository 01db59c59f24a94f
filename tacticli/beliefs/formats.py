"""Beliefs files: JSON or ``.npz`` (chosen by the extension), and JSON priors."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Sequence
from typing import Any

import numpy as np

from tacticli.beliefs.model import VERSION, PairBeliefs
from tacticli.beliefs.statistics import _STATS, _STATS_V1, _Group
from tacticli.errors import FormatError, InputError
from tacticli.fileio import output_error, write_atomic

BELIEFS_FORMAT = "tacticli.beliefs"


def write_beliefs(path: Any, beliefs: PairBeliefs, **meta: Any) -> None:
    """Write fitted beliefs with ``meta`` (e.g. task, source, durations_s) beside them.

    The extension chooses the format: ``.npz`` writes a numpy archive (one JSON member,
    ``header``, plus the statistics of each feature dimension stacked in arrays; much faster
    to read than JSON for large belief sets), anything else JSON. The file appears whole or
    not at all: it is written to a temporary file in the same folder, then renamed.
    """
    if _is_npz(path):
        members = _npz_members(beliefs, meta)
        _write_atomic(path, lambda fh: np.savez(fh, allow_pickle=False, **members), binary=True)
    else:
        doc = {"format": BELIEFS_FORMAT, "meta": meta, "beliefs": beliefs.to_dict()}
        # dumps, not dump: same text, but json.dump never uses the C encoder (2x slower)
        text = json.dumps(doc, allow_nan=False)
        _write_atomic(path, lambda fh: fh.write(text), binary=False)


def read_beliefs(path: Any) -> tuple[PairBeliefs, dict[str, Any]]:
    """(beliefs, meta) from a file written by :func:`write_beliefs` (``.npz`` or JSON)."""
    _not_a_table(path)
    doc = _read_npz(path) if _is_npz(path) else _read_json(path)
    try:
        beliefs = PairBeliefs.from_dict(doc["beliefs"])
    except InputError as exc:
        raise FormatError(str(exc), path=path, field="beliefs") from None
    except KeyError:
        raise FormatError("missing", path=path, field="beliefs") from None
    return beliefs, dict(doc.get("meta") or {})


def read_prior(path: Any, classes: Sequence[Any]) -> dict[str, float]:
    """A prior over ``classes`` from a JSON file, as class -> probability (unnormalised).

    Accepted: ``{"copper": 0.5, ...}``; a list aligned with ``classes``; ``{"classes": [...],
    "posterior": [...]}`` (or ``"prior"``); or ``tacticli classify --json`` output holding one
    row (``--per-object`` on one object gives that).
    """
    doc = _load_json(path)
    names = [str(c) for c in classes]
    field = "prior"
    if isinstance(doc, dict) and isinstance(doc.get("rows"), list):
        if len(doc["rows"]) != 1:
            raise FormatError(
                f"holds {len(doc['rows'])} rows; expected one (classify --per-object on one "
                "object, or a file with one posterior)",
                path=path,
                field="rows",
            )
        doc = {"classes": doc.get("classes"), "posterior": doc["rows"][0].get("posterior")}
    if isinstance(doc, dict) and "classes" in doc:
        field = "posterior" if "posterior" in doc else "prior"
        values, keys = doc.get(field), doc["classes"]
        if not isinstance(keys, list) or not isinstance(values, list) or len(keys) != len(values):
            raise FormatError(
                "expected equally long lists 'classes' and 'posterior' (or 'prior')",
                path=path,
                field=field,
            )
        doc = dict(zip(map(str, keys), values, strict=True))
    elif isinstance(doc, list):
        if len(doc) != len(names):
            raise FormatError(
                f"expected {len(names)} probabilities, one per class ({', '.join(names)}), "
                f"got {len(doc)}",
                path=path,
                field=field,
            )
        doc = dict(zip(names, doc, strict=True))
    if not isinstance(doc, dict):
        raise FormatError("expected a mapping class -> probability", path=path, field=field)
    unknown = sorted(set(map(str, doc)) - set(names))
    if unknown:
        raise FormatError(
            f"unknown classes {unknown}; the beliefs have {', '.join(names)}",
            path=path,
            field=field,
        )
    out = {}
    for k, v in doc.items():
        if not isinstance(v, int | float) or isinstance(v, bool) or not np.isfinite(v) or v < 0:
            raise FormatError(
                f"expected a probability >= 0 for {k!r}, got {v!r}", path=path, field=field
            )
        out[str(k)] = float(v)
    if not any(out.values()):
        raise FormatError("every probability is 0", path=path, field=field)
    return out


_NPZ_HEADER = "header"


def _is_npz(path: Any) -> bool:
    return str(path).lower().endswith(".npz")


def _write_atomic(path: Any, write: Any, binary: bool) -> None:
    try:
        write_atomic(path, write, binary=binary)
    except OSError as exc:
        raise output_error(exc, path) from None


def _npz_members(beliefs: PairBeliefs, meta: dict[str, Any]) -> dict[str, np.ndarray]:
    """Arrays for :func:`write_beliefs`: ``header`` (UTF-8 JSON bytes: format, meta and
    :meth:`PairBeliefs.to_dict` without the statistics) and ``<stat>_<d>`` (P_d, K, ...) per
    feature dimension d, rows in the order the d-dimensional pairs appear in ``pairs``."""
    beliefs._check_fitted()
    order = beliefs._pairs
    header = {
        "format": BELIEFS_FORMAT,
        "meta": meta,
        "beliefs": {
            "type": "PairBeliefs",
            "version": VERSION,
            "params": beliefs.get_params(),
            "classes": beliefs.classes_.tolist(),
            "n_features_in": int(beliefs.n_features_in_),
            "pairs": [
                {"pair": p, "columns": beliefs._columns[p].tolist(), **beliefs._learned(p)}
                for p in order
            ],
        },
    }
    # UTF-8 bytes: a numpy str array would take 4 bytes per character
    text = json.dumps(header, allow_nan=False).encode("utf-8")
    members = {_NPZ_HEADER: np.frombuffer(text, dtype=np.uint8)}
    rows: dict[int, list[int]] = {}
    for p in order:
        d, r = beliefs._where[p]
        rows.setdefault(d, []).append(r)
    for d, rs in rows.items():
        grp = beliefs._groups[d]
        same = rs == list(range(len(grp.pairs)))  # fit keeps rows in pair order: no copy
        for name in _STATS:
            a = getattr(grp, name)
            members[f"{name}_{d}"] = a if same else a[rs]
    return members


def _not_a_table(path: Any) -> None:
    """A features table (Parquet magic, or a .parquet/.csv name) where beliefs were expected is
    a one-line error that says what to do, not a JSON decoding error."""
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError:
        return  # the reader says why it cannot be read
    if magic == b"PAR1" or str(path).lower().endswith((".parquet", ".csv")):
        raise InputError(
            "is a features table, not beliefs; fit beliefs on it first: "
            f"tacticli fit {path} --task TASK -o x.beliefs.json",
            path=path,
        )


def _load_json(path: Any) -> Any:
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=path) from None
    except ValueError as exc:
        raise FormatError(f"not JSON: {exc}", path=path) from None
    return doc


def _read_json(path: Any) -> dict[str, Any]:
    doc = _load_json(path)
    _check_marker(doc, path)
    return doc


def _check_marker(doc: Any, path: Any) -> None:
    if not isinstance(doc, dict) or doc.get("format") != BELIEFS_FORMAT:
        raise FormatError(
            f"expected a {BELIEFS_FORMAT} file (written by `tacticli fit`)",
            path=path,
            field="format",
        )


def _read_npz(path: Any) -> dict[str, Any]:
    """The document :func:`_read_json` would return, its per-pair statistics array rows."""
    try:
        with open(path, "rb") as fh:
            return _parse_npz(fh, path)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=path) from None


def _parse_npz(fh: Any, path: Any) -> dict[str, Any]:
    # a damaged archive raises any of these, depending on where it is cut
    damaged = (OSError, ValueError, EOFError, zipfile.BadZipFile, NotImplementedError, RuntimeError)
    try:
        z = np.load(fh, allow_pickle=False)
    except damaged as exc:
        z = exc
    if not isinstance(z, np.lib.npyio.NpzFile):
        fh.seek(0)
        head = fh.read(4)
        if head == b"PK\x03\x04":
            msg = f"damaged .npz archive ({z}); expected a whole one"
        else:
            msg = "expected an .npz archive (numpy.savez)"
            msg += "; it looks like JSON: name it .json" if head[:1] == b"{" else ""
        raise FormatError(msg, path=path, field="format")
    with z:
        header = _npz_member(z, _NPZ_HEADER, None, np.uint8, path, damaged)
        try:
            doc = json.loads(header.tobytes().decode("utf-8"))
        except ValueError as exc:  # UnicodeDecodeError is a ValueError too
            raise FormatError(f"not JSON: {exc}", path=path, field=_NPZ_HEADER) from None
        _check_marker(doc, path)
        try:
            data = doc["beliefs"]
            k = len(data["classes"])
            dims = [len(e["columns"]) for e in data["pairs"] if "pair" in e]
        except (KeyError, TypeError):
            dims = None
        if dims is None or len(dims) != len(data["pairs"]):
            raise FormatError(
                "expected {classes, pairs: [{pair, columns}, ...], ...}",
                path=path,
                field="beliefs",
            )
        by_d: dict[int, list[int]] = {}  # rows of each d-dimensional member: pairs in order
        for i, d in enumerate(dims):
            by_d.setdefault(d, []).append(i)
        names = _STATS if _version(data) >= 2 else _STATS_V1
        for d, idx in by_d.items():
            empty = _Group(d, k)  # shapes and dtypes of the statistics
            for name in names:
                want = getattr(empty, name)
                a = _npz_member(
                    z,
                    f"{name}_{d}",
                    (len(idx), *want.shape[1:]),
                    want.dtype,
                    path,
                    damaged,
                )
                for row, i in enumerate(idx):
                    data["pairs"][i][name] = a[row]
    return doc


def _npz_member(
    z: Any, name: str, shape: tuple[int, ...] | None, dtype: Any, path: Any, damaged: tuple
) -> np.ndarray:
    """Member ``name`` of an open archive, checked for shape (None: any 1-D) and dtype."""
    try:
        a = z[name]
    except KeyError:
        raise FormatError("missing member", path=path, field=name) from None
    except damaged as exc:
        raise FormatError(f"unreadable member: {exc}", path=path, field=name) from None
    ok_shape = a.ndim == 1 if shape is None else a.shape == shape
    if not ok_shape or a.dtype != dtype:
        want = "(n,)" if shape is None else str(shape)
        raise FormatError(
            f"expected shape {want} of {np.dtype(dtype).name}, got {a.shape} of {a.dtype}",
            path=path,
            field=name,
        )
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise FormatError("expected finite values, got NaN or inf", path=path, field=name)
    return a


def _version(data: Any) -> int:
    v = data.get("version", 1) if isinstance(data, dict) else 1
    return v if isinstance(v, int) else 1
