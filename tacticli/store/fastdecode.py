"""Many frames of one stream decoded at once in numpy, for the reader (DESIGN §4).

The frames of a stream nearly always share one layout: the same fields in the same order, each
varint the same number of bytes (a BioTac's 12-bit counts take two). Frames are grouped by
length; the first frame of a group is parsed field by field (a template), and every other frame
is checked against it in two array comparisons: the same tag and length bytes, and the same
continuation bits in every varint byte. Frames that pass are exactly the template's layout with
other values, so each field is read from fixed columns of an (n, length) byte matrix, several
varints per numpy call. Anything else (a layout the template does not cover, a value too big for
its array, too many layouts) returns None and the caller parses with protobuf as before.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# schema -> field number -> (name, kind): "varint" (a scalar), "packed" (packed varints),
# "zigzag" (packed sint32), "doubles" (packed doubles), "bytes" (a string)
_LAYOUTS: dict[str, dict[int, tuple[str, str]]] = {
    "tacticli.BioTacFrame": {
        1: ("trial_id", "bytes"),
        2: ("device_time_us", "varint"),
        3: ("finger", "varint"),
        4: ("electrodes", "packed"),
        5: ("pdc", "varint"),
        6: ("tac", "varint"),
        7: ("tdc", "varint"),
        8: ("pac", "packed"),
    },
    "tacticli.CySkinFrame": {
        1: ("trial_id", "bytes"),
        2: ("device_time_us", "varint"),
        3: ("module", "varint"),
        4: ("taxels", "zigzag"),
    },
    "tacticli.Displacement": {
        1: ("trial_id", "bytes"),
        2: ("device_time_us", "varint"),
        3: ("values", "doubles"),
        4: ("unit", "bytes"),
        5: ("effort", "doubles"),
    },
}
MIN_FRAMES = 64  # below this protobuf's parser is cheaper than the fixed cost here
_MAX_GROUPS = 16


def _varint(t: bytes, pos: int, end: int) -> tuple[int, int] | None:
    """(value, bytes) of the varint at ``pos``; None past ``end`` or beyond 9 bytes."""
    value = shift = 0
    for k in range(pos, min(end, pos + 9)):
        b = t[k]
        value |= (b & 0x7F) << shift
        shift += 7
        if b < 0x80:
            return value, k - pos + 1
    return None


class _Template:
    """The layout of one frame: per field, where its values are, and ``check``: per byte,
    the bits every frame of this layout has equal to the template's (0xFF for tag and length
    bytes, 0x80, the continuation bit, for the other varint bytes, 0 for values' raw bytes)."""

    def __init__(self, t: bytes, layout: dict[int, tuple[str, str]]):
        n = len(t)
        self.ok = False
        check = bytearray(n)
        self.fields: dict[str, list[tuple[str, list[tuple[int, int]]]]] = {}
        self.raw: dict[str, tuple[int, int]] = {}
        pos = 0
        while pos < n:
            key = _varint(t, pos, n)
            if key is None:
                return
            tag, klen = key
            check[pos : pos + klen] = b"\xff" * klen
            pos += klen
            info = layout.get(tag >> 3)
            if info is None:
                return
            name, kind = info
            wire = tag & 7
            if kind == "varint":
                got = _varint(t, pos, n)
                if wire != 0 or got is None:
                    return
                check[pos : pos + got[1]] = b"\x80" * got[1]
                self.fields.setdefault(name, []).append((kind, [(pos, got[1])]))
                pos += got[1]
                continue
            got = _varint(t, pos, n)
            if wire != 2 or got is None:
                return
            size, llen = got
            check[pos : pos + llen] = b"\xff" * llen
            pos += llen
            end = pos + size
            if end > n:
                return
            if kind in ("packed", "zigzag"):
                ints = []
                while pos < end:
                    got = _varint(t, pos, end)
                    if got is None:
                        return
                    ints.append((pos, got[1]))
                    pos += got[1]
                check[end - size : end] = b"\x80" * size
                self.fields.setdefault(name, []).append((kind, ints))
            elif kind == "doubles":
                if size % 8:
                    return
                self.fields.setdefault(name, []).append((kind, [(pos, size)]))
                pos = end
            else:
                self.raw.setdefault(name, (pos, size))
                pos = end
        self.check = np.frombuffer(bytes(check), np.uint8)
        self.ok = True

    def matches(self, m: np.ndarray, t: np.ndarray) -> bool:
        """Whether every row of ``m`` (k, len) has this layout (``t``: the template's bytes)."""
        return not ((m ^ t) & self.check).any()


def _ints(m: np.ndarray, spans: list[tuple[int, int]]) -> np.ndarray:
    """(k, len(spans)) uint64 values of the varints at (start, bytes) in every row of ``m``.

    Varints of one byte count one after another (a packed field's 12-bit counts) are read as
    strided columns, a few numpy calls for the whole run, in uint32 where the values fit."""
    out = np.empty((len(m), len(spans)), np.uint64)
    i = 0
    while i < len(spans):
        start, q = spans[i]
        j = i + 1
        while j < len(spans) and spans[j] == (start + q * (j - i), q):
            j += 1
        stop = start + q * (j - i)
        if q == 2 and m.strides[1] == 1:  # a 12-bit count: both bytes as one uint16
            x = m[:, start:stop].view("<u2")
            out[:, i:j] = (x & 0x7F) | ((x & 0x7F00) >> 1)
            i = j
            continue
        dt = np.uint32 if q <= 4 else np.uint64
        v = (m[:, start:stop:q] & 0x7F).astype(dt)
        for b in range(1, q):
            v |= (m[:, start + b : stop : q] & 0x7F).astype(dt) << dt(7 * b)
        out[:, i:j] = v
        i = j
    return out


def decode(
    schema: str, rows: Any, wanted: dict[str, tuple[int | None, Any]]
) -> tuple[dict[str, np.ndarray], dict[str, bytes]] | None:
    """``wanted`` fields (name -> (width: None for a scalar, dtype)) of every frame in
    ``rows`` (``reader._Rows``), as ``reader.decode_stream`` gives them, and the first frame's
    string fields; None when the frames do not fit (the caller then parses them with
    protobuf)."""
    layout = _LAYOUTS.get(schema)
    n = len(rows)
    if layout is None or n < MIN_FRAMES:
        return None
    m, lens = _matrix(rows)
    if m is None:
        return None
    order = np.argsort(lens, kind="stable")
    bounds = np.flatnonzero(np.diff(lens[order])) + 1
    groups = np.split(order, bounds)
    if len(groups) > _MAX_GROUPS:
        return None
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {k: [] for k in wanted}
    raw: dict[str, bytes] = {}
    strings: set[frozenset[str]] = set()
    for idx in groups:
        length = int(lens[idx[0]])
        g = m[idx, :length]
        t = g[0]
        tpl = _Template(t.tobytes(), layout)
        if not tpl.ok or not tpl.matches(g, t):
            return None
        strings.add(frozenset(tpl.raw))
        if idx[0] == 0:  # the first frame (a stable sort keeps it first in its group)
            raw = {name: t[off : off + size].tobytes() for name, (off, size) in tpl.raw.items()}
        ints: list[tuple[int, int]] = []
        taken: dict[str, tuple[str, Any]] = {}
        for name in wanted:
            occ = tpl.fields.get(name, [])
            if len(occ) > 1:
                return None  # a field twice in a frame: protobuf's own rules apply
            if not occ:
                taken[name] = ("none", None)
            elif occ[0][0] == "doubles":
                taken[name] = ("doubles", occ[0][1][0])
            else:
                taken[name] = (occ[0][0], slice(len(ints), len(ints) + len(occ[0][1])))
                ints += occ[0][1]
        values = _ints(g, ints) if ints else None
        for name, (kind, where) in taken.items():
            if kind == "none":
                vals = np.zeros((len(idx), 0), np.uint64)
            elif kind == "doubles":
                pos, size = where
                vals = np.ascontiguousarray(g[:, pos : pos + size]).view("<f8")
            else:
                vals = values[:, where]
                if kind == "zigzag":
                    if vals.size and int(vals.max()) >= 1 << 32:
                        return None
                    z = vals.astype(np.int64)
                    vals = (z >> 1) ^ -(z & 1)
            parts[name].append((idx, vals))
    if len(strings) > 1:
        return None  # a string field in some frames only: protobuf's merge rules apply
    out: dict[str, np.ndarray] = {}
    for name, (width, dtype) in wanted.items():
        got = _assemble(parts[name], n, width, dtype)
        if got is None:
            return None
        out[name] = got
    return out, raw


def _assemble(
    parts: list[tuple[np.ndarray, np.ndarray]], n: int, width: int | None, dtype: Any
) -> np.ndarray | None:
    """One field of all frames from its groups, in frame order: a scalar absent from a frame
    is 0 (proto3); a repeated field needs the same count in every frame."""
    kind = np.dtype(dtype).kind
    if len(parts) == 1 and (width is not None or parts[0][1].shape[1] == 1):
        v = parts[0][1] if width is not None else parts[0][1][:, 0]  # one group: frame order
        if kind in "iu" and v.size:
            info = np.iinfo(dtype)
            if int(v.min()) < info.min or int(v.max()) > info.max:
                return None
        return v.astype(dtype)
    counts = {v.shape[1] for _, v in parts}
    if width is None:
        if counts - {0, 1}:
            return None
        out = np.zeros(n, np.float64 if np.dtype(dtype).kind == "f" else np.int64)
        for idx, v in parts:
            if v.shape[1]:
                out[idx] = v[:, 0]
    else:
        if len(counts) != 1:
            return None
        (c,) = counts
        out = np.zeros((n, c), np.float64 if kind == "f" else np.int64)
        for idx, v in parts:
            if kind != "f" and v.size and int(v.max()) >= 1 << 63:
                return None
            out[idx] = v
    if np.dtype(dtype).kind in "iu" and out.size:
        info = np.iinfo(dtype)
        if out.min() < info.min or out.max() > info.max:
            return None  # protobuf's path raises on a value the array cannot hold
    return out.astype(dtype)


def _matrix(rows: Any) -> tuple[np.ndarray | None, np.ndarray]:
    """(n, longest) payload bytes of every frame (zero-padded) and their lengths."""
    mats: list[np.ndarray] = []
    pieces = rows.settled()
    if not pieces:
        return None, np.zeros(0, np.int64)
    lens = np.concatenate([p[2] - p[1] for p in pieces]).astype(np.int64)
    width = int(lens.max()) if len(lens) else 0
    if width == 0:
        return None, lens
    padded: dict[int, np.ndarray] = {}
    for buf, starts, _ends, _, _ in pieces:
        u8 = padded.get(id(buf))
        if u8 is None:
            u8 = rows.padded(buf, width)
            padded[id(buf)] = u8
        mats.append(np.ndarray((len(u8) - width + 1, width), np.uint8, u8, 0, (1, 1))[starts])
    return (mats[0] if len(mats) == 1 else np.concatenate(mats)), lens
