"""Reading sessions back, chunk by chunk, tolerant of unfinished and damaged files (DESIGN §4).

The reader walks the file's records itself instead of trusting the summary, so that a file cut at
any byte or with a corrupted chunk still yields every intact trial. A trial is intact when its
start and end records and every frame its end record counts were read. What could not be read is
described by a ``ReadReport``. Memory is bounded by the open trial, not the file.
"""

from __future__ import annotations

import bisect
import contextlib
import functools
import json
import mmap
import os
import struct
import threading
import zlib
from collections.abc import Callable, Collection, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import Channel, Metadata, Schema

from tacticli.errors import FormatError, InputError, StoreError
from tacticli.records import Stream, Trial
from tacticli.store import fastdecode, schemas
from tacticli.store.writer import CHANNEL_METADATA, SESSION_METADATA, TRIAL_TOPIC

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_METADATA, OP_DATA_END = 0x07, 0x0C, 0x0F
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_MAX_CHUNK = 1 << 31  # bytes; tacticli writes 256 KiB chunks
_CHUNK_HEAD = struct.Struct("<QQQI")
# a message record's header: opcode, length, then the message's channel, sequence and times
_REC_DTYPE = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")]
)


@dataclass
class ReadReport:
    """What a read found: intact and lost trials, damaged byte ranges, whether the file finished."""

    path: str = ""
    finished: bool = False
    chunks_ok: int = 0
    chunks_damaged: int = 0  # chunks whose content could not be read
    spans_damaged: int = 0  # every damaged region: chunks, records, lengths, unreadable bytes
    bytes_total: int = 0
    bytes_unreadable: int = 0
    trials_ok: int = 0
    trials_incomplete: list[str] = field(default_factory=list)
    trials_partial: int = 0  # intact in this file, but flagged as cut short when recorded
    trials_discarded: int = 0  # ended as discarded by the operator (a redo); skipped
    frames_ok: int = 0
    frames_orphaned: int = 0
    problems: list[str] = field(default_factory=list)
    sessions: list[dict[str, str]] = field(default_factory=list)
    # JSON messages on other topics than the trial channel (e.g. /tacticli/decision), in order:
    # (topic, log_time, document)
    records: list[tuple[str, int, Any]] = field(default_factory=list, repr=False)
    record_schemas: dict[str, tuple[str, str]] = field(default_factory=dict, repr=False)

    @property
    def intact(self) -> bool:
        return (
            self.finished
            and not self.chunks_damaged
            and not self.spans_damaged
            and not self.trials_incomplete
            and not self.bytes_unreadable
            and not self.frames_orphaned
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "intact": self.intact,
            "finished": self.finished,
            "chunks_ok": self.chunks_ok,
            "chunks_damaged": self.chunks_damaged,
            "spans_damaged": self.spans_damaged,
            "bytes_total": self.bytes_total,
            "bytes_unreadable": self.bytes_unreadable,
            "trials_ok": self.trials_ok,
            "trials_incomplete": list(self.trials_incomplete),
            "trials_partial": self.trials_partial,
            "trials_discarded": self.trials_discarded,
            "frames_ok": self.frames_ok,
            "frames_orphaned": self.frames_orphaned,
            "problems": list(self.problems),
        }


def _str_at(buf: memoryview, off: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, off)
    return bytes(buf[off + 4 : off + 4 + n]).decode(), off + 4 + n


_LOCAL = threading.local()


def _decompressor() -> zstandard.ZstdDecompressor:
    """This thread's decompressor (one is set up per thread, not per chunk)."""
    d = getattr(_LOCAL, "zstd", None)
    if d is None:
        d = _LOCAL.zstd = zstandard.ZstdDecompressor()
    return d


def windows(a: np.ndarray, width: int) -> np.ndarray:
    """(len(a) - width + 1, width) overlapping views of a 1-D uint8 array: row i is
    a[i : i + width] (what ``sliding_window_view`` gives, without its checks)."""
    return np.ndarray((len(a) - width + 1, width), np.uint8, a, 0, (1, 1))


def _parse_chunk(content: memoryview) -> bytes:
    """Decompressed records of a chunk; raises ValueError when it is damaged."""
    _start, _end, usize, crc = _CHUNK_HEAD.unpack_from(content, 0)
    compression, off = _str_at(content, _CHUNK_HEAD.size)
    (n,) = struct.unpack_from("<Q", content, off)
    off += 8
    if off + n > len(content):
        raise ValueError("chunk records run past the chunk")
    if usize > _MAX_CHUNK or (compression and usize > 1024 * n + (1 << 20)):
        # a damaged size field must not make the reader allocate it
        raise ValueError(f"implausible uncompressed size {usize}")
    if compression == "zstd":
        try:
            data = _decompressor().decompress(content[off : off + n], max_output_size=usize)
        except zstandard.ZstdError as exc:
            raise ValueError(f"zstd: {exc}") from exc
    elif compression:
        raise ValueError(f"unsupported compression {compression!r}")
    else:
        data = bytes(content[off : off + n])
    if len(data) != usize:
        raise ValueError("chunk size mismatch")
    if crc and zlib.crc32(data) != crc:
        raise ValueError("chunk CRC mismatch")
    return data


def _record_spans(view: memoryview) -> list[tuple[int, int, int]]:
    """(opcode, content start, content end) of each record of a decompressed chunk."""
    out, off, n, rec = [], 0, len(view), _REC.unpack_from
    while off + 9 <= n:
        op, length = rec(view, off)
        end = off + 9 + length
        if end > n:
            raise ValueError("record runs past the chunk")
        out.append((op, off + 9, end))
        off = end
    return out


# Each record's fields in order (MCAP spec): Q/I/H/B fixed-width integers, ``s`` a u32-prefixed
# string, map or array, ``S`` u64-prefixed bytes. What they add up to is the record's length.
_LAYOUT = {
    0x01: "ss",  # Header
    0x02: "QQI",  # Footer
    0x03: "Hsss",  # Schema
    0x04: "HHsss",  # Channel
    0x06: "QQQIsS",  # Chunk
    0x07: "Hs",  # MessageIndex
    0x08: "QQQQsQsQQ",  # ChunkIndex
    0x09: "QQssSI",  # Attachment
    0x0A: "QQQQQss",  # AttachmentIndex
    0x0B: "QHIIIIQQs",  # Statistics
    0x0C: "ss",  # Metadata
    0x0D: "QQs",  # MetadataIndex
    0x0E: "BQQ",  # SummaryOffset
    0x0F: "I",  # DataEnd
}
_WIDTH = {"Q": 8, "I": 4, "H": 2, "B": 1}
_SYNC_OPS = np.array(sorted(_LAYOUT), np.uint8)


class _FileScan:
    """Walks top-level records, trusting no length.

    A record is accepted when its declared length equals the length its own fields add up to.
    When they disagree and the fields lead to the start of another record, the length was
    damaged and the record is read with the length its fields give. Otherwise the record is
    damaged: it is skipped when its declared length leads to another record, else the reader
    resynchronises at the next offset where a record's fields and length agree. Every such span
    is counted in ``ReadReport.spans_damaged``.
    """

    def __init__(self, buf: memoryview, report: ReadReport):
        self.buf = buf
        self.report = report

    def _implied(self, off: int) -> int | None:
        """The length the fields of the record at ``off`` add up to; None if they run past the
        file or the opcode is unknown. Reads only the record's length prefixes."""
        buf, n = self.buf, len(self.buf)
        if off + 9 > n:
            return None
        layout = _LAYOUT.get(buf[off])
        if layout is None:
            return None
        pos = start = off + 9
        for f in layout:
            if f == "s":
                if pos + 4 > n:
                    return None
                pos += 4 + int.from_bytes(buf[pos : pos + 4], "little")
            elif f == "S":
                if pos + 8 > n:
                    return None
                pos += 8 + int.from_bytes(buf[pos : pos + 8], "little")
            else:
                pos += _WIDTH[f]
            if pos > n:
                return None
        return pos - start

    def _declared(self, off: int) -> int:
        return int.from_bytes(self.buf[off + 1 : off + 9], "little")

    def _starts_record(self, off: int) -> bool:
        """Whether a record whose fields and length agree starts at ``off`` (or the file ends)."""
        if off == len(self.buf):
            return True
        implied = self._implied(off)
        return implied is not None and implied == self._declared(off)

    def _resync(self, off: int) -> int:
        """Offset of the next record after ``off`` whose fields and length agree, else len(buf)."""
        buf, n = self.buf, len(self.buf)
        lo = off + 1
        while lo + 9 <= n:
            hi = min(n - 8, lo + (1 << 20))
            window = np.frombuffer(buf[lo : hi + 8], np.uint8)
            cand = np.flatnonzero(np.isin(window[: hi - lo], _SYNC_OPS))
            # a length that fits the file has zero high bytes: cheap to test for every candidate
            top = window[cand[:, None] + np.arange(5, 9)]
            cand = cand[~top.any(axis=1)]
            for c in cand.tolist():
                if self._starts_record(lo + c):
                    return lo + c
            lo = hi
        return n

    def _damaged(self, start: int, end: int, what: str, *, chunk: bool = False) -> None:
        rep = self.report
        rep.spans_damaged += 1
        rep.bytes_unreadable += end - start
        rep.chunks_damaged += int(chunk)
        rep.problems.append(f"{what} at bytes {start}..{end}")

    def records(self) -> Iterator[tuple[int, Any]]:
        """Yields (opcode, payload): chunks as decompressed bytes, others as raw content."""
        buf, rep = self.buf, self.report
        n = len(buf)
        off = 8
        if bytes(buf[:8]) != MAGIC:
            # a damaged magic before an intact Header record is one damaged span, not a lost file
            if n < 17 or buf[8] != OP_HEADER or not self._starts_record(8):
                raise FormatError("not an MCAP file (bad magic)", path=rep.path)
            self._damaged(0, 8, "damaged magic")
        while off < n:
            if off + 9 > n:
                self._cut(off)
                return
            op, length = buf[off], self._declared(off)
            implied = self._implied(off)
            if implied is not None and implied != length:
                if self._starts_record(off + 9 + implied):
                    rep.spans_damaged += 1
                    rep.problems.append(
                        f"record length at byte {off} damaged (says {length}, "
                        f"its fields {implied}); read by its fields"
                    )
                    length = implied
                else:
                    implied = None
            if implied is None:
                end = off + 9 + length
                if op in _LAYOUT and end <= n and self._starts_record(end):
                    self._damaged(off, end, f"damaged record (opcode {op})", chunk=op == OP_CHUNK)
                    off = end
                    continue
                nxt = self._resync(off)
                if nxt >= n and (op in _LAYOUT or off + 9 > n):
                    self._cut(off)
                    return
                self._damaged(off, nxt, "unreadable bytes")
                off = nxt
                continue
            content = buf[off + 9 : off + 9 + length]
            if op == OP_CHUNK:
                try:
                    data = _parse_chunk(content)
                except (
                    ValueError,
                    struct.error,
                    UnicodeDecodeError,
                    OverflowError,
                    MemoryError,
                ) as exc:
                    del content
                    self._damaged(off, off + 9 + length, f"damaged chunk ({exc})", chunk=True)
                else:
                    rep.chunks_ok += 1
                    del content
                    yield op, data
            elif op == OP_FOOTER:
                del content
                rep.finished = bytes(buf[-8:]) == MAGIC and off + 9 + length + 8 == n
                self._check_crc(*self._summary_crc(off), "summary section")
                return
            elif op == OP_DATA_END:
                del content
                (crc,) = struct.unpack_from("<I", buf, off + 9)
                self._check_crc(0, off, crc, "data section")
                yield op, b""
            else:
                # a copy, so no view of the mapped file outlives the read
                data = bytes(content)
                del content
                yield op, data
            off += 9 + length

    def _summary_crc(self, footer: int) -> tuple[int, int, int]:
        start, _offsets, crc = struct.unpack_from("<QQI", self.buf, footer + 9)
        if not 0 < start < footer:
            start = footer  # a damaged start: the empty range cannot match a non-zero CRC
        return start, footer + 9 + 16, crc

    def _check_crc(self, start: int, end: int, crc: int, what: str) -> None:
        """A damaged byte the record structure cannot show (inside a metadata record, an
        index, a chunk's time range) still breaks the section's CRC: one damaged span."""
        if not crc or self.report.spans_damaged or zlib.crc32(self.buf[start:end]) == crc:
            return
        self.report.spans_damaged += 1
        self.report.problems.append(
            f"{what} CRC mismatch: a byte outside the trials' frames is damaged"
        )

    def _cut(self, off: int) -> None:
        """The file ends inside the record at ``off``: cut short (a crash), not damaged."""
        rep = self.report
        rep.bytes_unreadable += len(self.buf) - off
        rep.problems.append(f"unreadable bytes {off}..{len(self.buf)} (file cut short)")


class _Rows:
    """One stream's frames of the open trial, in order: (log_time, publish_time, payload)
    tuples filed one by one, or runs filed at once as arrays into a chunk's bytes."""

    __slots__ = ("n", "pads", "pending", "pieces")

    def __init__(self) -> None:
        self.n = 0
        self.pads: dict[int, np.ndarray] = {}  # id(buffer) -> its bytes with zeros after
        self.pending: list[tuple[int, int, Any]] = []  # tuples not yet made a piece
        # (buffer, payload starts, payload ends, log times, publish times) per piece
        self.pieces: list[tuple[Any, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def append(self, row: tuple[int, int, Any]) -> None:
        self.pending.append(row)
        self.n += 1

    def add(self, buf: Any, starts: np.ndarray, ends: np.ndarray, log: np.ndarray,
            pub: np.ndarray, pad: np.ndarray | None = None) -> None:  # fmt: skip
        self._settle()
        self.pieces.append((buf, starts, ends, log, pub))
        self.n += len(starts)
        if pad is not None:
            self.pads[id(buf)] = pad

    def _settle(self) -> None:
        """The pending tuples as one piece (their payloads copied side by side)."""
        rows, self.pending = self.pending, []
        if not rows:
            return
        sizes = np.fromiter((len(r[2]) for r in rows), np.int64, len(rows))
        ends = np.cumsum(sizes)
        self.pieces.append(
            (
                b"".join(r[2] for r in rows),
                ends - sizes,
                ends,
                np.fromiter((r[0] for r in rows), np.uint64, len(rows)),
                np.fromiter((r[1] for r in rows), np.uint64, len(rows)),
            )
        )

    def settled(self) -> list[tuple[Any, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """Every frame as pieces (the pending tuples made one)."""
        self._settle()
        return self.pieces

    def padded(self, buf: Any, width: int) -> np.ndarray:
        """``buf``'s bytes followed by at least ``width`` zeros."""
        pad = self.pads.get(id(buf))
        if pad is not None and len(pad) >= len(buf) + width:
            return pad
        out = np.zeros(len(buf) + width, np.uint8)
        out[: len(buf)] = np.frombuffer(buf, np.uint8)
        return out

    def __len__(self) -> int:
        return self.n

    def times(self) -> tuple[np.ndarray, np.ndarray]:
        """(log times, publish times) as int64, as the message records hold them."""
        rows = self.pending
        if not self.pieces:  # tuples only (short trials): no piece needs making
            n = len(rows)
            return (
                np.fromiter((r[0] for r in rows), np.int64, n),
                np.fromiter((r[1] for r in rows), np.int64, n),
            )
        self._settle()
        log = np.concatenate([p[3] for p in self.pieces])
        pub = np.concatenate([p[4] for p in self.pieces])
        return log.astype(np.int64), pub.astype(np.int64)

    def payloads(self) -> list[Any]:
        self._settle()
        out: list[Any] = []
        for buf, starts, ends, _, _ in self.pieces:
            v = memoryview(buf)
            out += [v[a:b] for a, b in zip(starts.tolist(), ends.tolist(), strict=True)]
        return out

    def blob(self) -> bytes:
        """Every payload, one after another."""
        if not self.pieces:
            return b"".join(r[2] for r in self.pending)
        self._settle()
        if len(self.pieces) == 1 and self.pieces[0][1][:1].tolist() == [0]:
            buf, starts, ends, _, _ = self.pieces[0]
            if len(buf) == int(ends[-1]) and bool((starts[1:] == ends[:-1]).all()):
                return bytes(buf)  # settled tuples: already side by side
        return b"".join(self.payloads())


_HEAD = 9 + _MSG.size  # a message record's bytes before its payload
_PAD = 1024  # zeros after a chunk's bytes: lets frames up to this long be read as fixed rows
_RUN = 16  # frames in a row below which filing them one by one is cheaper than in arrays


def _chain(
    data: bytes, heads: np.ndarray, hint: Sequence[bytes]
) -> tuple[np.ndarray, np.ndarray] | None:
    """Offsets and headers (``_REC_DTYPE``) of every record of a decompressed chunk, from its
    message indexes (the records the writer put after the chunk), or None. The indexes are
    only a guess: it is taken when the records at those offsets, and any records walked
    between them, follow one another exactly from the chunk's first byte to its last, which
    is what walking it would give. ``heads``: (n, _HEAD) windows of the zero-padded chunk."""
    n = len(data)
    parts = []
    for content in hint:
        if len(content) < 6:
            return None
        size = int.from_bytes(content[2:6], "little")
        if size % 16 or 6 + size != len(content):
            return None
        parts.append(np.frombuffer(content, "<u8", size // 8, 6)[1::2])
    if not parts or n < 9:
        return None
    offs = np.sort(np.concatenate(parts))
    if (offs[1:] == offs[:-1]).any():
        offs = np.unique(offs)
    if offs[-1] > n - 9:
        return None
    offs = offs.astype(np.int64)
    head = np.ascontiguousarray(heads[offs]).view(_REC_DTYPE)[:, 0]
    ends = offs + 9 + head["len"].astype(np.int64)  # wraps only past any real size
    gaps = np.flatnonzero(ends[:-1] != offs[1:])
    if offs[0] == 0 and ends[-1] == n and not gaps.size:
        return offs, head
    # records the indexes do not list (schemas, channels) are walked from one listed to the next
    extra: list[int] = []
    bounds = [(0, int(offs[0]))] + [(int(ends[g]), int(offs[g + 1])) for g in gaps.tolist()]
    bounds.append((int(ends[-1]), n))
    for a, b in bounds:
        while a < b:
            if a + 9 > b:
                return None
            extra.append(a)
            a += 9 + int.from_bytes(data[a + 1 : a + 9], "little")
        if a != b:
            return None
    offs = np.sort(np.concatenate([offs, np.array(extra, np.int64)]))
    return offs, np.ascontiguousarray(heads[offs]).view(_REC_DTYPE)[:, 0]


class _Assembler:
    """Turns a record stream into trials."""

    def __init__(
        self,
        report: ReadReport,
        keep: Callable[[dict[str, Any]], bool],
        partial: bool,
        decode: bool = True,
    ):
        self.report = report
        self.decode = decode
        self.keep = keep
        self.partial = partial
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, str]] = {}  # id -> (topic, schema name)
        self.open: dict[str, Any] | None = None
        self.pending: Trial | None = None
        self.skip = False
        self.frames: dict[str, _Rows] = {}
        self.tag = b""  # how the open trial's frames begin (see _trial_tag)
        self.record_topics: set[str] = set()
        self.schema_text: dict[str, str] = {}
        self.hint: list[bytes] = []  # the message indexes after the chunk being read
        self.version = 0  # counts changes of the channel table
        self._kinds: tuple[int, np.ndarray] = (-1, np.zeros(0, bool))

    def schema(self, content: memoryview) -> None:
        s = Schema.read(ReadDataStream(BytesIO(bytes(content))))
        self.schemas[s.id] = s.name
        if s.encoding == "jsonschema":
            self.schema_text[s.name] = s.data.decode("utf-8", "replace")

    def channel(self, content: memoryview) -> None:
        c = Channel.read(ReadDataStream(BytesIO(bytes(content))))
        self.channels[c.id] = (c.topic, self.schemas.get(c.schema_id, ""))
        self.version += 1
        if c.message_encoding == "json" and c.topic != TRIAL_TOPIC:
            self.record_topics.add(c.topic)

    def metadata(self, content: memoryview) -> None:
        m = Metadata.read(ReadDataStream(BytesIO(bytes(content))))
        if m.name == CHANNEL_METADATA:
            self.version += 1
            cid = int(m.metadata["id"])
            self.channels.setdefault(cid, (m.metadata["topic"], m.metadata["schema"]))
            if m.metadata.get("encoding") == "json" and m.metadata["topic"] != TRIAL_TOPIC:
                self.record_topics.add(m.metadata["topic"])
        elif m.name == SESSION_METADATA:
            self.report.sessions.append(dict(m.metadata))

    def message(self, content: memoryview) -> list[Trial]:
        cid, _seq, log_time, pub_time = _MSG.unpack_from(content, 0)
        ch = self.channels.get(cid)
        if ch is None:
            self.report.frames_orphaned += 1
            return []
        topic, _schema = ch
        if topic == TRIAL_TOPIC:
            return self._trial_event(json.loads(bytes(content[_MSG.size :])))
        if topic in self.record_topics:
            doc = json.loads(bytes(content[_MSG.size :]))
            if topic not in self.report.record_schemas:
                self.report.record_schemas[topic] = (_schema, self.schema_text.get(_schema, "{}"))
            self.report.records.append((topic, log_time, doc))
            return []
        if self.open is None or content[_MSG.size : _MSG.size + len(self.tag)] != self.tag:
            # every frame names its trial (protobuf field 1, serialised first): one whose trial
            # is not the open one (its start was lost with a damaged chunk) belongs to no trial
            self.report.frames_orphaned += 1
            return []
        if not self.skip:
            rows = self.frames.get(topic)
            if rows is None:
                rows = self.frames[topic] = _Rows()
            rows.append((log_time, pub_time, content[_MSG.size :]))
        return []

    def chunk(self, data: bytes) -> list[Trial]:
        """Every record of a decompressed chunk, or none when one runs past its end.

        The frames of the open trial, nearly every record, are filed in runs, as arrays of
        offsets into the chunk (a method call per frame was most of the cost of reading); the
        rest go to ``_dispatch`` one by one, in order. Keep it in step with ``message``: a
        check that method makes on a frame of the open trial must be made here too (or the
        frame sent to ``_dispatch``). ``hint``: the message indexes after the chunk.
        """
        hint, self.hint = self.hint, []
        view = memoryview(data)
        # the chunk's bytes then zeros: every record's first bytes read as one fixed-size row
        pad = np.zeros(len(data) + _PAD, np.uint8)
        pad[: len(data)] = np.frombuffer(data, np.uint8)
        heads = windows(pad, _HEAD)
        got = _chain(data, heads, hint)
        if got is None:
            try:
                spans = _record_spans(view)
            except ValueError as exc:
                self.report.problems.append(str(exc))
                return []
            offs = np.array([start - 9 for _, start, _ in spans], np.int64)
            head = np.ascontiguousarray(heads[offs]).view(_REC_DTYPE)[:, 0]
        else:
            offs, head = got
        k = len(offs)
        if not k:
            return []
        ends = offs + 9 + head["len"].astype(np.int64)
        maybe = (head["op"] == OP_MESSAGE) & (head["len"] >= _MSG.size)
        out: list[Trial] = []
        ops, starts, stops = head["op"].tolist(), offs.tolist(), ends.tolist()
        i, p, version, special = 0, 0, None, []
        while i < k:
            if version != self.version:  # a channel record changed what holds frames
                version = self.version
                frame = maybe & self._frame_channels()[head["ch"]]
                special = np.flatnonzero(~frame).tolist()
                p = bisect.bisect_left(special, i)
            while p < len(special) and special[p] < i:
                p += 1
            j = special[p] if p < len(special) else k
            if j - i >= _RUN:
                self._run(data, pad, offs[i:j], ends[i:j], head[i:j])
            elif j > i:
                self._short(view, starts[i:j], stops[i:j])
            if j < k:
                out += _dispatch(self, ops[j], view[starts[j] + 9 : stops[j]])
            i = j + 1
        return out

    def _short(self, view: memoryview, offs: list[int], ends: list[int]) -> None:
        """``_run`` for a few frames: one by one, as ``message`` files them."""
        if self.open is None:
            self.report.frames_orphaned += len(offs)
            return
        tag, skip, frames, channels = self.tag, self.skip, self.frames, self.channels
        t, unpack = len(tag), _MSG.unpack_from
        for o, e in zip(offs, ends, strict=True):
            body = o + _HEAD
            if view[body : min(body + t, e)] != tag:
                self.report.frames_orphaned += 1
                continue
            if skip:
                continue
            cid, _seq, log, pub = unpack(view, o + 9)
            topic = channels[cid][0]
            rows = frames.get(topic)
            if rows is None:
                rows = frames[topic] = _Rows()
            rows.append((log, pub, view[body:e]))

    def _frame_channels(self) -> np.ndarray:
        """(65536,) whether a channel id holds frames (not trials, records, or unknown)."""
        version, kinds = self._kinds
        if version != self.version:
            kinds = np.zeros(0x10000, bool)
            for cid, (topic, _schema) in self.channels.items():
                if 0 <= cid <= 0xFFFF:
                    kinds[cid] = topic != TRIAL_TOPIC and topic not in self.record_topics
            self._kinds = (self.version, kinds)
        return kinds

    def _run(self, data: bytes, pad: np.ndarray, offs: np.ndarray, ends: np.ndarray,
             head: np.ndarray) -> None:  # fmt: skip
        """Frames of frame channels, one after another: filed into the open trial if they
        name it, orphaned if not (as ``message`` does one by one)."""
        tag = self.tag
        if self.open is None:
            self.report.frames_orphaned += len(offs)
            return
        body = offs + _HEAD
        if tag:
            t = len(tag)
            if t > _PAD - _HEAD:  # a tag longer than the padding: the window would run out
                pad = np.concatenate([pad, np.zeros(t, np.uint8)])
            first = windows(pad, t)[body]
            ok = (ends - body >= t) & (
                np.ascontiguousarray(first).view(f"V{t}")[:, 0] == np.void(tag)
            )
            self.report.frames_orphaned += int(len(ok) - ok.sum())
            if not ok.all():
                body, ends, head = body[ok], ends[ok], head[ok]
        if self.skip or not len(body):
            return
        ch = head["ch"]
        for cid in np.flatnonzero(np.bincount(ch)).tolist():
            topic = self.channels[cid][0]
            rows = self.frames.get(topic)
            if rows is None:
                rows = self.frames[topic] = _Rows()
            mine = ch == cid
            if mine.all():
                rows.add(data, body, ends, head["log"], head["pub"], pad)
            else:
                m = mine
                rows.add(data, body[m], ends[m], head["log"][m], head["pub"][m], pad)

    def _trial_event(self, ev: dict[str, Any]) -> list[Trial]:
        """Trials this event completes. A finished trial is held back until the next trial
        starts (or the file ends), because an operator's redo discards it afterwards."""
        kind = ev.get("event")
        out: list[Trial] = []
        if kind == "start":
            out = self._release()
            if self.open is not None:
                out += self._some(self._close(None))
            self.open = ev
            self.tag = _trial_tag(str(ev.get("trial_id", "")))
            self.skip = not self.keep(ev)
            self.frames = {}
        elif kind == "end":
            if self.open is None or self.open["trial_id"] != ev.get("trial_id"):
                self.report.trials_incomplete.append(str(ev.get("trial_id")))
                return []
            out = self._release()
            self.pending = self._close(ev)
        elif kind == "discard":
            held = self.pending
            if held is not None and held.trial_id == ev.get("trial_id"):
                self.pending = None
                self.report.trials_discarded += 1
                self.report.trials_ok -= int(held.complete)
                self.report.frames_ok -= sum(len(s) for s in held.streams.values())
        return out

    def _release(self) -> list[Trial]:
        held, self.pending = self.pending, None
        return self._some(held)

    @staticmethod
    def _some(t: Trial | None) -> list[Trial]:
        return [] if t is None else [t]

    def _close(self, end: dict[str, Any] | None) -> Trial | None:
        head, frames, skipped = self.open, self.frames, self.skip
        self.open, self.frames, self.skip = None, {}, False
        assert head is not None
        if end is not None and end.get("discarded"):
            self.report.trials_discarded += 1
            return None
        if skipped and end is not None:
            return None
        expected = {} if end is None else dict(end.get("frames", {}))
        streams = {topic_stream(t): v for t, v in frames.items()}
        got = {k: len(v) for k, v in streams.items()}
        intact = end is not None and got == {k: v for k, v in expected.items() if v}
        # a trial rewritten by `recover` from a cut recording stays flagged incomplete
        complete = (
            intact and bool(head.get("complete", True)) and bool((end or {}).get("complete", True))
        )
        if not intact:
            self.report.trials_incomplete.append(head["trial_id"])
        elif not complete:
            self.report.trials_partial += 1
        if not complete and (not self.partial or skipped):
            return None
        partial = dict((end or {}).get("channels", {}))
        decoded = {
            name: decode_stream(self.channels_schema(name), rows, self.decode, partial.get(name))
            for name, rows in streams.items()
        }
        n = sum(len(s) for s in decoded.values())
        self.report.frames_ok += n
        if complete:
            self.report.trials_ok += 1
        return Trial.from_header({**head, "complete": complete}, decoded)

    def channels_schema(self, stream: str) -> str:
        # any stream that is neither CySkin nor BioTac holds displacement frames
        kind = stream.split("/", 1)[0]
        return schemas.STREAM_KINDS.get(kind, schemas.STREAM_KINDS["robot"])[1]

    def finish(self) -> list[Trial]:
        out = self._release()
        if self.open is not None:
            out += self._some(self._close(None))
        return out


def _trial_tag(trial_id: str) -> bytes:
    """The first bytes of every frame of ``trial_id``: field 1 (``trial_id``), length-delimited."""
    raw = trial_id.encode()
    if not raw:
        return b""  # proto3 omits an empty string
    n, varint = len(raw), bytearray()
    while n > 0x7F:
        varint.append(n & 0x7F | 0x80)
        n >>= 7
    varint.append(n)
    return b"\x0a" + bytes(varint) + raw


@functools.lru_cache(maxsize=1024)
def topic_stream(topic: str) -> str:
    """Stream key of a topic: ``/cyskin/0/taxels`` -> ``cyskin/0``, ``/robot/x`` -> ``robot/x``."""
    parts = topic.strip("/").split("/")
    if parts[0] in ("cyskin", "biotac") and len(parts) >= 3:
        return "/".join(parts[:2])
    return "/".join(parts)


def decode_stream(
    schema: str,
    rows: _Rows | Sequence[tuple[int, int, bytes]],
    decode: bool = True,
    channels: Sequence[str] | None = None,
) -> Stream:
    """Decode one stream's protobuf messages into arrays (only timestamps if not ``decode``).

    ``channels``: the BioTac channels the stream has, when its trial's end record says it has
    only some (a BioTac SP log of electrodes only); the others are absent, not zeros."""
    if not isinstance(rows, _Rows):
        listed = _Rows()
        for r in rows:
            listed.append(r)
        rows = listed
    t_ns, dev = rows.times()
    if not decode:
        return Stream(t_ns=t_ns, fields={}, device_t_ns=dev)
    n = len(rows)
    fast = _decode_fast(schema, rows, channels)
    if fast is not None:
        return Stream(t_ns=t_ns, fields=fast, device_t_ns=dev)
    bulk = schemas.BULK_CLASSES[schema].FromString(rows.blob())
    msgs: list[Any] | None = None

    def column(name: str, width: int | None, dtype: type) -> np.ndarray:
        nonlocal msgs
        values = getattr(bulk, name)
        size = len(values)
        if (width is None and size == n) or (width is not None and n and size % n == 0):
            arr = _as_array(values, dtype, size)
            return arr if width is None else arr.reshape(n, size // n)
        # proto3 omits zero scalars and an empty repeated field: decode frame by frame
        if msgs is None:
            cls = schemas.MESSAGE_CLASSES[schema]
            msgs = [cls.FromString(bytes(p)) for p in rows.payloads()]
        if width is None:
            return np.fromiter((getattr(m, name) for m in msgs), dtype, n)
        return np.array([list(getattr(m, name)) for m in msgs], dtype).reshape(n, -1)

    fields: dict[str, np.ndarray]
    if schema == "tacticli.BioTacFrame":
        shape = {"electrodes": 19, "pdc": None, "tac": None, "tdc": None, "pac": 22}
        fields = {
            name: column(name, width, np.uint16)
            for name, width in shape.items()
            if channels is None or name in channels
        }
    elif schema == "tacticli.CySkinFrame":
        fields = {"taxels": column("taxels", 0, np.int32)}
    else:
        unit = bulk.unit[0] if len(bulk.unit) else "mm"
        fields = {f"disp_{unit}": column("values", 0, np.float64)}
        if len(bulk.effort):
            fields["effort"] = column("effort", 0, np.float64)
    return Stream(t_ns=t_ns, fields=fields, device_t_ns=dev)


_BIOTAC_SHAPE = {"electrodes": 19, "pdc": None, "tac": None, "tdc": None, "pac": 22}


def _decode_fast(
    schema: str, rows: _Rows, channels: Sequence[str] | None
) -> dict[str, np.ndarray] | None:
    """``decode_stream``'s fields from ``fastdecode`` (the same arrays), or None when the
    frames are too few or do not fit its layouts."""
    wanted: dict[str, tuple[int | None, Any]]
    if schema == "tacticli.BioTacFrame":
        wanted = {
            name: (width, np.uint16)
            for name, width in _BIOTAC_SHAPE.items()
            if channels is None or name in channels
        }
    elif schema == "tacticli.CySkinFrame":
        wanted = {"taxels": (0, np.int32)}
    else:
        wanted = {"values": (0, np.float64), "effort": (0, np.float64)}
    got = fastdecode.decode(schema, rows, wanted)
    if got is None:
        return None
    fields, first = got
    if schema != "tacticli.Displacement":
        return fields
    try:
        unit = first["unit"].decode() if "unit" in first else "mm"
    except UnicodeDecodeError:
        return None  # protobuf refuses it, as before
    out = {f"disp_{unit}": fields["values"]}
    if fields["effort"].shape[1]:
        out["effort"] = fields["effort"]
    return out


_FEW = 64  # values below which a repeated field is read one by one (see _as_array)


def _as_array(values: Any, dtype: type, size: int) -> np.ndarray:
    """A repeated protobuf field as an array: upb's containers convert in one C copy (70x
    faster than element by element); a value that does not fit ``dtype`` raises as before.
    A few values are read one by one: ``np.asarray``'s fixed cost (7 us) was a quarter of
    decoding a 4-frame Scimeca trial, ``np.fromiter`` takes 3 us for its 28 values."""
    if size < _FEW:
        return np.fromiter(values, dtype, size)  # the same values, or the same OverflowError
    arr = np.asarray(values)
    if arr.dtype == dtype:
        return arr
    if arr.dtype.kind in "iu" and np.dtype(dtype).kind in "iu" and size:
        info = np.iinfo(dtype)
        if arr.min() < info.min or arr.max() > info.max:
            return np.fromiter(values, dtype, size)  # OverflowError naming the value
    elif arr.dtype.kind not in "iuf":
        return np.fromiter(values, dtype, size)
    return arr.astype(dtype)


# ----------------------------------------------------------------------------------------------
def dataset_files(path: str | os.PathLike[str]) -> list[Path]:
    """The MCAP files of a dataset: a file, or every ``*.mcap`` below a folder (sorted)."""
    p = Path(path)
    if p.is_dir():
        files = sorted(p.rglob("*.mcap"))
        if not files:
            raise InputError("folder holds no .mcap files", path=p)
        return files
    if not p.exists():
        raise InputError("no such file or folder", path=p)
    return [p]


def _filter(
    objects: Collection[str] | None,
    movements: Collection[str] | None,
    morphologies: Collection[str] | None,
    sessions: Collection[str] | None,
) -> Callable[[dict[str, Any]], bool]:
    def keep(h: dict[str, Any]) -> bool:
        return (
            (objects is None or h.get("object") in objects)
            and (movements is None or h.get("movement", {}).get("id") in movements)
            and (morphologies is None or h.get("morphology", {}).get("id") in morphologies)
            and (sessions is None or str(h.get("session")) in sessions)
        )

    return keep


def iter_file(
    path: str | os.PathLike[str],
    *,
    keep: Callable[[dict[str, Any]], bool] = lambda h: True,
    report: ReadReport | None = None,
    partial: bool = False,
    decode: bool = True,
    content: bytes | None = None,
) -> Iterator[Trial]:
    """Trials of one MCAP file in recorded order; fills ``report`` as it goes.

    ``partial`` also yields trials whose end was lost (``complete=False``); ``decode=False``
    skips decoding frames (streams then hold timestamps only), for fast summaries.
    ``content``: the file's bytes, already read (the cache decodes exactly the bytes it
    fingerprinted); ``path`` then only names the file.
    """
    rep = report if report is not None else ReadReport()
    rep.path = str(path)
    if content is not None:
        rep.bytes_total = len(content)
        if len(content) < 8:
            raise FormatError("not an MCAP file (too short)", path=path)
        yield from _iter_buffer(memoryview(content), rep, keep, partial, decode)
        return
    try:
        fh = open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        raise InputError(f"cannot open: {exc.strerror}", path=path) from exc
    with fh:
        size = os.fstat(fh.fileno()).st_size
        rep.bytes_total = size
        if size < 8:
            raise FormatError("not an MCAP file (too short)", path=path)
        mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        buf = memoryview(mm)
        try:
            yield from _iter_buffer(buf, rep, keep, partial, decode)
        finally:
            buf.release()
            # slices of the map may still be held by the frames of an exception on its way
            # out (a Ctrl-C mid-chunk): a BufferError here would replace it with a traceback;
            # the map is unmapped when those frames go
            with contextlib.suppress(BufferError):
                mm.close()


def _iter_buffer(
    buf: memoryview,
    rep: ReadReport,
    keep: Callable[[dict[str, Any]], bool],
    partial: bool,
    decode: bool,
) -> Iterator[Trial]:
    asm = _Assembler(rep, keep, partial, decode)
    scan = _FileScan(buf, rep)
    held: bytes | None = None  # a chunk waits for the message indexes that follow it
    for op, payload in scan.records():
        if held is not None:
            if op == OP_MESSAGE_INDEX:
                asm.hint.append(payload)
                continue
            yield from asm.chunk(held)
            held = None
        if op == OP_CHUNK:
            held, asm.hint = payload, []
        else:
            yield from _dispatch(asm, op, payload)
    if held is not None:
        yield from asm.chunk(held)
    yield from asm.finish()
    if not rep.finished and not any("cut" in p for p in rep.problems):
        rep.problems.append("file was not finished (no footer)")


def _dispatch(asm: _Assembler, op: int, content: memoryview) -> list[Trial]:
    try:
        if op == OP_MESSAGE:
            return asm.message(content)
        if op == OP_SCHEMA:
            asm.schema(content)
        elif op == OP_CHANNEL:
            asm.channel(content)
        elif op == OP_METADATA:
            asm.metadata(content)
    except (struct.error, ValueError, KeyError, UnicodeDecodeError, McapError) as exc:
        asm.report.problems.append(f"unreadable record (opcode {op}): {exc!r}")
    return []


def iter_trials(
    path: str | os.PathLike[str],
    *,
    objects: Collection[str] | None = None,
    movements: Collection[str] | None = None,
    morphologies: Collection[str] | None = None,
    sessions: Collection[str] | None = None,
    reports: list[ReadReport] | None = None,
    partial: bool = False,
    decode: bool = True,
) -> Iterator[Trial]:
    """Stream the trials of a file or a folder of files, optionally filtered by label.

    ``reports`` (if given) receives one ReadReport per file. Damaged parts are skipped.
    """
    keep = _filter(
        *(
            None if v is None else {str(x) for x in v}
            for v in (objects, movements, morphologies, sessions)
        )
    )
    for f in dataset_files(path):
        rep = ReadReport()
        if reports is not None:
            reports.append(rep)
        yield from iter_file(f, keep=keep, report=rep, partial=partial, decode=decode)


def read_trials(path: str | os.PathLike[str], **filters: Any) -> list[Trial]:
    """All trials of a file or folder (see ``iter_trials``)."""
    return list(iter_trials(path, **filters))


def validate(path: str | os.PathLike[str]) -> list[ReadReport]:
    """Read everything and report what is intact; reads each file once."""
    reports: list[ReadReport] = []
    for _ in iter_trials(path, reports=reports, decode=False):
        pass
    return reports


def recover(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> ReadReport:
    """Rewrite every intact trial (and a cut last trial, flagged) into a finished file.

    ``dst`` is replaced only by a finished file holding at least one trial: when nothing can be
    recovered, or anything fails, it stays as it was.
    """
    from tacticli.store.writer import SessionWriter

    if not Path(src).is_file():
        raise InputError("no such file", path=src)
    if Path(src).resolve() == Path(dst).resolve():
        raise InputError("recover writes a new file; give another output path", path=dst)
    rep = ReadReport()
    trials: Iterable[Trial] = iter_file(src, report=rep, partial=True)
    meta: dict[str, Any] = {"recovered_from": str(src)}
    with SessionWriter(dst, metadata=meta, on_error="discard") as w:
        for t in trials:
            w.write_trial(t)
        if not w.n_trials:
            # raised inside the writer: its partial file is removed and dst is not touched
            raise StoreError("nothing could be recovered", path=src)
        for topic, t_ns, doc in rep.records:  # e.g. a live session's decisions
            name, schema = rep.record_schemas.get(topic, (topic, "{}"))
            w.write_record(topic, name, json.loads(schema or "{}"), t_ns, doc)
    return rep
