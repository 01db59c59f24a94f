"""Decode once: every file's trials cached as one checked binary entry (DESIGN §9).

An entry is keyed by the file's absolute path (so a rewritten file replaces its old entry
instead of piling up) and records the size, mtime and BLAKE2 hash of the whole file it was
decoded from; it is served only when all three still match, so a file rewritten in place with
the same size and a restored mtime is decoded again. The entry itself is a magic string, a
BLAKE2 hash of everything after it, a JSON header and the raw bytes of a few concatenated
arrays; it is served only when that hash matches, its dtypes are plain numbers and its shapes
add up. Nothing in it is executed (no pickle): a damaged or planted entry is decoded again.

Entries live in ``<cache_dir>/trials``, a folder tacticli creates with mode 0700 and refuses to
use when another user owns it or others may write to it (then it decodes without caching).
Only files that read intact are cached, so a damaged file is re-examined on every read.
"""

from __future__ import annotations

import dataclasses
import gc
import hashlib
import json
import os
import struct
import warnings
from collections.abc import Callable, Collection, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.errors import StoreError
from tacticli.fileio import write_atomic
from tacticli.paths import cache_dir, private_dir
from tacticli.records import Morphology, Movement, Stream, Trial
from tacticli.store.reader import ReadReport, dataset_files, iter_file

_MAGIC = b"tacticli-trials\x00\x02"  # the last byte is the format version
_DIGEST = 32
_LEN = struct.Struct("<Q")
_DTYPES = frozenset("biuf")  # plain numbers only: no objects, no structured or void types


def file_hash(path: str | os.PathLike[str]) -> str:
    """BLAKE2b of a file's whole content (about 300 MB/s: far cheaper than decoding it)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "blake2b").hexdigest()


def _source(path: Path) -> dict[str, Any]:
    st = os.stat(path)
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "hash": file_hash(path)}


def _root(cache_root: Path | None) -> Path | None:
    try:
        return private_dir(cache_root or cache_dir() / "trials")
    except StoreError as exc:
        warnings.warn(f"not caching decoded trials: {exc}", stacklevel=3)
        return None


def _entry_path(root: Path, path: Path) -> Path:
    key = hashlib.blake2b(os.fsencode(path.resolve()), digest_size=16).hexdigest()
    return root / f"{key}.trials"


# ------------------------------------------------------------------------------ packing
def _pack(trials: list[Trial]) -> tuple[dict[str, Any], list[tuple[str, np.ndarray]]]:
    """(JSON-able description, named arrays): labels, movements and stream layouts are shared
    by many trials, so each is stored once and referenced by index."""
    kinds = ("movements", "morphologies", "labels", "metas", "layouts")
    tables: dict[str, dict[str, int]] = {k: {} for k in kinds}
    columns: dict[str, list[np.ndarray]] = {}

    def ref(kind: str, value: Any) -> int:
        key = json.dumps(value, sort_keys=True)
        return tables[kind].setdefault(key, len(tables[kind]))

    rows = []
    for t in trials:
        layout = [[name, list(s.fields)] for name, s in t.streams.items()]
        rows.append(
            [
                t.trial_id,
                t.sensor,
                t.object,
                ref("movements", t.movement.to_dict()),
                ref("morphologies", t.morphology.to_dict()),
                t.session,
                ref("labels", dict(t.labels)),
                int(t.start_ns),
                t.source,
                bool(t.complete),
                ref("metas", dict(t.meta)),
                ref("layouts", layout),
                [len(s) for s in t.streams.values()],
            ]
        )
        for name, s in t.streams.items():
            dev = s.device_t_ns if s.device_t_ns is not None else s.t_ns
            columns.setdefault(f"{name}|t_ns", []).append(np.asarray(s.t_ns, np.int64))
            columns.setdefault(f"{name}|device_t_ns", []).append(np.asarray(dev, np.int64))
            for f, v in s.fields.items():
                columns.setdefault(f"{name}|{f}", []).append(np.asarray(v))
    desc: dict[str, Any] = {k: [json.loads(key) for key in v] for k, v in tables.items()}
    desc["rows"] = rows
    arrays = [(k, np.ascontiguousarray(np.concatenate(v))) for k, v in columns.items()]
    return desc, arrays


def _str_dict(d: dict[str, Any]) -> dict[str, str]:
    return {str(k): str(v) for k, v in d.items()}


def _unpack(desc: dict[str, Any], arrays: dict[str, np.ndarray]) -> list[Trial]:
    movements = [Movement.from_dict(m) for m in desc["movements"]]
    morphologies = [Morphology.from_dict(m) for m in desc["morphologies"]]
    labels, metas = ([_str_dict(d) for d in desc[k]] for k in ("labels", "metas"))
    layouts = desc["layouts"]
    offsets = dict.fromkeys(arrays, 0)
    # per layout, per stream: its arrays' keys, built once rather than once per trial
    plans = [
        [
            (name, f"{name}|t_ns", f"{name}|device_t_ns", [(f, f"{name}|{f}") for f in fields])
            for name, fields in layout
        ]
        for layout in layouts
    ]
    trials = []
    for row in desc["rows"]:
        tid, sensor, obj, mi, oi, session, li, start, source, complete, ei, lay, counts = row
        streams = {}
        for (name, tk, dk, fks), n in zip(plans[lay], counts, strict=True):
            a = offsets[tk]
            b = a + n
            for key in (tk, dk, *(k for _, k in fks)):
                if offsets[key] != a:
                    raise ValueError("stream lengths do not add up")
                offsets[key] = b
            streams[name] = Stream(
                t_ns=arrays[tk][a:b],
                device_t_ns=arrays[dk][a:b],
                fields={f: arrays[k][a:b] for f, k in fks},
            )
        trials.append(
            Trial(
                trial_id=str(tid),
                sensor=str(sensor),
                object=str(obj),
                movement=movements[mi],
                morphology=morphologies[oi],
                session=str(session),
                labels=labels[li],
                start_ns=int(start),
                streams=streams,
                source=str(source),
                complete=bool(complete),
                meta=metas[ei],
            )
        )
    # every slice ended inside its array: offsets only grew, so checking the ends suffices
    if any(offsets[k] != len(v) for k, v in arrays.items()):
        raise ValueError("stream lengths do not add up to the arrays")
    return trials


# ------------------------------------------------------------------------------ entry files
def _save(cp: Path, source: dict[str, Any], report: ReadReport, trials: list[Trial]) -> None:
    desc, arrays = _pack(trials)
    specs, offset = [], 0
    for name, a in arrays:
        specs.append({"name": name, "dtype": a.dtype.str, "shape": a.shape, "offset": offset})
        offset += a.nbytes
    header = json.dumps(
        {
            "source": source,
            "report": dataclasses.asdict(report),
            "arrays": specs,
            "trials": desc,
        }
    ).encode()
    h = hashlib.blake2b(digest_size=_DIGEST)
    parts = [_LEN.pack(len(header)), header, *(memoryview(a).cast("B") for _, a in arrays)]
    for p in parts:
        h.update(p)

    def write(fh: Any) -> None:
        fh.write(_MAGIC)
        fh.write(h.digest())
        for p in parts:
            fh.write(p)

    try:
        write_atomic(cp, write, binary=True)
    except OSError as exc:  # a full or read-only cache costs speed, never a result
        warnings.warn(f"could not cache decoded trials in {cp.parent}: {exc}", stacklevel=3)


def _load(cp: Path, source: dict[str, Any]) -> tuple[ReadReport, list[Trial]]:
    """The entry's report and trials; ValueError when it is not a whole, matching entry."""
    with open(cp, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        buf = bytearray(size)  # writable, so the arrays are too (as decoded ones are)
        if f.readinto(buf) != size:
            raise ValueError("short read")
    head = len(_MAGIC) + _DIGEST
    if size < head + _LEN.size or bytes(buf[: len(_MAGIC)]) != _MAGIC:
        raise ValueError("not a trials cache entry of this version")
    view = memoryview(buf)
    if hashlib.blake2b(view[head:], digest_size=_DIGEST).digest() != bytes(buf[len(_MAGIC) : head]):
        raise ValueError("content hash mismatch")
    (n,) = _LEN.unpack_from(buf, head)
    start = head + _LEN.size
    meta = json.loads(bytes(view[start : start + n]))
    if meta["source"] != source:
        raise ValueError("entry of another version of the file")
    base = start + n
    arrays = {}
    for spec in meta["arrays"]:
        dt = np.dtype(str(spec["dtype"]))
        if dt.kind not in _DTYPES or dt.hasobject:
            raise ValueError(f"dtype {dt} not allowed")
        shape = tuple(int(s) for s in spec["shape"])
        count = int(np.prod(shape, dtype=np.int64))
        arrays[str(spec["name"])] = np.frombuffer(
            buf, dt, count, base + int(spec["offset"])
        ).reshape(shape)
    known = {f.name for f in dataclasses.fields(ReadReport)}
    report = ReadReport(**{k: v for k, v in meta["report"].items() if k in known})
    # thousands of small objects and no cycles: the collector's passes would be most of it
    enabled = gc.isenabled()
    gc.disable()
    try:
        return report, _unpack(meta["trials"], arrays)
    finally:
        if enabled:
            gc.enable()


def _read_file(f: Path, root: Path | None, reports: list[ReadReport] | None) -> list[Trial]:
    cp = None if root is None else _entry_path(root, f)
    source = _source(f) if cp is not None else {}
    if cp is not None and cp.is_file():
        try:
            report, trials = _load(cp, source)
        except (OSError, ValueError, KeyError, TypeError, IndexError, struct.error):
            pass  # stale, damaged or planted: decoded again below and replaced
        else:
            report.path = str(f)
            if reports is not None:
                reports.append(report)
            return trials
    rep = ReadReport()
    trials = list(iter_file(f, report=rep))
    if reports is not None:
        reports.append(rep)
    # re-checked after decoding: a file that changed while it was read is not cached
    if cp is not None and rep.intact and trials and _source(f) == source:
        _save(cp, source, rep, trials)
    return trials


def read_cached(
    path: str | os.PathLike[str],
    *,
    cache_root: Path | None = None,
    reports: list[ReadReport] | None = None,
    objects: Collection[str] | None = None,
    movements: Collection[str] | None = None,
    morphologies: Collection[str] | None = None,
    sessions: Collection[str] | None = None,
    on_file: Callable[[Path], None] | None = None,
) -> list[Trial]:
    """All trials of a file or folder (as ``read_trials``), decoded once and served from the
    cache after that; ``reports`` gets one ReadReport per file, ``on_file`` is called after each."""
    root = _root(cache_root)
    out: list[Trial] = []
    for f in dataset_files(path):
        out.extend(_read_file(f, root, reports))
        if on_file is not None:
            on_file(f)
    if any(v is not None for v in (objects, movements, morphologies, sessions)):
        out = select(
            out, objects=objects, movements=movements, morphologies=morphologies, sessions=sessions
        )
    return out


def _strs(values: Iterable[Any] | None) -> set[str] | None:
    return None if values is None else {str(v) for v in values}


def select(
    trials: list[Trial],
    *,
    objects: Collection[str] | None = None,
    movements: Collection[str] | None = None,
    morphologies: Collection[str] | None = None,
    sessions: Collection[str] | None = None,
) -> list[Trial]:
    """Filter trials by label, like ``iter_trials``' filters."""
    obj, mov, mor, ses = (_strs(v) for v in (objects, movements, morphologies, sessions))
    return [
        t
        for t in trials
        if (obj is None or t.object in obj)
        and (mov is None or t.movement.id in mov)
        and (mor is None or t.morphology.id in mor)
        and (ses is None or t.session in ses)
    ]
