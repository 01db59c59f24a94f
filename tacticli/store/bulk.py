"""A whole trial's frames serialised at once: protobuf messages and MCAP message records in numpy.

``trial_records`` gives the same bytes the protobuf library and the mcap Writer give message by
message (fields in number order, proto3's omitted zeros, packed repeated fields, zigzag sint32,
little-endian doubles), for the fixed layouts of ``schemas``; ``add_records`` hands them to an
open ``mcap.writer.Writer`` so its chunks, message indexes, statistics and CRCs come out exactly
as if each message had been added alone. Anything these functions do not handle (a value out of
its field's range, a float where an integer belongs, an odd shape) returns None so the caller
takes the message-by-message path, which raises the library's own error.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

_REC_HEAD = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")]
)
_MSG_HEAD = _REC_HEAD.itemsize - 9  # channel, sequence, log and publish time
_U32 = 1 << 32


def _varint_len(v: np.ndarray) -> np.ndarray:
    """Bytes of each uint64 varint."""
    n = np.ones(v.shape, np.int64)
    for k in range(1, 10):
        n += v >= np.uint64(1 << (7 * k))
    return n


def _varint_bytes(value: int) -> bytes:
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


class _Message:
    """The pieces of N messages in field order: varint columns and raw byte columns."""

    def __init__(self, n: int):
        self.n = n
        self.lengths: list[np.ndarray] = []  # (n, c) bytes per column
        self.parts: list[tuple[str, np.ndarray]] = []  # ("varint", (n, c) u64) | ("raw", (n, c) u8)

    def raw(self, b: np.ndarray, present: np.ndarray | bool = True) -> None:
        b = np.broadcast_to(b, (self.n, b.shape[-1])) if b.ndim == 1 else b
        mask = np.broadcast_to(np.asarray(present, bool).reshape(-1, 1), b.shape)
        self.lengths.append(mask.astype(np.int64))
        self.parts.append(("raw", b))

    def varint(self, v: np.ndarray, present: np.ndarray | bool = True) -> np.ndarray:
        v = v.reshape(self.n, -1).astype(np.uint64)
        length = np.where(np.broadcast_to(np.asarray(present, bool).reshape(-1, 1), v.shape),
                          _varint_len(v), 0)  # fmt: skip
        self.lengths.append(length)
        self.parts.append(("varint", v))
        return length

    def tag(self, byte: int, present: np.ndarray | bool = True) -> None:
        self.raw(np.array([byte], np.uint8), present)

    def scalar(self, tag: int, v: np.ndarray) -> None:
        """An optional proto3 scalar: omitted where it is 0."""
        v = v.astype(np.uint64)
        self.tag(tag, v != 0)
        self.varint(v, v != 0)

    def packed_varints(self, tag: int, v: np.ndarray) -> None:
        if v.shape[1] == 0:
            return
        v = v.astype(np.uint64)
        size = _varint_len(v).sum(axis=1).astype(np.uint64)
        self.tag(tag)
        self.varint(size)
        self.varint(v)

    def packed_doubles(self, tag: int, v: np.ndarray) -> None:
        if v.shape[1] == 0:
            return
        self.tag(tag)
        self.varint(np.full(self.n, 8 * v.shape[1], np.uint64))
        self.raw(np.ascontiguousarray(v, "<f8").view(np.uint8).reshape(self.n, -1))

    def string(self, tag: int, s: str) -> None:
        raw = s.encode()
        if raw:  # proto3 omits an empty string
            self.raw(np.frombuffer(bytes([tag]) + _varint_bytes(len(raw)) + raw, np.uint8))

    def build(self) -> tuple[np.ndarray, np.ndarray]:
        """((n, longest) messages, zero-padded; (n,) message lengths).

        Every column's bytes go into an (n, columns, longest varint) array; its entries that
        exist, taken in row-major order, are the messages one after another, so no byte
        position is ever computed.
        """
        n = self.n
        if not self.parts:
            return np.zeros((n, 0), np.uint8), np.zeros(n, np.int64)
        lengths = np.concatenate(self.lengths, axis=1)
        raw = np.concatenate([np.full(v.shape[1], kind == "raw") for kind, v in self.parts])
        k = np.arange(max(int(lengths[:, ~raw].max(initial=1)), 1))
        byte = np.zeros((n, len(raw), len(k)), np.uint8)
        byte[:, raw, 0] = (
            np.concatenate([v for kind, v in self.parts if kind == "raw"], axis=1)
            if raw.any()
            else 0
        )
        if not raw.all():
            v = np.concatenate([v for kind, v in self.parts if kind == "varint"], axis=1)
            if v.max(initial=0) < _U32:  # most fields are uint32: half the memory traffic
                v = v.astype(np.uint32)
            b = ((v[:, :, None] >> (7 * k).astype(v.dtype)) & v.dtype.type(0x7F)).astype(np.uint8)
            b |= (k < lengths[:, ~raw, None] - 1).view(np.uint8) << np.uint8(7)
            byte[:, ~raw, :] = b
        flat = byte[k < lengths[:, :, None]]
        size = lengths.sum(axis=1)
        out = np.zeros((n, int(size.max(initial=0))), np.uint8)
        out[np.arange(out.shape[1]) < size[:, None]] = flat
        return out, size


def _ints(v: Any, ndim: int, lo: int, hi: int) -> np.ndarray | None:
    a = np.asarray(v)
    if a.dtype.kind not in "iub" or a.ndim != ndim:
        return None
    a = a.astype(np.int64)
    if a.size and (a.min() < lo or a.max() >= hi):
        return None
    return a


def _doubles(v: Any, n: int) -> np.ndarray | None:
    a = np.asarray(v)
    if a.dtype.kind not in "iubf" or a.ndim not in (1, 2) or len(a) != n:
        return None
    return a.astype(np.float64).reshape(n, -1)


def frames(
    schema: str, trial_id: str, index: int, dev_ns: np.ndarray, fields: Mapping[str, Any]
) -> tuple[np.ndarray, np.ndarray] | None:
    """(serialised frames concatenated, their lengths) of one stream, or None (slow path)."""
    n = len(dev_ns)
    m = _Message(n)
    dev_us = dev_ns // 1000
    if n and dev_us.min() < 0:
        return None
    m.string(0x0A, trial_id)
    m.scalar(0x10, dev_us)
    if schema in ("tacticli.BioTacFrame", "tacticli.CySkinFrame"):
        m.scalar(0x18, np.full(n, index, np.int64))  # finger / module
    if schema == "tacticli.BioTacFrame":
        got = [
            _ints(fields.get(k), nd, 0, _U32)
            for k, nd in (("electrodes", 2), ("pdc", 1), ("tac", 1), ("tdc", 1), ("pac", 2))
        ]
        if any(g is None or len(g) != n for g in got):
            return None
        e, pdc, tac, tdc, pac = got
        m.packed_varints(0x22, e)
        for tag, v in ((0x28, pdc), (0x30, tac), (0x38, tdc)):
            m.scalar(tag, v)
        m.packed_varints(0x42, pac)
    elif schema == "tacticli.CySkinFrame":
        t = _ints(fields.get("taxels"), 2, -(1 << 31), 1 << 31)
        if t is None or len(t) != n:
            return None
        m.packed_varints(0x22, ((t << 1) ^ (t >> 31)) & (_U32 - 1))  # zigzag
    else:
        disp = [(k, v) for k, v in fields.items() if k.startswith("disp_")]
        values = _doubles(disp[0][1], n) if disp else None
        effort = fields.get("effort")
        eff = None if effort is None else _doubles(effort, n)
        if values is None or (effort is not None and eff is None):
            return None
        m.packed_doubles(0x1A, values)
        m.string(0x22, disp[0][0][len("disp_") :])
        if eff is not None:
            m.packed_doubles(0x2A, eff)
    return m.build()


def records(
    payloads: np.ndarray,
    sizes: np.ndarray,
    channel: np.ndarray,
    seq: np.ndarray,
    log_time: np.ndarray,
    publish_time: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """MCAP message records of the (m, longest) zero-padded ``payloads`` of ``sizes`` bytes:
    (the records concatenated, each record's size)."""
    m = len(sizes)
    head = np.zeros(m, _REC_HEAD)
    head["op"] = 0x05
    head["len"] = sizes + _MSG_HEAD
    head["ch"], head["seq"] = channel, seq
    head["log"], head["pub"] = log_time, publish_time
    width = _REC_HEAD.itemsize
    mat = np.empty((m, width + payloads.shape[1]), np.uint8)
    mat[:, :width] = head.view(np.uint8).reshape(m, width)
    mat[:, width:] = payloads
    rec = sizes + width
    return mat[np.arange(mat.shape[1]) < rec[:, None]], rec


class FastIndex:
    """A chunk's message index of one channel that serialises its entries in one call (the
    mcap library's own writes two struct.pack calls per message); same bytes."""

    def __init__(self, channel_id: int):
        self.channel_id = channel_id
        self.records: list[tuple[int, int]] = []

    def write(self, stream: Any) -> None:
        from mcap.opcode import Opcode

        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        stream.write(np.array(self.records, "<u8").reshape(-1).tobytes())
        stream.finish_record()


def add_records(
    writer: Any, data: np.ndarray, sizes: np.ndarray, channel: np.ndarray, log_time: np.ndarray
) -> bool:
    """Append message records to an open mcap Writer's chunks as ``add_message`` would, one
    message at a time (same chunk boundaries, indexes and statistics); False if this version
    of the mcap library keeps its chunks differently (then nothing was added)."""
    try:
        cb = writer._Writer__chunk_builder
        stats = writer._Writer__statistics
        finalize = writer._Writer__maybe_finalize_chunk
        limit = writer._Writer__chunk_size
        cb.record_writer, cb.message_indices, stats.channel_message_counts  # noqa: B018
    except (AttributeError, ImportError):
        return False
    if cb is None or not len(sizes):
        return cb is not None
    log = log_time.astype(np.int64)
    stats.message_start_time = (
        int(log.min())
        if stats.message_count == 0
        else min(stats.message_start_time, int(log.min()))
    )
    stats.message_end_time = max(stats.message_end_time, int(log.max()))
    ids, first, counts = np.unique(channel, return_index=True, return_counts=True)
    for j in np.argsort(first).tolist():  # keys in order of first message, as add_message
        stats.channel_message_counts[int(ids[j])] += int(counts[j])
    stats.message_count += len(sizes)
    ends = np.cumsum(sizes)
    starts = ends - sizes
    pos, m = 0, len(sizes)
    while pos < m:
        c0 = cb.count
        fill = c0 + ends[pos:] - starts[pos]
        j = pos + int(np.searchsorted(fill, limit, side="right"))
        full = j < m
        stop = j + 1 if full else m
        seg = slice(pos, stop)
        offs = c0 + starts[seg] - starts[pos]
        lseg, cseg = log[seg], channel[seg]
        ids, first = np.unique(cseg, return_index=True)
        for cid in ids[np.argsort(first)].tolist():  # in order of first message, as add_message
            mi = cb.message_indices.get(cid)
            if not mi:
                mi = cb.message_indices[cid] = FastIndex(cid)
            mine = cseg == cid
            mi.records.extend(zip(lseg[mine].tolist(), offs[mine].tolist(), strict=True))
        lo, hi = int(lseg.min()), int(lseg.max())
        cb.message_start_time = lo if cb.num_messages == 0 else min(cb.message_start_time, lo)
        cb.message_end_time = max(cb.message_end_time, hi)
        cb.num_messages += stop - pos
        cb.record_writer.write(memoryview(data[starts[pos] : ends[stop - 1]]))
        if full:
            finalize()
        pos = stop
    return True


def trial_payloads(
    schemas_of: Sequence[str],
    trial_id: str,
    indexes: Sequence[int],
    devs: Sequence[np.ndarray],
    fields: Sequence[Mapping[str, Any]],
) -> tuple[np.ndarray, np.ndarray] | None:
    """Every stream's frames serialised, stream after stream: ((N, longest) zero-padded
    messages, (N,) lengths); None for input the fast path does not take."""
    mats, sizes = [], []
    for schema, idx, dev, f in zip(schemas_of, indexes, devs, fields, strict=True):
        got = frames(schema, trial_id, idx, dev, f)
        if got is None:
            return None
        mats.append(got[0])
        sizes.append(got[1])
    width = max((m.shape[1] for m in mats), default=0)
    out = np.zeros((sum(len(m) for m in mats), width), np.uint8)
    row = 0
    for m in mats:
        out[row : row + len(m), : m.shape[1]] = m
        row += len(m)
    return out, (np.concatenate(sizes) if sizes else np.zeros(0, np.int64))
