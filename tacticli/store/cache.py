"""Decode once: session arrays cached as ``.npy`` files keyed by a file fingerprint (DESIGN §9).

The fingerprint is size, mtime and a BLAKE2 hash of the first and last 64 KiB: an MCAP file changes
at its end (footer, summary) whenever it is rewritten or appended, so this catches every edit a
tool makes without hashing gigabytes on every read. Cached reads rebuild trials as views into a
handful of concatenated arrays.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.paths import cache_dir
from tacticli.records import Stream, Trial
from tacticli.store.reader import ReadReport, dataset_files, iter_file

_EDGE = 1 << 16
_FORMAT = 1


def fingerprint(path: str | os.PathLike[str]) -> str:
    st = os.stat(path)
    h = hashlib.blake2b(digest_size=16)
    h.update(f"{_FORMAT}:{st.st_size}:{st.st_mtime_ns}".encode())
    with open(path, "rb") as f:
        h.update(f.read(_EDGE))
        if st.st_size > 2 * _EDGE:
            f.seek(-_EDGE, os.SEEK_END)
            h.update(f.read(_EDGE))
    return h.hexdigest()


def _cache_path(path: str | os.PathLike[str], root: Path | None) -> Path:
    return (root or cache_dir()) / fingerprint(path)


def _pack(trials: list[Trial]) -> dict[str, np.ndarray]:
    headers: list[dict[str, Any]] = []
    columns: dict[str, list[np.ndarray]] = {}
    for t in trials:
        h = {**t.header(), "complete": t.complete, "streams": {}}
        for name, s in t.streams.items():
            h["streams"][name] = {"n": len(s), "fields": list(s.fields)}
            columns.setdefault(f"{name}|t_ns", []).append(np.asarray(s.t_ns))
            dev = s.device_t_ns if s.device_t_ns is not None else s.t_ns
            columns.setdefault(f"{name}|device_t_ns", []).append(np.asarray(dev))
            for f, v in s.fields.items():
                columns.setdefault(f"{name}|{f}", []).append(np.asarray(v))
        headers.append(h)
    out = {k: np.concatenate(v) for k, v in columns.items()}
    out["__headers__"] = np.frombuffer(json.dumps(headers).encode(), np.uint8)
    return out


def _save(cp: Path, arrays: dict[str, np.ndarray]) -> None:
    tmp = cp.with_name(f"{cp.name}.{os.getpid()}.tmp")
    tmp.mkdir(parents=True, exist_ok=True)
    names = {}
    for i, (k, v) in enumerate(arrays.items()):
        np.save(tmp / f"{i}.npy", v, allow_pickle=False)
        names[k] = f"{i}.npy"
    (tmp / "index.json").write_text(json.dumps(names))
    try:
        os.replace(tmp, cp)  # atomic: a reader sees a whole entry or none
    except OSError:  # another process cached it first
        for f in tmp.iterdir():
            f.unlink()
        tmp.rmdir()


def _load(cp: Path) -> dict[str, np.ndarray]:
    names = json.loads((cp / "index.json").read_text())
    return {k: np.load(cp / v, allow_pickle=False) for k, v in names.items()}


def _unpack(arrays: dict[str, np.ndarray]) -> list[Trial]:
    headers = json.loads(arrays["__headers__"].tobytes())
    offsets: dict[str, int] = {}
    trials = []
    for h in headers:
        streams = {}
        for name, meta in h.pop("streams").items():
            a = offsets.get(name, 0)
            b = a + meta["n"]
            offsets[name] = b
            streams[name] = Stream(
                t_ns=arrays[f"{name}|t_ns"][a:b],
                device_t_ns=arrays[f"{name}|device_t_ns"][a:b],
                fields={f: arrays[f"{name}|{f}"][a:b] for f in meta["fields"]},
            )
        trials.append(Trial.from_header(h, streams))
    return trials


def read_cached(
    path: str | os.PathLike[str],
    *,
    cache_root: Path | None = None,
    reports: list[ReadReport] | None = None,
) -> list[Trial]:
    """All trials of a file or folder, decoded once and served from the cache after that.

    Only files that read intact are cached, so a damaged file is re-examined on every read.
    """
    out: list[Trial] = []
    for f in dataset_files(path):
        cp = _cache_path(f, cache_root)
        if cp.is_dir():
            try:
                out.extend(_unpack(_load(cp)))
                continue
            except (OSError, ValueError, KeyError):
                shutil.rmtree(cp, ignore_errors=True)  # a broken entry is rebuilt, never trusted
        rep = ReadReport()
        trials = list(iter_file(f, report=rep))
        if reports is not None:
            reports.append(rep)
        if rep.intact and trials:
            _save(cp, _pack(trials))
        out.extend(trials)
    return out


def select(
    trials: list[Trial],
    *,
    objects: Collection[str] | None = None,
    movements: Collection[str] | None = None,
    morphologies: Collection[str] | None = None,
    sessions: Collection[str] | None = None,
) -> list[Trial]:
    """Filter cached trials by label, like ``iter_trials``' filters."""
    return [
        t
        for t in trials
        if (objects is None or t.object in objects)
        and (movements is None or t.movement.id in movements)
        and (morphologies is None or t.morphology.id in morphologies)
        and (sessions is None or t.session in sessions)
    ]
