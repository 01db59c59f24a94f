"""TSF, the tacticli serial frame protocol (``shared/PROTOCOL.md``): a pure codec and stream parser.

Frame layout (little-endian)::

    AA 55 | ver u8 | type u8 | sensor u8 | seq u16 | device_us u32 | L u16 | payload[L] | crc u16

with ``crc = binascii.crc_hqx(frame[2:13+L], 0xFFFF)`` (CRC-16/CCITT-FALSE).

``FrameParser.feed(data, host_ns)`` turns arbitrary byte chunks into ``Frame`` objects. It drops one
byte and searches for the next sync after a bad CRC, an unknown version or L > 1024, so every byte
is either part of an intact frame or counted in ``stats.skipped_bytes``; frames whose payload does
not fit their type are counted as ``malformed``; sequence gaps per (type, sensor) are counted as
``lost``. ``LineParser`` does the same for line mode (``--format csv``).

Type 0x04 (BioTac SP frame) is tacticli's addition to PROTOCOL.md's types, documented in
``docs/tsf-biotac-sp.md``: u8 electrode count E, u8 PAC count P, u8 mask (bit 0 PDC, 1 TAC,
2 TDC), then the words of the channels present (E electrodes, the masked scalars, P PAC). It
carries 24 electrodes and any subset of channels; an absent channel sends nothing.

Device time: the u32 microsecond counter is unwrapped into ``Frame.device_us`` (one clock per
bridge, shared by every type and sensor; a step back of less than 2**31 us is a small reordering,
not a wrap). ``ClockMap`` maps it to host time with an offset = min(host_ns - device_ns) over a
sliding window: transmission only ever adds latency, so the minimum is the offset plus the
smallest latency seen, and the window lets it follow a drifting crystal. The acquisition latches
the offset at each trial start, so device-time differences inside a trial are exact.

Sequence numbers: a gap of g frames (mod 2**16) per (type, sensor) adds g to ``lost``; a step
back (g >= 2**15) is a device restart or reordering and counts in ``seq_resets`` instead. Frames
lost before a stream's first received frame, after its last one, or 65536 at once cannot be seen.
"""

from __future__ import annotations

import binascii
import struct
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from time import time_ns
from typing import Any

import numpy as np

from tacticli.errors import ProtocolError

SYNC = b"\xaa\x55"
VERSION = 1
HEADER_SIZE = 13
MAX_PAYLOAD = 1024
FRAME_OVERHEAD = HEADER_SIZE + 2

BIOTAC = 0x01
BIOTAC_RAW_SPI = 0x02
CYSKIN = 0x03
BIOTAC_SP = 0x04
DISPLACEMENT = 0x10
EVENT = 0x20
COMMAND = 0x30
REPLY = 0x31
TYPE_NAMES = {
    BIOTAC: "biotac",
    BIOTAC_RAW_SPI: "biotac-spi",
    CYSKIN: "cyskin",
    BIOTAC_SP: "biotac-sp",
    DISPLACEMENT: "displacement",
    EVENT: "event",
    COMMAND: "command",
    REPLY: "reply",
}

EVENT_CONTACT_START = 1
EVENT_CONTACT_END = 2
EVENT_TRIAL_START = 3
EVENT_TRIAL_END = 4
EVENT_CODES = (EVENT_CONTACT_START, EVENT_CONTACT_END, EVENT_TRIAL_START, EVENT_TRIAL_END)

# Command channel (host -> device 0x30, device -> host 0x31).
CMD_PERFORM, CMD_ABORT, CMD_PING = 1, 2, 3
COMMAND_CODES = (CMD_PERFORM, CMD_ABORT, CMD_PING)
ACCEPTED, DONE, REFUSED, FAILED = 0, 1, 2, 3
REPLY_STATUSES = (ACCEPTED, DONE, REFUSED, FAILED)
STATUS_NAMES = {ACCEPTED: "accepted", DONE: "done", REFUSED: "refused", FAILED: "failed"}
_RID = struct.Struct("<HB")

# BioTac canonical word order: E1..E19, PDC, TAC, TDC, PAC1..PAC22.
BIOTAC_WORDS = 44
BIOTAC_CHANNELS: tuple[str, ...] = (
    *(f"e{i}" for i in range(1, 20)),
    "pdc",
    "tac",
    "tdc",
    *(f"pac{i}" for i in range(1, 23)),
)

# BioTac SP frame (0x04, docs/tsf-biotac-sp.md): u8 electrode count E, u8 PAC count P, u8 mask
# (bit 0 PDC, bit 1 TAC, bit 2 TDC; bits 3..7 reserved, zero), then E electrode words, the
# masked ones of PDC, TAC, TDC, and P PAC words. A channel is absent iff its count or bit is 0.
SP_SCALARS: tuple[str, ...] = ("pdc", "tac", "tdc")
SP_MAX_WORDS = (MAX_PAYLOAD - 3) // 2

_HEAD = struct.Struct("<BBBHIH")  # ver, type, sensor, seq, device_time_us, L (after the sync)
_BIOTAC = struct.Struct("<44H")
_U32 = 1 << 32
_HALF_U32 = 1 << 31

# Raw SPI: byte -> 1 if its number of ones is odd.
_ODD = bytes(bin(b).count("1") & 1 for b in range(256))
_ODD_NP = np.frombuffer(_ODD, np.uint8).astype(bool)


class MalformedPayload(ProtocolError):
    """An intact frame whose payload does not fit its type."""


@dataclass
class ParserStats:
    """What a parser saw; every received byte is in one accepted frame or in ``skipped_bytes``."""

    bytes: int = 0
    frames: int = 0
    skipped_bytes: int = 0
    bad_crc: int = 0
    bad_version: int = 0
    bad_length: int = 0
    malformed: int = 0
    unknown_type: int = 0
    lost: int = 0
    seq_resets: int = 0
    bad_lines: int = 0
    lost_by_stream: dict[tuple[int, int], int] = field(default_factory=dict)
    frames_by_type: dict[int, int] = field(default_factory=dict)

    @property
    def errors(self) -> int:
        """Header-level rejections (each drops one byte and resynchronises)."""
        return self.bad_crc + self.bad_version + self.bad_length

    def as_dict(self) -> dict[str, Any]:
        return {
            "bytes": self.bytes,
            "frames": self.frames,
            "skipped_bytes": self.skipped_bytes,
            "bad_crc": self.bad_crc,
            "bad_version": self.bad_version,
            "bad_length": self.bad_length,
            "malformed": self.malformed,
            "unknown_type": self.unknown_type,
            "lost": self.lost,
            "seq_resets": self.seq_resets,
            "bad_lines": self.bad_lines,
        }


class Frame:
    """One intact frame.

    ``device_us`` is the unwrapped device time (may exceed 2**32); ``host_ns`` the host receive
    time of the chunk it came in; ``value`` the decoded payload: a tuple of 44 ints in canonical
    BioTac order for types 0x01 and 0x02, a dict of the channels present for 0x04
    (``electrodes`` and ``pac`` tuples, ``pdc``/``tac``/``tdc`` ints), a tuple of taxel ints for
    0x03, a tuple of floats for 0x10, ``(code, text)`` for 0x20,
    ``(request id, code or status, text)`` for 0x30 and 0x31. ``seq`` is None in line mode.
    """

    __slots__ = ("device_us", "host_ns", "payload", "sensor", "seq", "type", "value")

    def __init__(
        self,
        type: int,
        sensor: int,
        seq: int | None,
        device_us: int,
        host_ns: int,
        payload: bytes,
        value: Any,
    ) -> None:
        self.type = type
        self.sensor = sensor
        self.seq = seq
        self.device_us = device_us
        self.host_ns = host_ns
        self.payload = payload
        self.value = value

    def __repr__(self) -> str:
        name = TYPE_NAMES.get(self.type, hex(self.type))
        return f"Frame({name}, sensor={self.sensor}, seq={self.seq}, device_us={self.device_us})"


# -- payload codecs ---------------------------------------------------------------------------
def encode_biotac(values: Sequence[int]) -> bytes:
    """44 words in canonical order (E1..E19, PDC, TAC, TDC, PAC1..22) as type-0x01 payload."""
    v = np.asarray(values)
    if v.shape != (BIOTAC_WORDS,) or v.min() < 0 or v.max() > 0xFFFF:
        raise ValueError(f"expected {BIOTAC_WORDS} words in 0..65535, got shape {v.shape}")
    return v.astype("<u2").tobytes()


def encode_biotac_sp(fields: Mapping[str, Any]) -> bytes:
    """The channels present (``electrodes``, ``pdc``, ``tac``, ``tdc``, ``pac``; any subset but
    none, words in 0..65535) as a type-0x04 payload; see :func:`decode_biotac_sp`."""
    unknown = set(fields) - {"electrodes", *SP_SCALARS, "pac"}
    if unknown:
        raise ValueError(f"unknown BioTac channel(s) {', '.join(sorted(unknown))}")
    e = np.asarray(fields.get("electrodes", ()), np.int64).ravel()
    p = np.asarray(fields.get("pac", ()), np.int64).ravel()
    scal = [c for c in SP_SCALARS if c in fields]
    if len(e) > 255 or len(p) > 255 or any(np.ndim(fields[c]) for c in scal):
        raise ValueError("expected at most 255 electrodes and PAC samples, one word per scalar")
    words = np.concatenate([e, np.asarray([fields[c] for c in scal], np.int64), p])
    if not len(words) or len(words) > SP_MAX_WORDS:
        raise ValueError(f"expected 1..{SP_MAX_WORDS} words, got {len(words)}")
    if words.min() < 0 or words.max() > 0xFFFF:
        raise ValueError("BioTac SP words must lie in 0..65535")
    mask = sum(1 << i for i, c in enumerate(SP_SCALARS) if c in fields)
    return bytes([len(e), len(p), mask]) + words.astype("<u2").tobytes()


def encode_biotac_sp_many(fields: Mapping[str, np.ndarray]) -> list[bytes]:
    """(F, E) electrodes, (F,) scalars, (F, P) PAC of F frames (one channel set) -> payloads."""
    cols = []
    n = None
    for name in ("electrodes", *SP_SCALARS, "pac"):
        if name in fields:
            a = np.asarray(fields[name], np.int64)
            n = len(a) if n is None else n
            cols.append(a.reshape(n, -1))
    if n is None:
        raise ValueError("a BioTac SP frame needs at least one channel")
    if n == 0:
        return []
    head = encode_biotac_sp({k: np.asarray(v)[0] for k, v in fields.items()})[:3]
    words = np.concatenate(cols, axis=1)
    if words.shape[1] > SP_MAX_WORDS or words.min() < 0 or words.max() > 0xFFFF:
        raise ValueError(f"expected at most {SP_MAX_WORDS} words in 0..65535 per frame")
    return [head + row.tobytes() for row in words.astype("<u2")]


def decode_biotac_sp(payload: bytes) -> dict[str, Any]:
    """Type-0x04 payload -> the channels present: ``electrodes``/``pac`` tuples, scalars ints."""
    n = len(payload)
    if n < 3:
        raise MalformedPayload(f"BioTac SP payload of {n} bytes has no channel header")
    e, p, mask = payload[0], payload[1], payload[2]
    if mask & ~0b111:
        raise MalformedPayload(f"BioTac SP channel mask 0x{mask:02x} sets reserved bits")
    scal = [c for i, c in enumerate(SP_SCALARS) if mask >> i & 1]
    words = e + len(scal) + p
    if not words or n != 3 + 2 * words:
        raise MalformedPayload(
            f"BioTac SP payload of {n} bytes does not match its counts (E={e}, P={p}, "
            f"mask 0x{mask:02x}: {3 + 2 * words} bytes)"
        )
    w = struct.unpack_from(f"<{words}H", payload, 3)
    out: dict[str, Any] = {}
    if e:
        out["electrodes"] = w[:e]
    for k, c in enumerate(scal):
        out[c] = w[e + k]
    if p:
        out["pac"] = w[e + len(scal) :]
    return out


def encode_raw_spi(values: Sequence[int]) -> bytes:
    """44 12-bit words in canonical order as the sensor's interleaved raw SPI payload (0x02)."""
    v = np.asarray(values)
    if v.shape != (BIOTAC_WORDS,):
        raise ValueError(f"expected {BIOTAC_WORDS} 12-bit words, got shape {v.shape}")
    return encode_raw_spi_many(v[None, :]).tobytes()


def encode_raw_spi_many(values: np.ndarray) -> np.ndarray:
    """(F, 44) 12-bit words in canonical order -> (F, 88) uint8 raw SPI payloads."""
    v = np.asarray(values, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != BIOTAC_WORDS:
        raise ValueError(f"expected (F, {BIOTAC_WORDS}) words, got shape {v.shape}")
    if v.size and (v.min() < 0 or v.max() > 0xFFF):
        raise ValueError("raw SPI words must be 12-bit (0..4095)")
    wire = np.empty_like(v)
    wire[:, 0::2] = v[:, :22]  # E1..E19, PDC, TAC, TDC
    wire[:, 1::2] = v[:, 22:]  # each followed by the next PAC sample
    out = np.empty((len(v), BIOTAC_WORDS, 2), np.uint8)
    out[..., 0] = ((wire >> 5) & 0x7F) << 1
    out[..., 1] = (wire & 0x1F) << 3
    # The lowest bit makes each byte's number of ones odd.
    out |= (~_ODD_NP[out]).astype(np.uint8)
    return out.reshape(len(v), 2 * BIOTAC_WORDS)


def encode_cyskin(taxels: Sequence[int]) -> bytes:
    v = np.asarray(taxels)
    if v.ndim != 1 or len(v) > 255 or (len(v) and (v.min() < 0 or v.max() > 0xFFFF)):
        raise ValueError("expected at most 255 taxel values in 0..65535")
    return bytes([len(v)]) + v.astype("<u2").tobytes()


def encode_displacement(values: Sequence[float]) -> bytes:
    v = np.asarray(values, dtype="<f4").ravel()
    if len(v) > 255:
        raise ValueError("expected at most 255 displacement values")
    return bytes([len(v)]) + v.tobytes()


def encode_event(code: int, text: str = "") -> bytes:
    return bytes([code]) + text.encode("utf-8")


def encode_command(request_id: int, code: int, text: str = "") -> bytes:
    """Type-0x30 payload: u16 request id, u8 code (1 perform, 2 abort, 3 ping), UTF-8 JSON."""
    return _RID.pack(request_id & 0xFFFF, code) + text.encode("utf-8")


def encode_reply(request_id: int, status: int, text: str = "") -> bytes:
    """Type-0x31 payload: u16 request id, u8 status (0 accepted .. 3 failed), UTF-8 text."""
    return _RID.pack(request_id & 0xFFFF, status) + text.encode("utf-8")


def _decode_request(payload: bytes, known: tuple[int, ...], what: str) -> tuple[int, int, str]:
    if len(payload) < 3 or payload[2] not in known:
        raise MalformedPayload(f"{what} payload without a request id and a known code")
    rid, code = _RID.unpack_from(payload)
    try:
        return rid, code, payload[3:].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MalformedPayload(f"{what} text is not UTF-8") from exc


def decode_payload(type: int, payload: bytes) -> Any:
    """Decode a payload by type; raise ``MalformedPayload`` if it does not fit its type."""
    n = len(payload)
    if type == BIOTAC:
        if n != 2 * BIOTAC_WORDS:
            raise MalformedPayload(f"BioTac payload has {n} bytes, expected 88")
        return _BIOTAC.unpack(payload)
    if type == BIOTAC_RAW_SPI:
        return decode_raw_spi(payload)
    if type == BIOTAC_SP:
        return decode_biotac_sp(payload)
    if type == CYSKIN:
        if n < 1 or n != 1 + 2 * payload[0]:
            raise MalformedPayload(f"CySkin payload of {n} bytes does not match its taxel count")
        return struct.unpack_from(f"<{payload[0]}H", payload, 1)
    if type == DISPLACEMENT:
        if n < 1 or n != 1 + 4 * payload[0]:
            raise MalformedPayload(f"displacement payload of {n} bytes does not match its count")
        return struct.unpack_from(f"<{payload[0]}f", payload, 1)
    if type == EVENT:
        if n < 1 or payload[0] not in EVENT_CODES:
            raise MalformedPayload("event payload without a known code (1..4)")
        try:
            return payload[0], payload[1:].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise MalformedPayload("event text is not UTF-8") from exc
    if type == COMMAND:
        return _decode_request(payload, COMMAND_CODES, "command")
    if type == REPLY:
        return _decode_request(payload, REPLY_STATUSES, "reply")
    raise MalformedPayload(f"unknown frame type 0x{type:02x}")


_SPI_TABLE: list[int] = []


def _spi_table() -> list[int]:
    """Little-endian word (b0 | b1 << 8) -> its 12-bit value, or -1 if either byte fails parity."""
    if not _SPI_TABLE:
        w = np.arange(1 << 16)
        b0, b1 = w & 0xFF, w >> 8
        ok = _ODD_NP[b0] & _ODD_NP[b1]
        _SPI_TABLE.extend(np.where(ok, (b0 >> 1) * 32 + (b1 >> 3), -1).tolist())
    return _SPI_TABLE


def decode_raw_spi(payload: bytes) -> tuple[int, ...]:
    """Raw SPI payload -> 44 words in canonical order; checks every byte's odd parity."""
    if len(payload) != 2 * BIOTAC_WORDS:
        raise MalformedPayload(f"raw SPI payload has {len(payload)} bytes, expected 88")
    table = _SPI_TABLE or _spi_table()
    wire = [table[w] for w in _BIOTAC.unpack(payload)]
    if -1 in wire:
        word = wire.index(-1)
        raise MalformedPayload(
            f"parity error in raw SPI word {word} (bytes {2 * word}, {2 * word + 1})"
        )
    # Wire order alternates (non-PAC channel, PAC); canonical order puts the 22 PAC words last.
    return (*wire[0::2], *wire[1::2])


def decode_raw_spi_many(payloads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised raw SPI decode of (F, 88) uint8 payloads -> ((F, 44) uint16, (F,) parity ok)."""
    a = np.asarray(payloads, np.uint8).reshape(-1, BIOTAC_WORDS, 2)
    ok = _ODD_NP[a].all(axis=(1, 2))
    wire = (a[..., 0].astype(np.uint16) >> 1) * 32 + (a[..., 1] >> 3)
    return np.concatenate([wire[:, 0::2], wire[:, 1::2]], axis=1), ok


# -- frames -----------------------------------------------------------------------------------
def encode_frame(type: int, sensor: int, seq: int, device_us: int, payload: bytes) -> bytes:
    """One TSF frame; ``seq`` and ``device_us`` are wrapped to u16/u32."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = _HEAD.pack(
        VERSION, type, sensor, seq & 0xFFFF, device_us & 0xFFFFFFFF, len(payload)
    ) + bytes(payload)
    return SYNC + body + struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))


def decode(frame: bytes, host_ns: int = 0) -> Frame:
    """Decode exactly one complete frame (raises ``ProtocolError`` saying what is wrong)."""
    if len(frame) < FRAME_OVERHEAD or frame[:2] != SYNC:
        raise ProtocolError("not a TSF frame (no AA 55 sync or too short)")
    ver, typ, sensor, seq, dev, n = _HEAD.unpack_from(frame, 2)
    if ver != VERSION:
        raise ProtocolError(f"unknown TSF version {ver}")
    if n > MAX_PAYLOAD or len(frame) != FRAME_OVERHEAD + n:
        raise ProtocolError(f"length field {n} does not match a {len(frame)}-byte frame")
    crc = frame[13 + n] | (frame[14 + n] << 8)
    if binascii.crc_hqx(frame[2 : 13 + n], 0xFFFF) != crc:
        raise ProtocolError("CRC mismatch")
    payload = bytes(frame[13 : 13 + n])
    return Frame(typ, sensor, seq, dev, host_ns, payload, decode_payload(typ, payload))


def biotac_fields(value: Sequence[int]) -> dict[str, Any]:
    """44 canonical words -> the BioTac ``Stream`` fields of one row."""
    return {
        "electrodes": value[:19],
        "pdc": value[19],
        "tac": value[20],
        "tdc": value[21],
        "pac": value[22:44],
    }


# -- time -------------------------------------------------------------------------------------
class ClockMap:
    """Maps unwrapped device microseconds to host nanoseconds.

    ``estimate_ns`` is min(host_ns - 1000 * device_us) over the last ``window_s`` seconds of
    host time (kept as per-second block minima). ``offset_ns`` is the value used by ``to_host``;
    it is latched from the estimate on the first observation and again whenever ``latch()`` is
    called (the acquisition latches at each trial start, so device-time differences within a
    trial are exact).
    """

    def __init__(self, window_s: float = 10.0) -> None:
        self.block_ns = 1_000_000_000
        self.n_blocks = max(1, round(window_s))
        self._blocks: deque[int] = deque(maxlen=self.n_blocks)
        self._block_end = 0
        self._block_min: int | None = None
        self.offset_ns: int | None = None

    def observe(self, host_ns: int, device_us: int) -> None:
        d = host_ns - device_us * 1000
        if host_ns >= self._block_end:
            if self._block_min is not None:
                self._blocks.append(self._block_min)
            self._block_min = d
            self._block_end = host_ns + self.block_ns
        elif d < self._block_min:  # type: ignore[operator]
            self._block_min = d
        if self.offset_ns is None:
            self.offset_ns = d

    @property
    def estimate_ns(self) -> int | None:
        if self._block_min is None:
            return None
        # tuple() copies in one C call, safe while the reader thread appends.
        return min((self._block_min, *tuple(self._blocks)))

    def latch(self) -> int | None:
        est = self.estimate_ns
        if est is not None:
            self.offset_ns = est
        return self.offset_ns

    def to_host(self, device_us: int) -> int:
        return device_us * 1000 + (self.offset_ns or 0)


class _Tracker:
    """Shared by both parsers: device-time unwrapping, sequence gaps, clock observations."""

    def __init__(self, stats: ParserStats, clock: ClockMap) -> None:
        self.stats = stats
        self.clock = clock
        self._last_raw: int | None = None
        self._last_dev = 0
        self._seq: dict[tuple[int, int], int] = {}

    def unwrap(self, raw: int) -> int:
        last = self._last_raw
        if last is None:
            dev = raw
        else:
            delta = (raw - last) & 0xFFFFFFFF
            dev = self._last_dev + (delta if delta < _HALF_U32 else delta - _U32)
        self._last_raw = raw
        self._last_dev = dev
        return dev

    def sequence(self, typ: int, sensor: int, seq: int) -> None:
        key = (typ, sensor)
        last = self._seq.get(key)
        self._seq[key] = seq
        if last is None:
            return
        gap = (seq - last - 1) & 0xFFFF
        if gap:
            if gap >= 0x8000:  # a step back: device restart or reordering, not 60000 lost frames
                self.stats.seq_resets += 1
            else:
                self.stats.lost += gap
                lbs = self.stats.lost_by_stream
                lbs[key] = lbs.get(key, 0) + gap


class FrameParser:
    """Streaming TSF parser: ``feed(bytes, host_ns)`` -> list of intact, well-formed frames."""

    def __init__(self, clock: ClockMap | None = None, *, keep_payload: bool = True) -> None:
        self.stats = ParserStats()
        self.clock = clock if clock is not None else ClockMap()
        self._track = _Tracker(self.stats, self.clock)
        self._buf = b""
        self.keep_payload = keep_payload

    def feed(self, data: bytes, host_ns: int | None = None) -> list[Frame]:
        if host_ns is None:
            host_ns = time_ns()
        self.stats.bytes += len(data)
        buf = self._buf + bytes(data) if self._buf else bytes(data)
        frames, rest = self._scan(buf, host_ns, final=False)
        self._buf = rest
        return frames

    def close(self, host_ns: int | None = None) -> list[Frame]:
        """End of stream: a frame cut short is junk, but intact frames after its start are kept."""
        frames, _ = self._scan(self._buf, time_ns() if host_ns is None else host_ns, final=True)
        self._buf = b""
        return frames

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def _scan(self, buf: bytes, host_ns: int, final: bool) -> tuple[list[Frame], bytes]:
        st = self.stats
        track = self._track
        unpack = _HEAD.unpack_from
        crc_hqx = binascii.crc_hqx
        find = buf.find
        observe = self.clock.observe
        frames: list[Frame] = []
        append = frames.append
        keep = self.keep_payload
        n = len(buf)
        i = 0
        skipped = 0
        while True:
            j = find(SYNC, i)
            if j < 0:
                # A trailing 0xAA may be the first half of the next sync.
                stop = n - 1 if (not final and n > i and buf[-1] == 0xAA) else n
                skipped += stop - i
                i = stop
                break
            skipped += j - i
            if n - j < HEADER_SIZE:
                if final:
                    skipped += n - j
                    i = n
                else:
                    i = j
                break
            ver, typ, sensor, seq, raw, length = unpack(buf, j + 2)
            if ver != VERSION:
                st.bad_version += 1
                skipped += 1
                i = j + 1
                continue
            if length > MAX_PAYLOAD:
                st.bad_length += 1
                skipped += 1
                i = j + 1
                continue
            end = j + FRAME_OVERHEAD + length
            if end > n:
                if not final:
                    i = j
                    break
                st.bad_length += 1  # cut short at end of stream
                skipped += 1
                i = j + 1
                continue
            if crc_hqx(buf[j + 2 : end - 2], 0xFFFF) != buf[end - 2] | (buf[end - 1] << 8):
                st.bad_crc += 1
                skipped += 1
                i = j + 1
                continue
            i = end
            st.frames += 1
            ftb = st.frames_by_type
            ftb[typ] = ftb.get(typ, 0) + 1
            track.sequence(typ, sensor, seq)
            dev = track.unwrap(raw)
            payload = buf[j + 13 : end - 2]
            try:
                value = decode_payload(typ, payload)
            except MalformedPayload:
                if typ in TYPE_NAMES:
                    st.malformed += 1
                else:
                    st.unknown_type += 1
                continue
            observe(host_ns, dev)
            append(Frame(typ, sensor, seq, dev, host_ns, payload if keep else b"", value))
        st.skipped_bytes += skipped
        return frames, buf[i:]


class LineParser:
    """Line mode: a header ``t_us,<channels>`` then one CSV line per frame.

    Channels ``e1..e19,pdc,tac,tdc,pac1..pac22`` give BioTac frames, ``taxel1..taxelN`` CySkin
    frames. An optional ``sensor`` column after ``t_us`` carries the finger or module index
    (default 0). A new header line may appear at any time (a bridge reset). Lines that do not
    parse — wrong field count, non-integers, data before any header — are counted in
    ``stats.bad_lines`` and skipped. Line mode has no sequence numbers, so ``lost`` stays 0.
    """

    def __init__(self, clock: ClockMap | None = None) -> None:
        self.stats = ParserStats()
        self.clock = clock if clock is not None else ClockMap()
        self._track = _Tracker(self.stats, self.clock)
        self._rest = b""
        self._type: int | None = None
        self._ncols = 0
        self._has_sensor = False
        self.columns: list[str] = []

    def feed(self, data: bytes, host_ns: int | None = None) -> list[Frame]:
        if host_ns is None:
            host_ns = time_ns()
        self.stats.bytes += len(data)
        lines = (self._rest + bytes(data)).split(b"\n")
        self._rest = lines.pop()
        return self._lines(lines, host_ns)

    def close(self, host_ns: int | None = None) -> list[Frame]:
        rest, self._rest = self._rest, b""
        return self._lines(
            [rest] if rest.strip() else [], time_ns() if host_ns is None else host_ns
        )

    def _header(self, cols: list[str]) -> bool:
        names = cols[1:]
        has_sensor = bool(names) and names[0] == "sensor"
        if has_sensor:
            names = names[1:]
        if tuple(names) == BIOTAC_CHANNELS:
            self._type = BIOTAC
        elif names and names == [f"taxel{i}" for i in range(1, len(names) + 1)]:
            self._type = CYSKIN
        else:
            return False  # a header that does not parse leaves the current one in force
        self._has_sensor = has_sensor
        self.columns = cols
        self._ncols = len(cols)
        return True

    def _lines(self, lines: Iterable[bytes], host_ns: int) -> list[Frame]:
        st = self.stats
        out: list[Frame] = []
        for raw in lines:
            line = raw.strip()
            if not line:
                continue
            if line.startswith(b"t_us"):
                try:
                    cols = [c.strip() for c in line.decode("ascii").lower().split(",")]
                except UnicodeDecodeError:
                    cols = []
                if cols and cols[0] == "t_us" and self._header(cols):
                    continue
                st.bad_lines += 1
                continue
            parts = line.split(b",")
            if self._type is None or len(parts) != self._ncols:
                st.bad_lines += 1
                continue
            try:
                ints = [int(p) for p in parts]
            except ValueError:
                st.bad_lines += 1
                continue
            k = 2 if self._has_sensor else 1
            sensor = ints[1] if self._has_sensor else 0
            vals = tuple(ints[k:])
            if ints[0] < 0 or not 0 <= sensor <= 255 or min(vals) < 0 or max(vals) > 0xFFFF:
                st.bad_lines += 1
                continue
            st.frames += 1
            ftb = st.frames_by_type
            ftb[self._type] = ftb.get(self._type, 0) + 1
            dev = ints[0]
            self.clock.observe(host_ns, dev)
            out.append(Frame(self._type, sensor, None, dev, host_ns, b"", vals))
        return out


def csv_header(type: int, n_values: int, with_sensor: bool = False) -> str:
    """The line-mode header for a BioTac (44 channels) or CySkin (``n_values`` taxels) stream."""
    names = (
        BIOTAC_CHANNELS if type == BIOTAC else tuple(f"taxel{i}" for i in range(1, n_values + 1))
    )
    return ",".join(("t_us", *(("sensor",) if with_sensor else ()), *names))


def csv_line(device_us: int, values: Sequence[int], sensor: int | None = None) -> str:
    head = f"{device_us}" if sensor is None else f"{device_us},{sensor}"
    return head + "," + ",".join(map(str, values))
