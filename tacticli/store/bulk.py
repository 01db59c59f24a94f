"""A whole trial's frames serialised at once: protobuf messages and MCAP message records in numpy.

``trial_payloads`` and ``records`` give the same bytes the protobuf library and the mcap Writer
give message by message (fields in number order, proto3's omitted zeros, packed repeated fields,
zigzag sint32, little-endian doubles), for the fixed layouts of ``schemas``; ``add_records``
hands them to an open ``mcap.writer.Writer`` so its chunks, message indexes, statistics and CRCs
come out exactly as if each message had been added alone. Anything these functions do not
handle (a value out of its field's range, a float where an integer belongs, an odd shape)
returns None so the caller takes the message-by-message path, which raises the library's own
error.

How: every field of N messages is a block of columns, (N, width) bytes with an (N, width) mask
of the bytes that exist (a varint of up to ``width`` bytes, an omitted zero). The blocks side
by side, after the 31-byte record header, are a matrix whose existing bytes, taken row by row,
are the records one after another: one boolean gather builds them all, and no byte position is
ever computed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

_REC_HEAD = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")]
)
HEAD = _REC_HEAD.itemsize  # opcode, length, channel, sequence, log and publish time
_MSG_HEAD = HEAD - 9  # what the record's length counts of the header
_U32 = 1 << 32

# a block: (bytes, mask, size): bytes (n, w) u8 or (w,) the same for every row; mask (n, w) bool
# or None when every byte exists; size (n,) or int, the bytes that exist in each row
_Block = tuple[np.ndarray, np.ndarray | None, np.ndarray | int]


def _varint_bytes(value: int) -> bytes:
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _row_sums(mask: np.ndarray) -> np.ndarray:
    """Per-row count of True in an (n, w) mask: a float32 matrix-vector product, exact below
    2**24 and several times faster than a bool sum along short rows."""
    if mask.shape[1] == 1:
        return mask[:, 0].astype(np.int64)
    return (mask.astype(np.float32) @ np.ones(mask.shape[1], np.float32)).astype(np.int64)


def _varints(v: np.ndarray, present: np.ndarray | None = None, top: int | None = None) -> _Block:
    """(n, c) non-negative integers as c varints per row; rows where ``present`` is False
    (n,) have none. Each value gets as many byte columns as the largest (``top``) needs."""
    n, c = v.shape
    if top is None:
        top = int(v.max()) if v.size else 0
    width = max(1, (top.bit_length() + 6) // 7)
    v = v.astype(np.uint32 if top < _U32 else np.uint64, copy=False)
    if width == 1:
        out = v.astype(np.uint8, copy=False)
        if present is None:
            return out, None, c
        mask = np.broadcast_to(present[:, None], (n, c))
        return out, mask, present * c
    out = np.empty((n, c, width), np.uint8)
    mask = np.empty((n, c, width), bool)
    mask[:, :, 0] = True if present is None else present[:, None]
    rest = v
    seven = rest.dtype.type(7)
    for j in range(width - 1):
        cont = rest >= 0x80
        # a byte that continues is the low 7 bits | 0x80, whatever bit 7 of ``rest`` was
        out[:, :, j] = rest.astype(np.uint8) | (cont.view(np.uint8) << np.uint8(7))
        mask[:, :, j + 1] = cont
        rest = rest >> seven
    out[:, :, width - 1] = rest.astype(np.uint8)
    mask = mask.reshape(n, c * width)
    return out.reshape(n, c * width), mask, _row_sums(mask)


def _const(raw: bytes, present: np.ndarray | None = None) -> _Block:
    b = np.frombuffer(raw, np.uint8)
    if present is None:
        return b, None, len(raw)
    return b, np.broadcast_to(present[:, None], (len(present), len(raw))), present * len(raw)


class _Message:
    """The blocks of N messages in field order."""

    def __init__(self, n: int):
        self.n = n
        self.blocks: list[_Block] = []

    def scalar(self, tag: int, v: np.ndarray) -> None:
        """An optional proto3 scalar: omitted where it is 0."""
        present = v != 0
        if present.all():
            self.blocks += [_const(bytes([tag])), _varints(v.reshape(-1, 1))]
        elif present.any():
            self.blocks += [_const(bytes([tag]), present), _varints(v.reshape(-1, 1), present)]

    def packed_varints(self, tag: int, v: np.ndarray) -> None:
        if v.shape[1] == 0:
            return
        values = _varints(v)
        size = np.broadcast_to(values[2], (self.n,)).astype(np.int64)
        self.blocks += [_const(bytes([tag])), _varints(size.reshape(-1, 1)), values]

    def packed_doubles(self, tag: int, v: np.ndarray) -> None:
        if v.shape[1] == 0:
            return
        raw = np.ascontiguousarray(v, "<f8").view(np.uint8).reshape(self.n, -1)
        head = _const(bytes([tag]) + _varint_bytes(raw.shape[1]))
        self.blocks += [head, (raw, None, raw.shape[1])]

    def string(self, tag: int, s: str) -> None:
        raw = s.encode()
        if raw:  # proto3 omits an empty string
            self.blocks.append(_const(bytes([tag]) + _varint_bytes(len(raw)) + raw))

    @property
    def width(self) -> int:
        return sum(b[0].shape[-1] for b in self.blocks)

    def fill(self, out: np.ndarray, mask: np.ndarray, sizes: np.ndarray) -> None:
        """Write the blocks into ``out``/``mask`` (n, >= width) from column 0, the payload
        sizes into ``sizes`` (n,); the columns past the width are masked off."""
        col = 0
        sizes[:] = 0
        for b, m, s in self.blocks:
            w = b.shape[-1]
            out[:, col : col + w] = b
            mask[:, col : col + w] = True if m is None else m
            sizes += s
            col += w
        mask[:, col:] = False


def _ints(v: Any, ndim: int, lo: int, hi: int) -> np.ndarray | None:
    a = np.asarray(v)
    if a.dtype.kind not in "iub" or a.ndim != ndim:
        return None
    if a.size and (int(a.min()) < lo or int(a.max()) >= hi):
        return None
    return a if a.dtype.kind == "u" else a.astype(np.int64)


def _doubles(v: Any, n: int) -> np.ndarray | None:
    a = np.asarray(v)
    if a.dtype.kind not in "iubf" or a.ndim not in (1, 2) or len(a) != n:
        return None
    return a.astype(np.float64).reshape(n, -1)


def frames(
    schema: str,
    trial_id: str,
    index: int,
    dev_ns: np.ndarray,
    fields: Mapping[str, Any],
    ids: _Block | None = None,
) -> _Message | None:
    """The blocks of one stream's frames, or None (slow path). ``ids``: each row's trial id
    field (``store.batch``, frames of many trials), in place of ``trial_id``'s."""
    n = len(dev_ns)
    m = _Message(n)
    dev_us = dev_ns // 1000
    if n and dev_us.min() < 0:
        return None
    if ids is None:
        m.string(0x0A, trial_id)
    else:
        m.blocks.append(ids)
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
        t = t.astype(np.int64)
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
    return m


@dataclass
class Payloads:
    """Serialised frames of a trial's streams, stacked stream after stream: ``data`` (N, HEAD +
    width) bytes whose first HEAD columns are left for the record header, ``mask`` the bytes
    that exist, ``sizes`` (N,) each message's length."""

    data: np.ndarray
    mask: np.ndarray
    sizes: np.ndarray


def trial_payloads(
    schemas_of: Sequence[str],
    trial_id: str,
    indexes: Sequence[int],
    devs: Sequence[np.ndarray],
    fields: Sequence[Mapping[str, Any]],
) -> Payloads | None:
    """Every stream's frames serialised, stream after stream; None for input the fast path
    does not take."""
    msgs = []
    for schema, idx, dev, f in zip(schemas_of, indexes, devs, fields, strict=True):
        m = frames(schema, trial_id, idx, dev, f)
        if m is None:
            return None
        msgs.append(m)
    return stack(msgs)


def stack(msgs: Sequence[_Message]) -> Payloads:
    """Messages' blocks as one ``Payloads``, message after message."""
    total = sum(m.n for m in msgs)
    width = HEAD + max((m.width for m in msgs), default=0)
    data = np.empty((total, width), np.uint8)
    mask = np.empty((total, width), bool)
    mask[:, :HEAD] = True
    sizes = np.empty(total, np.int64)
    row = 0
    for m in msgs:
        rows = slice(row, row + m.n)
        m.fill(data[rows, HEAD:], mask[rows, HEAD:], sizes[rows])
        row += m.n
    return Payloads(data, mask, sizes)


def records(
    p: Payloads,
    order: np.ndarray,
    channel: np.ndarray,
    seq: np.ndarray,
    log_time: np.ndarray,
    publish_time: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """MCAP message records of the payloads taken in ``order`` (the other arrays are in that
    order already): (the records concatenated, each record's size)."""
    m = len(order)
    in_order = m == 0 or bool((order == np.arange(m)).all())
    data = p.data if in_order else p.data[order]
    mask = p.mask if in_order else p.mask[order]
    sizes = p.sizes if in_order else p.sizes[order]
    head = np.empty(m, _REC_HEAD)
    head["op"] = 0x05
    head["len"] = sizes + _MSG_HEAD
    head["ch"], head["seq"] = channel, seq
    head["log"], head["pub"] = log_time, publish_time
    data[:, :HEAD] = head.view(np.uint8).reshape(m, HEAD)
    return data[mask], sizes + HEAD


class _Entries(list):
    """A message index's (log_time, offset) entries: tuples appended one by one by the mcap
    library, or whole arrays by ``add_records``; kept in the order they came."""

    def __init__(self) -> None:
        super().__init__()
        self.parts: list[np.ndarray] = []

    def add(self, log: np.ndarray, offset: np.ndarray) -> None:
        self._settle()
        self.parts.append(np.stack([log.astype(np.uint64), offset.astype(np.uint64)], axis=1))

    def _settle(self) -> None:
        if super().__len__():
            self.parts.append(np.array(list(self), np.uint64).reshape(-1, 2))
            super().clear()

    def array(self) -> np.ndarray:
        self._settle()
        return np.concatenate(self.parts) if self.parts else np.zeros((0, 2), np.uint64)

    def __len__(self) -> int:
        return super().__len__() + sum(len(p) for p in self.parts)

    def __bool__(self) -> bool:
        return len(self) > 0


class FastIndex:
    """A chunk's message index of one channel that serialises its entries in one call (the
    mcap library's own writes two struct.pack calls per message); same bytes."""

    def __init__(self, channel_id: int):
        self.channel_id = channel_id
        self.records = _Entries()

    def write(self, stream: Any) -> None:
        from mcap.opcode import Opcode

        entries = self.records.array()
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(entries) * 16)
        stream.write(entries.astype("<u8").tobytes())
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
            elif not isinstance(mi, FastIndex):
                # entries the library added one by one stay first
                fast = FastIndex(cid)
                fast.records.extend(mi.records)
                mi = cb.message_indices[cid] = fast
            mine = cseg == cid
            mi.records.add(lseg[mine], offs[mine])
        lo, hi = int(lseg.min()), int(lseg.max())
        cb.message_start_time = lo if cb.num_messages == 0 else min(cb.message_start_time, lo)
        cb.message_end_time = max(cb.message_end_time, hi)
        cb.num_messages += stop - pos
        cb.record_writer.write(memoryview(data[starts[pos] : ends[stop - 1]]))
        if full:
            finalize()
        pos = stop
    return True


def reuse_compressor(writer: Any) -> bool:
    """Make an mcap 1.6 Writer compress every chunk with one ``ZstdCompressor`` instead of a
    new one per chunk (``zstandard.compress``): the same bytes, a quarter less time, since a
    compressor's tables are set up once. The chunk is finished exactly as the library's
    ``__finalize_chunk`` does; False (nothing changed) for any other version or compression."""
    import zlib

    import zstandard
    from mcap.records import Chunk, ChunkIndex
    from mcap.writer import CompressionType, IndexType
    from mcap.writer import __version__ as version

    try:
        if not version.startswith("1.6.") or writer._Writer__compression != CompressionType.ZSTD:
            return False
        flush = writer._Writer__flush
        writer._Writer__chunk_builder, writer._Writer__chunk_indices  # noqa: B018
    except AttributeError:
        return False
    cctx = zstandard.ZstdCompressor()

    def finalize_chunk() -> None:
        cb = writer._Writer__chunk_builder
        if not cb or cb.num_messages == 0:
            return
        stats, rb, stream = (
            writer._Writer__statistics,
            writer._Writer__record_builder,
            writer._Writer__stream,
        )
        stats.chunk_count += 1
        chunk_data = cb.end()
        compressed = cctx.compress(chunk_data)
        chunk = Chunk(
            compression="zstd",
            data=compressed,
            message_start_time=cb.message_start_time,
            message_end_time=cb.message_end_time,
            uncompressed_crc=zlib.crc32(chunk_data) if writer._Writer__enable_crcs else 0,
            uncompressed_size=len(chunk_data),
        )
        flush()
        start = stream.tell()
        chunk.write(rb)
        index = ChunkIndex(
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time,
            chunk_start_offset=start,
            chunk_length=rb.count,
            message_index_offsets={},
            message_index_length=0,
            compression=chunk.compression,
            compressed_size=len(compressed),
            uncompressed_size=chunk.uncompressed_size,
        )
        flush()
        index_start = stream.tell()
        if writer._Writer__index_types & IndexType.MESSAGE:
            for cid, mi in cb.message_indices.items():
                index.message_index_offsets[cid] = index_start + rb.count
                mi.write(rb)
        index.message_index_length = rb.count
        flush()
        writer._Writer__chunk_indices.append(index)
        cb.reset()

    writer._Writer__finalize_chunk = finalize_chunk
    return True
