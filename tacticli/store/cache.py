"""Decode once: every file's trials cached as one checked binary entry (DESIGN §9).

An entry is keyed by the file's absolute path (so a rewritten file replaces its old entry
instead of piling up) and records the size, mtime and XXH3-128 hash of the whole file it was
decoded from; it is served only when all three still match, so a file rewritten in place with
the same size and a restored mtime is decoded again. A file is read once for decoding and its
hash is taken of exactly those bytes, so an entry never holds arrays of content other than
the content its hash names. The entry itself is a magic string, an XXH3-128 hash of
everything after it, a JSON header and the raw bytes of a few concatenated arrays; it is
served only when that hash matches, its dtypes are plain numbers and its shapes add up.
Nothing in it is executed (no pickle): a damaged or planted entry is decoded again.

XXH3 rather than a cryptographic hash: both are there to detect change and damage, which a
128-bit XXH3 does as surely at about 25 GB/s against BLAKE2b's 0.9 (on PHAC's 14 MB of
arrays that was most of a cache hit). Neither keeps out a planted entry: anyone who can
write the private folder can compute either; the folder's ownership and mode do that.

Entries live in ``<cache_dir>/trials``, a folder tacticli creates with mode 0700 and refuses to
use when another user owns it or others may write to it (then it decodes without caching).
Only files that read intact are cached, so a damaged file is re-examined on every read.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import hashlib
import json
import os
import struct
import warnings
from collections.abc import Callable, Collection, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import xxhash

from tacticli.errors import InputError, StoreError
from tacticli.fileio import write_atomic
from tacticli.paths import cache_dir, private_dir
from tacticli.records import Morphology, Movement, Stream, Trial
from tacticli.store.reader import ReadReport, dataset_files, iter_file

_MAGIC = b"tacticli-trials\x00\x03"  # the last byte is the format version
_DIGEST = 16  # XXH3-128
_LEN = struct.Struct("<Q")
_PIECE = 1 << 10  # bytes per piece on average from which a column is written piece by piece
_DTYPES = frozenset("biuf")  # plain numbers only: no objects, no structured or void types


def file_hash(path: str | os.PathLike[str]) -> str:
    """XXH3-128 of a file's whole content, read in blocks (far cheaper than decoding it)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, xxhash.xxh3_128).hexdigest()  # type: ignore[arg-type]


def _source(path: Path) -> dict[str, Any]:
    st = os.stat(path)
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "hash": file_hash(path)}


def _snapshot(path: Path) -> tuple[bytes, dict[str, Any]]:
    """The file's bytes, read once to be decoded, and the source record of exactly them."""
    try:
        with open(path, "rb") as f:
            st = os.fstat(f.fileno())
            data = f.read()
    except OSError as exc:
        raise InputError(f"cannot open: {exc.strerror}", path=path) from exc
    digest = xxhash.xxh3_128_hexdigest(data)
    return data, {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "hash": digest}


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
def _movement_key(m: Movement) -> tuple[Any, ...]:
    """A key as exact as the movement's JSON: -0.0 and 0.0 compare equal, so a zero adds the
    text of the values (rare enough that the plain tuple stays the common, fast key)."""
    items = tuple(m.params.items())
    key = (m.id, m.kind, items, m.duration_s)
    if m.duration_s == 0 or 0 in m.params.values():
        key += (repr(items), repr(m.duration_s))
    return key


class _Table:
    """Distinct values by a hashable key, each stored once and referenced by index."""

    def __init__(self) -> None:
        self.index: dict[Any, int] = {}
        self.values: list[Any] = []

    def ref(self, key: Any, value: Callable[[], Any]) -> int:
        i = self.index.get(key)
        if i is None:
            i = self.index[key] = len(self.values)
            self.values.append(value())
        return i


def _pack(trials: list[Trial]) -> tuple[dict[str, Any], list[tuple[str, list[np.ndarray]]]]:
    """(JSON-able description, named arrays as the pieces they concatenate): labels, movements
    and stream layouts are shared by many trials, so each is stored once and referenced by
    index. Keys are tuples of the exact values, not JSON text: encoding four small documents
    per trial was most of packing the 2,160 trials of a Scimeca experiment."""
    movements, morphologies, labels, metas, layouts = (_Table() for _ in range(5))
    columns: dict[str, list[np.ndarray]] = {}
    rows = []
    for t in trials:
        m, mo, streams = t.movement, t.morphology, t.streams
        lay = tuple((name, tuple(s.fields)) for name, s in streams.items())
        rows.append(
            [
                t.trial_id,
                t.sensor,
                t.object,
                movements.ref(_movement_key(m), m.to_dict),
                morphologies.ref((mo.id, mo.description), mo.to_dict),
                t.session,
                labels.ref(tuple(t.labels.items()), lambda t=t: dict(t.labels)),
                int(t.start_ns),
                t.source,
                bool(t.complete),
                metas.ref(tuple(t.meta.items()), lambda t=t: dict(t.meta)),
                layouts.ref(lay, lambda lay=lay: [[n, list(f)] for n, f in lay]),
                [len(s) for s in streams.values()],
            ]
        )
        for name, s in streams.items():
            dev = s.device_t_ns if s.device_t_ns is not None else s.t_ns
            columns.setdefault(f"{name}|t_ns", []).append(np.asarray(s.t_ns, np.int64))
            columns.setdefault(f"{name}|device_t_ns", []).append(np.asarray(dev, np.int64))
            for f, v in s.fields.items():
                columns.setdefault(f"{name}|{f}", []).append(np.asarray(v))
    desc: dict[str, Any] = {
        "movements": movements.values,
        "morphologies": morphologies.values,
        "labels": labels.values,
        "metas": metas.values,
        "layouts": layouts.values,
        "rows": rows,
    }
    return desc, [(k, _pieces(v)) for k, v in columns.items()]


def _pieces(parts: list[np.ndarray]) -> list[np.ndarray]:
    """A column's pieces, C-contiguous, whose raw bytes one after another are those of their
    concatenation. Pieces of a KiB or more are written as they are (concatenating PHAC's
    14 MB cost 11 ms, 7 % of its first read); smaller ones, or ones whose dtypes or trailing
    shapes differ, are concatenated (a write per 4-frame trial costs more than the copy)."""
    a = parts[0]
    if sum(p.nbytes for p in parts) >= _PIECE * len(parts) and all(
        p.dtype == a.dtype and p.shape[1:] == a.shape[1:] and p.ndim for p in parts
    ):
        return [np.ascontiguousarray(p) for p in parts]
    return [np.ascontiguousarray(np.concatenate(parts))]


def _str_dict(d: dict[str, Any]) -> dict[str, str]:
    return {str(k): str(v) for k, v in d.items()}


def _unpack(desc: dict[str, Any], arrays: dict[str, np.ndarray]) -> list[Trial]:
    movements = [Movement.from_dict(m) for m in desc["movements"]]
    morphologies = [Morphology.from_dict(m) for m in desc["morphologies"]]
    labels, metas = ([_str_dict(d) for d in desc[k]] for k in ("labels", "metas"))
    layouts = desc["layouts"]
    offsets = dict.fromkeys(arrays, 0)
    # a stream with the same fields in every layout has all its arrays sliced at one offset,
    # so only its time array's is kept (the others are set from it at the end); one whose
    # fields differ between layouts (a BioTac log with some channels) keeps one per array
    fieldsets: dict[str, set[tuple[str, ...]]] = {}
    owner: dict[str, set[str]] = {}  # array key -> streams slicing it ("a|b" + "c" = "a" + "b|c")
    for layout in layouts:
        for name, fields in layout:
            fieldsets.setdefault(name, set()).add(tuple(fields))
            for f in ("t_ns", "device_t_ns", *fields):
                owner.setdefault(f"{name}|{f}", set()).add(name)
    shared = {n for names in owner.values() if len(names) > 1 for n in names}
    # per layout, per stream: its arrays and their keys, found once rather than once per trial
    plans = [
        [
            (
                name,
                f"{name}|t_ns",
                f"{name}|device_t_ns",
                [(f, f"{name}|{f}") for f in fields],
                len(fieldsets[name]) == 1 and name not in shared,
            )
            for name, fields in layout
        ]
        for layout in layouts
    ]
    views = [
        [
            (name, arrays[tk], arrays[dk], [(f, arrays[k]) for f, k in fks])
            for name, tk, dk, fks, _ in plan
        ]
        for plan in plans
    ]
    trials = []
    append = trials.append
    for row in desc["rows"]:
        tid, sensor, obj, mi, oi, session, li, start, source, complete, ei, lay, counts = row
        streams = {}
        for (name, tk, dk, fks, uniform), (_, t, d, fv), n in zip(
            plans[lay], views[lay], counts, strict=True
        ):
            a = offsets[tk]
            b = a + n
            if n < 0:
                raise ValueError("a negative stream length")
            if uniform:
                offsets[tk] = b
            else:
                for key in (tk, dk, *(k for _, k in fks)):
                    if offsets[key] != a:
                        raise ValueError("stream lengths do not add up")
                    offsets[key] = b
            streams[name] = Stream(t[a:b], {f: v[a:b] for f, v in fv}, d[a:b])
        append(
            Trial(
                str(tid),
                str(sensor),
                str(obj),
                movements[mi],
                morphologies[oi],
                str(session),
                labels[li],
                int(start),
                streams,
                str(source),
                bool(complete),
                metas[ei],
            )
        )
    for plan in plans:
        for _name, tk, dk, fks, uniform in plan:
            if uniform:
                for key in (dk, *(k for _, k in fks)):
                    offsets[key] = offsets[tk]
    # every slice ended inside its array: offsets only grew, so checking the ends suffices
    if any(offsets[k] != len(v) for k, v in arrays.items()):
        raise ValueError("stream lengths do not add up to the arrays")
    return trials


# ------------------------------------------------------------------------------ entry files
def _save(cp: Path, source: dict[str, Any], report: ReadReport, trials: list[Trial]) -> None:
    with _no_collection():
        desc, arrays = _pack(trials)
    specs, offset, blobs = [], 0, []
    for name, pieces in arrays:
        first = pieces[0]
        shape = (sum(len(p) for p in pieces), *first.shape[1:])
        specs.append({"name": name, "dtype": first.dtype.str, "shape": shape, "offset": offset})
        offset += sum(p.nbytes for p in pieces)
        blobs += (memoryview(p).cast("B") for p in pieces if p.nbytes)
    header = json.dumps(
        {
            "source": source,
            "report": dataclasses.asdict(report),
            "arrays": specs,
            "trials": desc,
        }
    ).encode()
    h = xxhash.xxh3_128()
    parts = [_LEN.pack(len(header)), header, *blobs]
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
    if xxhash.xxh3_128_digest(view[head:]) != bytes(buf[len(_MAGIC) : head]):
        raise ValueError("content hash mismatch")
    (n,) = _LEN.unpack_from(buf, head)
    start = head + _LEN.size
    with _no_collection():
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
    with _no_collection():
        return report, _unpack(meta["trials"], arrays)


@contextlib.contextmanager
def _no_collection() -> Iterator[None]:
    """The cyclic collector held off: parsing and unpacking make tens of thousands of small
    objects and no cycles, and in a process holding many objects already (a replay, the
    benchmark) its passes over them cost more than the work (58 of 110 ms on Scimeca's entry)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _read_file(f: Path, root: Path | None, reports: list[ReadReport] | None) -> list[Trial]:
    rep = ReadReport()
    if root is None:
        trials = list(iter_file(f, report=rep))
        if reports is not None:
            reports.append(rep)
        return trials
    cp = _entry_path(root, f)
    if cp.is_file():
        try:
            report, trials = _load(cp, _source(f))
        except (OSError, ValueError, KeyError, TypeError, IndexError, struct.error):
            pass  # stale, damaged or planted: decoded again below and replaced
        else:
            report.path = str(f)
            if reports is not None:
                reports.append(report)
            return trials
    data, source = _snapshot(f)
    trials = list(iter_file(f, report=rep, content=data))
    if reports is not None:
        reports.append(rep)
    # a file that changed while it was read is not cached (its entry would be served for
    # no version of it: the hash is of the bytes decoded, but a torn read may mix two)
    read, data = len(data), b""
    try:
        st = os.stat(f)
    except OSError:
        return trials
    if (
        rep.intact
        and trials
        and read == st.st_size == source["size"]
        and st.st_mtime_ns == source["mtime_ns"]
    ):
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
