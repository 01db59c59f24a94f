"""Runs of short trials serialised together: one numpy pass for the frames of many trials.

``store.bulk`` serialises one trial's frames at once; below about 48 frames its fixed numpy
cost per call outweighs what it saves, and such trials (Scimeca's have 4 frames) were written
message by message. Here the frames of a run of trials with the same streams are one
``bulk`` message per stream (the trial id becomes a per-row field), and each trial's start
and end records are put around its frames. The records are the ones ``SessionWriter`` writes
trial by trial: the same order (trial, then time, stream, row), sequence numbers and JSON, so
``bulk.add_records`` hands the writer the same chunks, indexes and statistics byte for byte.
Anything ``bulk.frames`` does not take returns None, and the caller writes those trials one
by one, which raises what it raised before.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from typing import Any

import numpy as np

from tacticli.records import Trial
from tacticli.store import bulk

# ``records.dumps``: json.dumps builds an encoder per call, this one is built once
_encode = json.JSONEncoder(sort_keys=True, separators=(",", ":")).encode
_RECORD = struct.Struct("<BQHIQQ")  # a message record's header (see bulk._REC_HEAD)


def signature(trial: Trial) -> tuple[Any, ...] | None:
    """What trials must share to be serialised together: streams, fields and their trailing
    shapes, in order (None when a field is not an array, as the fast path needs)."""
    out = []
    for name, s in trial.streams.items():
        fields = []
        for k, v in s.fields.items():
            if not isinstance(v, np.ndarray) or v.ndim == 0:
                return None
            fields.append((k, v.shape[1:], v.ndim))
        out.append((name, tuple(fields)))
    return tuple(out)


def _ids(trial_ids: Sequence[str], counts: np.ndarray) -> bulk._Block:
    """Field 1 (the trial id, length-delimited; omitted when empty) of each row, for trials
    of ``counts`` rows each."""
    raws = [t.encode() for t in trial_ids]
    fields = [b"\x0a" + bulk._varint_bytes(len(r)) + r if r else b"" for r in raws]
    width = max((len(f) for f in fields), default=0)
    lens = np.fromiter((len(f) for f in fields), np.int64, len(fields))
    mat = np.zeros((len(fields), width), np.uint8)
    flat = np.frombuffer(b"".join(fields), np.uint8)
    mask = np.arange(width) < lens[:, None]
    mat[mask] = flat
    rows = np.repeat(np.arange(len(fields)), counts)
    return mat[rows], mask[rows], lens[rows]


def serialise(
    trials: Sequence[Trial],
    schemas_of: Sequence[str],
    indexes: Sequence[int],
    cids: Sequence[int],
    trial_cid: int,
    seq0: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Every record of ``trials`` (sharing one ``signature``; stream j is of ``schemas_of[j]``,
    index ``indexes[j]``, channel ``cids[j]``), their sequence numbers following ``seq0``:
    (the records concatenated as uint8, each record's size, channel and log time); None for
    input the fast path does not take."""
    k = len(trials)
    names = list(trials[0].streams)
    msgs, t_rows, trial_rows, which_rows, row_rows, dev_rows = [], [], [], [], [], []
    trial_ids = [t.trial_id for t in trials]
    for j, name in enumerate(names):
        streams = [t.streams[name] for t in trials]
        counts = np.fromiter((len(s) for s in streams), np.int64, k)
        t = np.concatenate([np.asarray(s.t_ns, np.int64) for s in streams])
        devs = [np.asarray(s.device_t_ns if s.device_t_ns is not None else s.t_ns) for s in streams]
        if any(d.dtype.kind not in "iu" or d.ndim != 1 for d in devs):
            return None
        dev = np.concatenate(devs)
        if len(t) != counts.sum() or len(dev) != len(t):
            return None
        if len(t) and (t.min() < 0 or dev.min() < 0):
            return None
        dev = dev.astype(np.int64)
        fields = {f: np.concatenate([s.fields[f] for s in streams]) for f in streams[0].fields}
        if any(len(v) != len(t) for v in fields.values()):
            return None  # a field of another length than its stream: the slow path's error
        m = bulk.frames(schemas_of[j], "", indexes[j], dev, fields, _ids(trial_ids, counts))
        if m is None:
            return None
        msgs.append(m)
        starts = np.cumsum(counts) - counts
        mine = np.repeat(np.arange(k), counts)
        t_rows.append(t)
        dev_rows.append(dev)
        trial_rows.append(mine)
        which_rows.append(np.full(len(t), j))
        row_rows.append(np.arange(len(t)) - starts[mine])
    if msgs:
        payloads = bulk.stack(msgs)
        t_all, dev_all = np.concatenate(t_rows), np.concatenate(dev_rows)
        trial, which, row = (np.concatenate(a) for a in (trial_rows, which_rows, row_rows))
    else:
        payloads = bulk.Payloads(np.zeros((0, bulk.HEAD), np.uint8), np.zeros((0, 0), bool),
                                 np.zeros(0, np.int64))  # fmt: skip
        t_all = dev_all = trial = which = row = np.zeros(0, np.int64)
    starts_ns = [int(t.start_ns) for t in trials]
    if min(starts_ns) < 0 or max(starts_ns) >= 1 << 63 or (len(t_all) and t_all.max() >= 1 << 63):
        return None
    order = np.lexsort((row, which, t_all, trial))  # write_trial's order, trial by trial
    trial, which, log, pub = trial[order], which[order], t_all[order], dev_all[order]
    n = len(order)
    per = np.bincount(trial, minlength=k)  # frames per trial
    first = np.cumsum(per) - per  # each trial's first frame in ``order``
    # record r of the run has sequence number seq0 + 1 + r: a trial's frames follow its own
    # start record and both records of every trial before it
    pos = np.arange(n) + 2 * trial + 1
    channel = np.asarray(cids, np.int64)[which] if n else np.zeros(0, np.int64)
    if n:
        frame_data, frame_sizes = bulk.records(
            payloads, order, channel, (seq0 + 1 + pos) & 0xFFFFFFFF, log, pub
        )
    else:
        frame_data, frame_sizes = np.zeros(0, np.uint8), np.zeros(0, np.int64)
    bounds = np.concatenate([[0], np.cumsum(frame_sizes)]).tolist()
    view = memoryview(frame_data)
    total = n + 2 * k
    sizes = np.empty(total, np.int64)
    channels = np.empty(total, np.int64)
    logs = np.empty(total, np.int64)
    sizes[pos], channels[pos], logs[pos] = frame_sizes, channel, log
    pieces: list[Any] = []
    event_sizes, event_logs = [], []
    last = np.asarray(log)[np.maximum(first + per - 1, 0)].tolist() if n else [0] * k
    for i, (tr, a, m) in enumerate(zip(trials, first.tolist(), per.tolist(), strict=True)):
        start_ns = starts_ns[i]
        end_ns = max(start_ns, last[i]) if m else start_ns
        s0 = seq0 + 1 + a + 2 * i
        head = _encode({"event": "start", **tr.header()}).encode()
        foot = _encode(
            {
                "event": "end",
                "trial_id": tr.trial_id,
                "end_ns": end_ns,
                "frames": {name: len(s) for name, s in tr.streams.items()},
            }
        ).encode()
        pieces += [
            _RECORD.pack(0x05, len(head) + bulk._MSG_HEAD, trial_cid, s0 & 0xFFFFFFFF,
                         start_ns, start_ns),
            head,
            view[bounds[a] : bounds[a + m]],
            _RECORD.pack(0x05, len(foot) + bulk._MSG_HEAD, trial_cid, (s0 + m + 1) & 0xFFFFFFFF,
                         end_ns, end_ns),
            foot,
        ]  # fmt: skip
        event_sizes += [len(head) + bulk.HEAD, len(foot) + bulk.HEAD]
        event_logs += [start_ns, end_ns]
    at = np.concatenate([first + 2 * np.arange(k), first + per + 2 * np.arange(k) + 1])
    at = at.reshape(2, k).T.reshape(-1)  # start, end of trial 0, then of trial 1, ...
    sizes[at], channels[at], logs[at] = event_sizes, trial_cid, event_logs
    data = np.frombuffer(b"".join(pieces), np.uint8)
    return data, sizes, channels, logs
