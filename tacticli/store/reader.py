"""Reading sessions back, chunk by chunk, tolerant of unfinished and damaged files (DESIGN §4).

The reader walks the file's records itself instead of trusting the summary, so that a file cut at
any byte or with a corrupted chunk still yields every intact trial. A trial is intact when its
start and end records and every frame its end record counts were read. What could not be read is
described by a ``ReadReport``. Memory is bounded by the open trial, not the file.
"""

from __future__ import annotations

import functools
import json
import mmap
import os
import struct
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
from tacticli.store import schemas
from tacticli.store.writer import CHANNEL_METADATA, SESSION_METADATA, TRIAL_TOPIC

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_METADATA, OP_DATA_END = 0x0C, 0x0F
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_MAX_CHUNK = 1 << 31  # bytes; tacticli writes 256 KiB chunks
_CHUNK_HEAD = struct.Struct("<QQQI")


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
    data = bytes(content[off : off + n])
    if compression == "zstd":
        try:
            data = zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
        except zstandard.ZstdError as exc:
            raise ValueError(f"zstd: {exc}") from exc
    elif compression:
        raise ValueError(f"unsupported compression {compression!r}")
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
        self.frames: dict[str, list[tuple[int, int, bytes]]] = {}
        self.tag = b""  # how the open trial's frames begin (see _trial_tag)
        self.record_topics: set[str] = set()
        self.schema_text: dict[str, str] = {}

    def schema(self, content: memoryview) -> None:
        s = Schema.read(ReadDataStream(BytesIO(bytes(content))))
        self.schemas[s.id] = s.name
        if s.encoding == "jsonschema":
            self.schema_text[s.name] = s.data.decode("utf-8", "replace")

    def channel(self, content: memoryview) -> None:
        c = Channel.read(ReadDataStream(BytesIO(bytes(content))))
        self.channels[c.id] = (c.topic, self.schemas.get(c.schema_id, ""))
        if c.message_encoding == "json" and c.topic != TRIAL_TOPIC:
            self.record_topics.add(c.topic)

    def metadata(self, content: memoryview) -> None:
        m = Metadata.read(ReadDataStream(BytesIO(bytes(content))))
        if m.name == CHANNEL_METADATA:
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
            self.frames.setdefault(topic, []).append((log_time, pub_time, content[_MSG.size :]))
        return []

    def chunk(self, data: bytes) -> list[Trial]:
        """Every record of a decompressed chunk, or none when one runs past its end.

        The frames of the open trial, nearly every record, are filed in one tight loop (a
        method call per frame was most of the cost of reading); the rest go to ``_dispatch``.
        Keep it in step with ``message``: a check that method makes on a frame of the open
        trial must be made here too (or the frame sent to ``_dispatch``).
        """
        view = memoryview(data)
        try:
            spans = _record_spans(view)
        except ValueError as exc:
            self.report.problems.append(str(exc))
            return []
        out: list[Trial] = []
        channels, head = self.channels, _MSG.unpack_from
        for op, start, end in spans:
            if op == OP_MESSAGE and end - start >= _MSG.size and self.open is not None:
                cid, _seq, log_time, pub_time = head(view, start)
                ch = channels.get(cid)
                tag = self.tag
                body = start + _MSG.size
                if (
                    ch is not None
                    and ch[0] != TRIAL_TOPIC
                    and ch[0] not in self.record_topics
                    and view[body : body + len(tag)] == tag
                ):
                    if not self.skip:
                        rows = self.frames.get(ch[0])
                        if rows is None:
                            rows = self.frames[ch[0]] = []
                        rows.append((log_time, pub_time, view[body:end]))
                    continue
            out += _dispatch(self, op, view[start:end])
        return out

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
    rows: list[tuple[int, int, bytes]],
    decode: bool = True,
    channels: Sequence[str] | None = None,
) -> Stream:
    """Decode one stream's protobuf messages into arrays (only timestamps if not ``decode``).

    ``channels``: the BioTac channels the stream has, when its trial's end record says it has
    only some (a BioTac SP log of electrodes only); the others are absent, not zeros."""
    t_ns = np.fromiter((r[0] for r in rows), np.int64, len(rows))
    dev = np.fromiter((r[1] for r in rows), np.int64, len(rows))
    if not decode:
        return Stream(t_ns=t_ns, fields={}, device_t_ns=dev)
    n = len(rows)
    bulk = schemas.BULK_CLASSES[schema].FromString(b"".join(r[2] for r in rows))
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
            msgs = [cls.FromString(r[2]) for r in rows]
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


def _as_array(values: Any, dtype: type, size: int) -> np.ndarray:
    """A repeated protobuf field as an array: upb's containers convert in one C copy (70x
    faster than element by element); a value that does not fit ``dtype`` raises as before."""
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
) -> Iterator[Trial]:
    """Trials of one MCAP file in recorded order; fills ``report`` as it goes.

    ``partial`` also yields trials whose end was lost (``complete=False``); ``decode=False``
    skips decoding frames (streams then hold timestamps only), for fast summaries.
    """
    rep = report if report is not None else ReadReport()
    rep.path = str(path)
    try:
        fh = open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        raise InputError(f"cannot open: {exc.strerror}", path=path) from exc
    with fh:
        size = os.fstat(fh.fileno()).st_size
        rep.bytes_total = size
        if size < 8:
            raise FormatError("not an MCAP file (too short)", path=path)
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            buf = memoryview(mm)
            try:
                yield from _iter_buffer(buf, rep, keep, partial, decode)
            finally:
                buf.release()


def _iter_buffer(
    buf: memoryview,
    rep: ReadReport,
    keep: Callable[[dict[str, Any]], bool],
    partial: bool,
    decode: bool,
) -> Iterator[Trial]:
    asm = _Assembler(rep, keep, partial, decode)
    scan = _FileScan(buf, rep)
    for op, payload in scan.records():
        if op == OP_CHUNK:
            yield from asm.chunk(payload)
        else:
            yield from _dispatch(asm, op, payload)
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
