"""The TSF stream parsers against slow reference parsers written from PROTOCOL.md alone, on
hypothesis-made streams of good, damaged, unknown and malformed frames, junk and arbitrary
chunking (issue 19 part 6: mutation testing found ``_scan``, ``LineParser`` and
``decode_payload`` unpinned beyond the happy path)."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tacticli.errors import ProtocolError
from tacticli.rig import tsf
from tests.rig.test_tsf import crc_ccitt_false, frame_by_hand, spi_bytes

EVENTS = (1, 2, 3, 4)


def _id(v) -> str:
    """Plain test ids (mutmut passes node ids back to pytest: no escapes in them)."""
    if isinstance(v, int):
        return f"0x{v:02x}"
    if isinstance(v, bytes):
        return f"{len(v)}bytes{sum(v)}"
    return "".join(c for c in str(v) if c.isalnum())[:24]


def reference_payload(typ: int, p: bytes):
    """PROTOCOL.md's payload layouts, decoded with struct; None if the payload does not fit."""
    n = len(p)
    if typ == 0x01:
        return struct.unpack("<44H", p) if n == 88 else None
    if typ == 0x02:
        if n != 88:
            return None
        words = []
        for k in range(44):
            b0, b1 = p[2 * k], p[2 * k + 1]
            if bin(b0).count("1") % 2 == 0 or bin(b1).count("1") % 2 == 0:
                return None
            words.append((b0 >> 1) << 5 | (b1 >> 3))
        return (*words[0::2], *words[1::2])
    if typ == 0x03:
        return struct.unpack(f"<{p[0]}H", p[1:]) if n and n == 1 + 2 * p[0] else None
    if typ == 0x04:  # docs/tsf-biotac-sp.md: E, P, mask (PDC, TAC, TDC), then the words present
        if n < 3 or p[2] > 7:
            return None
        scalars = [name for bit, name in enumerate(("pdc", "tac", "tdc")) if p[2] >> bit & 1]
        w = p[0] + len(scalars) + p[1]
        if w == 0 or n != 3 + 2 * w:
            return None
        words = struct.unpack(f"<{w}H", p[3:])
        out = {"electrodes": words[: p[0]]} if p[0] else {}
        out.update(zip(scalars, words[p[0] : p[0] + len(scalars)], strict=True))
        return {**out, "pac": words[w - p[1] :]} if p[1] else out
    if typ == 0x10:
        return struct.unpack(f"<{p[0]}f", p[1:]) if n and n == 1 + 4 * p[0] else None
    try:
        if typ == 0x20:
            return (p[0], p[1:].decode()) if n and p[0] in EVENTS else None
        if typ in (0x30, 0x31):
            known = (1, 2, 3) if typ == 0x30 else (0, 1, 2, 3)
            if n < 3 or p[2] not in known:
                return None
            return (p[0] | p[1] << 8, p[2], p[3:].decode())
    except UnicodeDecodeError:
        return None
    return None


def reference_parse(data: bytes) -> tuple[list[tuple], dict]:
    """The whole stream at once: the frames (type, sensor, seq, device_us, payload, value) and
    the counters PROTOCOL.md defines; one byte dropped after any rejected header."""
    c = dict.fromkeys(
        ("skipped_bytes", "bad_crc", "bad_version", "bad_length", "malformed", "unknown_type"), 0
    )
    c.update(frames=0, lost=0, seq_resets=0, lost_by_stream={}, frames_by_type={})
    out, last_seq, last_raw, dev = [], {}, None, 0
    i = 0
    while i < len(data):
        if data[i : i + 2] != b"\xaa\x55" or len(data) - i < 13:
            c["skipped_bytes"] += 1
            i += 1
            continue
        ver, typ, sensor = data[i + 2], data[i + 3], data[i + 4]
        seq = int.from_bytes(data[i + 5 : i + 7], "little")
        raw = int.from_bytes(data[i + 7 : i + 11], "little")
        n = int.from_bytes(data[i + 11 : i + 13], "little")
        end = i + 15 + n
        reject = None
        if ver != 1:
            reject = "bad_version"
        elif n > 1024 or end > len(data):
            reject = "bad_length"
        elif crc_ccitt_false(data[i + 2 : end - 2]) != int.from_bytes(
            data[end - 2 : end], "little"
        ):
            reject = "bad_crc"
        if reject:
            c[reject] += 1
            c["skipped_bytes"] += 1
            i += 1
            continue
        c["frames"] += 1
        c["frames_by_type"][typ] = c["frames_by_type"].get(typ, 0) + 1
        key = (typ, sensor)
        if key in last_seq:
            gap = (seq - last_seq[key] - 1) % 65536
            if gap >= 32768:
                c["seq_resets"] += 1
            elif gap:
                c["lost"] += gap
                c["lost_by_stream"][key] = c["lost_by_stream"].get(key, 0) + gap
        last_seq[key] = seq
        if last_raw is None:
            dev = raw
        else:
            d = (raw - last_raw) % 2**32
            dev += d if d < 2**31 else d - 2**32
        last_raw = raw
        payload = data[i + 13 : end - 2]
        value = reference_payload(typ, payload)
        i = end
        if value is None:
            known = typ in (0x01, 0x02, 0x03, 0x04, 0x10, 0x20, 0x30, 0x31)
            c["malformed" if known else "unknown_type"] += 1
            continue
        out.append((typ, sensor, seq, dev, payload, value))
    return out, c


def _payloads(draw) -> tuple[int, bytes]:
    kind = draw(
        st.sampled_from(["biotac", "spi", "cyskin", "sp", "disp", "event", "cmd", "reply", "any"])
    )
    if kind == "biotac":
        return 0x01, tsf.encode_biotac(
            draw(st.lists(st.integers(0, 65535), min_size=44, max_size=44))
        )
    if kind == "spi":
        words = draw(st.lists(st.integers(0, 4095), min_size=44, max_size=44))
        wire = [w for pair in zip(words[:22], words[22:], strict=True) for w in pair]
        return 0x02, bytes(b for w in wire for b in spi_bytes(w))
    if kind == "cyskin":
        return 0x03, tsf.encode_cyskin(draw(st.lists(st.integers(0, 65535), max_size=8)))
    if kind == "sp":
        head = [draw(st.integers(0, 26)), draw(st.integers(0, 3)), draw(st.integers(0, 8))]
        return 0x04, bytes(head) + draw(st.binary(max_size=60))
    if kind == "disp":
        vals = draw(st.lists(st.floats(-1e3, 1e3, width=32), max_size=4))
        return 0x10, bytes([len(vals)]) + struct.pack(f"<{len(vals)}f", *vals)
    if kind == "event":
        return 0x20, bytes([draw(st.integers(0, 6))]) + draw(st.text(max_size=5)).encode()
    if kind in ("cmd", "reply"):
        head = struct.pack("<HB", draw(st.integers(0, 65535)), draw(st.integers(0, 4)))
        return (0x30 if kind == "cmd" else 0x31), head + draw(st.binary(max_size=6))
    # anything at all, including unknown types and payloads of the wrong size
    return draw(
        st.sampled_from([0x01, 0x02, 0x03, 0x04, 0x10, 0x20, 0x30, 0x31, 0x05, 0x7F])
    ), draw(st.binary(max_size=90))


@st.composite
def streams(draw) -> bytes:
    parts = []
    seq = {}
    dev = draw(st.integers(0, 2**32 - 1))
    for _ in range(draw(st.integers(0, 12))):
        what = draw(st.sampled_from(["frame", "frame", "frame", "junk", "damaged", "header"]))
        if what == "junk":
            parts.append(draw(st.binary(max_size=12)))
            continue
        if what == "header":  # a sync and header whose length field lies
            parts.append(
                b"\xaa\x55"
                + bytes([draw(st.sampled_from([1, 1, 2])), 1, 0])
                + struct.pack("<HIH", 0, 0, draw(st.integers(0, 1100)))
            )
            continue
        typ, payload = _payloads(draw)
        sensor = draw(st.integers(0, 2))
        s = seq.get((typ, sensor), draw(st.integers(0, 65535)))
        s = (s + draw(st.sampled_from([1, 1, 1, 2, 5, 40000]))) % 65536
        seq[(typ, sensor)] = s
        dev = (dev + draw(st.sampled_from([0, 1000, 2**31 - 1, 2**31 + 5, 2**32 - 7]))) % 2**32
        frame = bytearray(frame_by_hand(typ, sensor, s, dev, payload))
        if what == "damaged":
            k = draw(st.integers(0, len(frame) - 1))
            frame[k] ^= 1 << draw(st.integers(0, 7))
        parts.append(bytes(frame))
    return b"".join(parts)


def _feed(parser, data: bytes, cuts: list[int]):
    got, pos, calls = [], 0, 0
    for c in cuts:
        got += [(f, calls) for f in parser.feed(data[pos : pos + c], host_ns=1000 + calls)]
        pos += c
        calls += 1
    got += [(f, calls) for f in parser.feed(data[pos:], host_ns=1000 + calls)]
    got += [(f, calls + 1) for f in parser.close(host_ns=1000 + calls + 1)]
    return got


def _same_value(a, b) -> bool:
    if isinstance(a, tuple) and a and isinstance(a[0], float):
        return np.array_equal(np.asarray(a, np.float32), np.asarray(b, np.float32), equal_nan=True)
    return a == b


@settings(max_examples=120, deadline=None)
@given(data=streams(), cuts=st.lists(st.integers(1, 40), max_size=8), keep=st.booleans())
def test_frame_parser_matches_the_reference_on_any_stream(data, cuts, keep):
    want, counts = reference_parse(data)
    parser = tsf.FrameParser(keep_payload=keep)
    got = _feed(parser, data, cuts)
    assert [(f.type, f.sensor, f.seq, f.device_us) for f, _ in got] == [w[:4] for w in want]
    assert [f.payload for f, _ in got] == [w[4] if keep else b"" for w in want]
    assert all(_same_value(f.value, w[5]) for (f, _), w in zip(got, want, strict=True))
    st_ = parser.stats
    assert st_.bytes == len(data)
    for name, value in counts.items():
        assert getattr(st_, name) == value, name
    assert st_.as_dict() == {
        k: getattr(st_, k)
        for k in (
            *("bytes", "frames", "skipped_bytes", "bad_crc", "bad_version", "bad_length"),
            *("malformed", "unknown_type", "lost", "seq_resets", "bad_lines"),
        )
    }
    assert st_.errors == counts["bad_crc"] + counts["bad_version"] + counts["bad_length"]
    # each frame carries the receive time of the chunk that completed it
    for f, call in got:
        assert f.host_ns == 1000 + call
    if got:
        first = got[0][0]
        assert parser.clock.offset_ns == first.host_ns - 1000 * first.device_us
    assert parser.pending == 0


def test_a_trailing_sync_half_waits_for_the_next_chunk():
    frame = tsf.encode_frame(tsf.EVENT, 0, 0, 0, b"\x01")
    p = tsf.FrameParser()
    assert p.feed(b"\x00\x00" + frame[:1], 0) == [] and p.pending == 1
    assert p.stats.skipped_bytes == 2
    assert [f.value for f in p.feed(frame[1:], 0)] == [(1, "")]
    assert p.pending == 0 and p.stats.skipped_bytes == 2
    # at the end of the stream a lone 0xAA is junk
    assert p.feed(b"\xaa", 0) == [] and p.pending == 1
    assert p.close(0) == [] and p.stats.skipped_bytes == 3 and p.pending == 0


def test_close_without_a_time_stamps_frames_now_and_a_given_clock_is_used():
    clock = tsf.ClockMap()
    p = tsf.FrameParser(clock)
    assert p.clock is clock
    frame = tsf.encode_frame(tsf.EVENT, 0, 0, 5, b"\x02")
    # a header whose length field lies keeps the frame behind it waiting until close()
    liar = b"\xaa\x55\x01\x20\x00" + struct.pack("<HIH", 0, 0, 500)
    assert p.feed(liar + frame) == []
    (late,) = p.close()
    assert late.value == (2, "") and late.host_ns > 1_600_000_000 * 10**9
    assert clock.offset_ns is not None
    lp = tsf.LineParser(clock)
    assert lp.clock is clock


# -- line mode --------------------------------------------------------------------------------
BIOTAC_HEADER = "t_us," + ",".join(
    [f"e{i}" for i in range(1, 20)] + ["pdc", "tac", "tdc"] + [f"pac{i}" for i in range(1, 23)]
)


def reference_lines(text: bytes) -> tuple[list[tuple], int]:
    """Line mode by the docstring: (type, sensor, device_us, values) frames and bad_lines."""
    out, bad, typ, ncols, has_sensor = [], 0, None, 0, False
    for raw in text.split(b"\n"):
        line = raw.strip()
        if not line:
            continue
        try:
            cols = [c.strip().lower() for c in line.decode("ascii").split(",")]
        except UnicodeDecodeError:
            cols = None
        if line.startswith(b"t_us"):
            names = (cols or [""])[1:]
            sensor_col = bool(names) and names[0] == "sensor"
            names = names[1:] if sensor_col else names
            if cols and cols[0] == "t_us" and ",".join(["t_us", *names]) == BIOTAC_HEADER:
                typ, ncols, has_sensor = 0x01, len(cols), sensor_col
            elif (
                cols
                and cols[0] == "t_us"
                and names
                and all(c == f"taxel{k + 1}" for k, c in enumerate(names))
            ):
                typ, ncols, has_sensor = 0x03, len(cols), sensor_col
            else:
                bad += 1
            continue
        parts = line.split(b",")
        try:
            ints = [int(p) for p in parts]
        except ValueError:
            ints = None
        if typ is None or ints is None or len(parts) != ncols:
            bad += 1
            continue
        sensor = ints[1] if has_sensor else 0
        vals = ints[2:] if has_sensor else ints[1:]
        if ints[0] < 0 or not 0 <= sensor < 256 or any(v < 0 or v >= 65536 for v in vals):
            bad += 1
            continue
        out.append((typ, sensor, ints[0], tuple(vals)))
    return out, bad


@st.composite
def line_streams(draw) -> bytes:
    lines = []
    ncols = None
    for _ in range(draw(st.integers(0, 14))):
        what = draw(st.sampled_from(["row", "row", "row", "header", "junk", "blank"]))
        if what == "header" or (what == "row" and ncols is None and draw(st.booleans())):
            sensor = draw(st.booleans())
            kind = draw(st.sampled_from(["biotac", "cyskin", "bad"]))
            if kind == "biotac":
                cols = BIOTAC_HEADER.split(",")[1:]
            elif kind == "cyskin":
                cols = [f"taxel{k}" for k in range(1, draw(st.integers(1, 4)) + 1)]
            else:
                cols = draw(
                    st.sampled_from([[], ["taxel2"], ["sensor"], ["e1"], ["taxel1", "taxel3"]])
                )
            head = draw(st.sampled_from(["t_us", "t_us", "t_us ", "t_usx", "T_US"]))
            text = ",".join([head, *(["sensor"] if sensor else []), *cols])
            if draw(st.integers(0, 4)) == 0:  # column names are not case sensitive
                text = head + text[len(head) :].upper()
            lines.append(text.encode())
            ncols = 1 + sensor + len(cols)
        elif what == "row":
            n = (ncols or 3) + draw(st.sampled_from([0] * 8 + [-1, 1]))
            fields = [str(v) for v in draw(st.lists(st.integers(0, 65535), min_size=n, max_size=n))]
            if fields and draw(st.integers(0, 3)) == 0:  # one field out of range or not a number
                k = draw(st.integers(0, len(fields) - 1))
                fields[k] = draw(st.sampled_from(["-1", "65536", "256", "x", "", "1.5"]))
            lines.append((" ," if draw(st.booleans()) else ",").join(fields).encode())
        elif what == "junk":
            lines.append(draw(st.sampled_from([b"\xff\xfe", b"t_us\xff", b"hello", b"1;2;3"])))
        else:
            lines.append(b"   ")
    end = draw(st.sampled_from([b"\n", b"\r\n"]))
    text = end.join(lines)
    return text + end if draw(st.booleans()) else text


@settings(max_examples=100, deadline=None)
@given(text=line_streams(), cuts=st.lists(st.integers(1, 60), max_size=6))
def test_line_parser_matches_the_reference_on_any_stream(text, cuts):
    want, bad = reference_lines(text)
    p = tsf.LineParser()
    got = _feed(p, text, cuts)
    assert [(f.type, f.sensor, f.device_us, f.value) for f, _ in got] == want
    assert all(f.seq is None and f.payload == b"" for f, _ in got)
    assert p.stats.bad_lines == bad and p.stats.frames == len(want)
    assert p.stats.bytes == len(text) and p.stats.lost == 0
    types = [w[0] for w in want]
    assert p.stats.frames_by_type == {t: types.count(t) for t in set(types)}
    for f, call in got:
        assert f.host_ns == 1000 + call
    if want:
        assert p.clock.offset_ns == got[0][0].host_ns - 1000 * want[0][2]


def test_line_parser_header_sets_columns_and_csv_helpers_write_what_it_reads():
    p = tsf.LineParser()
    assert p.columns == []
    header = tsf.csv_header(tsf.CYSKIN, 2, with_sensor=True)
    assert header == "t_us,sensor,taxel1,taxel2"
    assert tsf.csv_header(tsf.BIOTAC, 0) == BIOTAC_HEADER
    assert tsf.csv_header(tsf.BIOTAC, 3, with_sensor=True) == BIOTAC_HEADER.replace(
        "t_us,", "t_us,sensor,"
    )
    assert tsf.csv_line(5, [1, 2]) == "5,1,2" and tsf.csv_line(5, [1, 2], sensor=3) == "5,3,1,2"
    (f,) = p.feed((header + "\n" + tsf.csv_line(9, [4, 5], sensor=3) + "\n").encode(), 7)
    assert p.columns == header.split(",")
    assert (f.sensor, f.device_us, f.value, f.host_ns) == (3, 9, (4, 5), 7)
    assert p.close(8) == []
    # a last line without a newline is parsed at close, stamped with close's time
    p.feed(b"10,0,1,1", 8)
    (g,) = p.close(9)
    assert (g.device_us, g.value, g.host_ns) == (10, (1, 1), 9)
    p.feed(b"11,0,2,2")
    (h,) = p.close()
    assert h.host_ns > 1_600_000_000 * 10**9


# -- payload codecs and their errors ----------------------------------------------------------
@pytest.mark.parametrize(
    ("typ", "payload", "message"),
    [
        (0x01, bytes(87), r"^BioTac payload has 87 bytes, expected 88$"),
        (0x02, bytes(89), r"^raw SPI payload has 89 bytes, expected 88$"),
        (
            0x02,
            b"\x01\x01" * 5 + b"\x01\x00" + b"\x01\x01" * 38,
            r"^parity error in raw SPI word 5 \(bytes 10, 11\)$",
        ),
        (0x03, b"\x02\x00\x00", r"^CySkin payload of 3 bytes does not match its taxel count$"),
        (0x03, b"", r"^CySkin payload of 0 bytes"),
        (0x10, b"\x01\x00", r"^displacement payload of 2 bytes does not match its count$"),
        (0x10, b"", r"^displacement payload of 0 bytes"),
        (0x20, b"\x05", r"^event payload without a known code \(1\.\.4\)$"),
        (0x20, b"", r"^event payload without a known code"),
        (0x20, b"\x01\xff", r"^event text is not UTF-8$"),
        (0x30, b"\x01\x00", r"^command payload without a request id and a known code$"),
        (0x30, b"\x01\x00\x01\xc3", r"^command text is not UTF-8$"),
        (0x31, b"\x01\x00\x07", r"^reply payload without a request id and a known code$"),
        (0x31, b"\x01\x00\x01\xff", r"^reply text is not UTF-8$"),
        (0x7E, b"", r"^unknown frame type 0x7e$"),
    ],
    ids=_id,
)
def test_a_payload_that_does_not_fit_says_what_is_wrong(typ, payload, message):
    assert reference_payload(typ, payload) is None
    with pytest.raises(tsf.MalformedPayload, match=message):
        tsf.decode_payload(typ, payload)


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        (b"\xaa\x55" + bytes(12), r"^not a TSF frame \(no AA 55 sync or too short\)$"),
        (frame_by_hand(1, 0, 0, 0, b"", ver=2), r"^unknown TSF version 2$"),
        (
            frame_by_hand(0x20, 0, 0, 0, b"\x01") + b"\x00",
            r"^length field 1 does not match a 17-byte frame$",
        ),
        (frame_by_hand(0x20, 0, 0, 0, b"\x01")[:-1] + b"\x00", r"^CRC mismatch$"),
    ],
    ids=_id,
)
def test_decode_says_what_is_wrong_with_a_frame(frame, message):
    with pytest.raises(ProtocolError, match=message):
        tsf.decode(frame)


def test_decode_accepts_exactly_the_longest_payload_and_keeps_its_fields():
    payload = bytes([1]) + b"a" * (tsf.MAX_PAYLOAD - 1)
    f = tsf.decode(frame_by_hand(0x20, 9, 7, 123, payload), host_ns=55)
    assert (f.type, f.sensor, f.seq, f.device_us, f.host_ns) == (0x20, 9, 7, 123, 55)
    assert f.payload == payload and f.value == (1, "a" * 1023)
    assert repr(f) == "Frame(event, sensor=9, seq=7, device_us=123)"
    assert repr(tsf.Frame(0x7F, 1, None, 0, 0, b"", None)).startswith(
        "Frame(0x7f, sensor=1, seq=None"
    )
    too_long = bytes([1]) + b"a" * tsf.MAX_PAYLOAD
    with pytest.raises(ValueError, match="1025 bytes exceeds 1024"):
        tsf.encode_frame(0x20, 0, 0, 0, too_long)
    body = bytes([1, 0x20, 0, 0, 0, 0, 0, 0, 0]) + struct.pack("<H", 1025) + too_long
    with pytest.raises(ProtocolError, match="length field 1025"):
        tsf.decode(b"\xaa\x55" + body + struct.pack("<H", crc_ccitt_false(body)))


def test_the_spi_lookup_table_matches_bit_arithmetic():
    # The table is built once per process; rebuild it so that its builder is what is checked.
    saved = list(tsf._SPI_TABLE)
    tsf._SPI_TABLE.clear()
    try:
        table = tsf._spi_table()
        assert table is tsf._SPI_TABLE and len(table) == 65536
        for w in range(0, 65536, 7):
            b0, b1 = w & 0xFF, w >> 8
            odd = bin(b0).count("1") % 2 == 1 and bin(b1).count("1") % 2 == 1
            assert table[w] == (((b0 >> 1) << 5) | (b1 >> 3) if odd else -1), w
        assert tsf._spi_table() is table and len(table) == 65536  # not rebuilt
    finally:
        tsf._SPI_TABLE[:] = saved


@settings(max_examples=30, deadline=None)
@given(st.lists(st.lists(st.integers(0, 4095), min_size=44, max_size=44), max_size=4))
def test_raw_spi_many_equals_the_per_frame_codec(rows):
    words = np.array(rows, np.int64).reshape(-1, 44)
    many = tsf.encode_raw_spi_many(words)
    assert many.dtype == np.uint8 and many.shape == (len(rows), 88)
    for r, row in enumerate(rows):
        wire = [w for pair in zip(row[:22], row[22:], strict=True) for w in pair]
        assert bytes(many[r]) == bytes(b for w in wire for b in spi_bytes(w))
    back, ok = tsf.decode_raw_spi_many(many.tolist())
    assert back.dtype == np.uint16 and back.shape == (len(rows), 44)
    assert back.tolist() == [list(r) for r in rows] and ok.tolist() == [True] * len(rows)
    if rows:
        bad = many.copy()
        bad[0, 3] ^= 0x10
        assert tsf.decode_raw_spi_many(bad)[1].tolist() == [False] + [True] * (len(rows) - 1)


@pytest.mark.parametrize(
    "words",
    [np.zeros(44), np.zeros((1, 43)), [[4096] + [0] * 43], [[-1] + [0] * 43]],
    ids=["1d", "43words", "4096", "negative"],
)
def test_raw_spi_encoders_refuse_what_the_wire_cannot_carry(words):
    with pytest.raises(ValueError):
        tsf.encode_raw_spi_many(words)
    if np.ndim(words) == 2 and np.shape(words)[1] == 44:
        with pytest.raises(ValueError, match="12-bit"):
            tsf.encode_raw_spi(np.asarray(words)[0])


def test_payload_encoders_lay_out_bytes_as_the_protocol_says():
    assert tsf.encode_event(3, "é") == b"\x03" + "é".encode()
    assert tsf.encode_command(0x1_0002, 1, "{}") == b"\x02\x00\x01{}"  # id wraps to u16
    assert tsf.encode_reply(0x1_0003, 2) == b"\x03\x00\x02"
    assert tsf.encode_displacement([1.5, -2]) == b"\x02" + struct.pack("<2f", 1.5, -2)
    assert tsf.encode_displacement(np.zeros((2, 2))) == b"\x04" + bytes(16)
    with pytest.raises(ValueError, match="255 displacement"):
        tsf.encode_displacement(np.zeros(256))
    assert tsf.encode_biotac(list(range(44))) == struct.pack("<44H", *range(44))
    for bad in ([0] * 43, [-1] + [0] * 43, [65536] + [0] * 43):
        with pytest.raises(ValueError, match=r"44 words in 0\.\.65535"):
            tsf.encode_biotac(bad)
    assert tsf.encode_biotac([65535] * 44) == b"\xff" * 88
    assert tsf.encode_raw_spi([4095] * 44) == bytes(b for _ in range(44) for b in spi_bytes(4095))
    with pytest.raises(ValueError, match="44 12-bit words"):
        tsf.encode_raw_spi([0] * 45)
    assert tsf.biotac_fields(list(range(44))) == {
        "electrodes": list(range(19)),
        "pdc": 19,
        "tac": 20,
        "tdc": 21,
        "pac": list(range(22, 44)),
    }


def test_clock_blocks_window_and_offset():
    c = tsf.ClockMap(window_s=2.4)
    assert c.n_blocks == 2 and c.block_ns == 10**9 and c.estimate_ns is None
    assert c.latch() is None and c.to_host(3) == 3000
    c.observe(0, 0)  # block [0, 1 s): d = 0
    c.observe(999_999_999, 0)  # still the first block
    c.observe(10**9 - 1, 10**6)  # d = -1, the same block's minimum
    assert c.estimate_ns == -1 and c.offset_ns == 0
    c.observe(10**9, 0)  # a new block starts exactly at its end
    c.observe(2 * 10**9, 0)
    c.observe(3 * 10**9, 0)  # the first block has left the 2-block window
    assert c.estimate_ns == 10**9
    assert c.latch() == 10**9 and c.to_host(2) == 2000 + 10**9
    assert tsf.ClockMap(window_s=0.2).n_blocks == 1
    e = tsf.ClockMap()
    e.observe(5, 0)
    e.observe(5, 0)  # equal differences keep the minimum
    assert e.estimate_ns == 5


def test_encoder_defaults_and_the_largest_counts():
    assert tsf.encode_event(3) == b"\x03"
    assert tsf.encode_command(1, 2) == b"\x01\x00\x02"
    assert tsf.encode_reply(1, 0) == b"\x01\x00\x00"
    assert tsf.decode(tsf.encode_frame(tsf.EVENT, 0, 0, 0, b"\x01")).host_ns == 0
    full = tsf.encode_displacement(np.zeros(255))  # the u8 count holds 255
    assert full[0] == 255 and len(full) == 1 + 4 * 255
    with pytest.raises(ValueError, match=r"^expected at most 255 displacement values$"):
        tsf.encode_displacement(np.zeros(256))


def test_raw_spi_many_takes_any_numeric_array_and_says_what_it_refuses():
    rows = np.arange(88).reshape(2, 44) * 40
    want = tsf.encode_raw_spi_many(rows.tolist())
    assert np.array_equal(tsf.encode_raw_spi_many(rows.astype(float)), want)  # 0.0 .. 3480.0
    assert np.array_equal(tsf.encode_raw_spi_many(rows.astype(np.uint16)), want)
    with pytest.raises(ValueError, match=r"^expected \(F, 44\) words, got shape \(44,\)$"):
        tsf.encode_raw_spi_many(np.zeros(44))
    with pytest.raises(ValueError, match=r"^raw SPI words must be 12-bit \(0\.\.4095\)$"):
        tsf.encode_raw_spi_many([[4096] + [0] * 43])


def test_a_frame_carries_exactly_the_largest_payload():
    payload = bytes([1]) + b"b" * (tsf.MAX_PAYLOAD - 1)
    frame = tsf.encode_frame(tsf.EVENT, 2, 3, 4, payload)
    assert frame == frame_by_hand(tsf.EVENT, 2, 3, 4, payload)
    assert tsf.decode(frame).value == (1, "b" * 1023)


def test_line_values_out_of_range_are_bad_lines_and_feed_stamps_now():
    p = tsf.LineParser()
    text = tsf.csv_header(tsf.CYSKIN, 2) + "\n5,1,65536\n6,-1,2\n-7,1,2\n8,65535,0\n"
    (f,) = p.feed(text.encode())
    assert f.value == (65535, 0) and p.stats.bad_lines == 3
    assert f.host_ns > 1_600_000_000 * 10**9  # no time given: the time of receipt
