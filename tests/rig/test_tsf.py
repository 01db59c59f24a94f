"""The TSF codec and stream parsers, checked against independent bit-level implementations."""

from __future__ import annotations

import itertools
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tacticli.errors import ProtocolError
from tacticli.rig import tsf


def crc_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE, bit by bit (poly 0x1021, init 0xFFFF, no reflection, no xor-out)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def spi_bytes(word: int) -> tuple[int, int]:
    """One 12-bit word as the BioTac sends it: 7 + 5 data bits, odd parity in bit 0 of each byte."""

    def with_parity(data_bits: int) -> int:
        b = data_bits << 1
        ones = sum((b >> k) & 1 for k in range(8))
        return b | (0 if ones % 2 else 1)

    return with_parity(word >> 5), with_parity((word & 0x1F) << 2)


def frame_by_hand(typ: int, sensor: int, seq: int, dev: int, payload: bytes, ver: int = 1) -> bytes:
    body = bytes([ver, typ, sensor]) + struct.pack("<HIH", seq, dev, len(payload)) + payload
    return b"\xaa\x55" + body + struct.pack("<H", crc_ccitt_false(body))


def test_crc_check_value_and_layout():
    assert crc_ccitt_false(b"123456789") == 0x29B1  # the catalogued check value
    payload = bytes(range(88))
    f = tsf.encode_frame(0x01, 3, 0x1234, 0xDEADBEEF, payload)
    assert f == frame_by_hand(0x01, 3, 0x1234, 0xDEADBEEF, payload)
    assert f[:2] == b"\xaa\x55" and f[2] == 1 and f[3] == 1 and f[4] == 3
    assert f[5:7] == b"\x34\x12" and f[7:11] == b"\xef\xbe\xad\xde" and f[11:13] == b"\x58\x00"


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(0, 4095), min_size=44, max_size=44))
def test_raw_spi_matches_bitwise_reference(words):
    payload = tsf.encode_raw_spi(words)
    # Independent: interleave E1, PAC1, E2, PAC2, ... and pack each word by hand.
    wire = [w for pair in zip(words[:22], words[22:], strict=True) for w in pair]
    by_hand = bytes(b for w in wire for b in spi_bytes(w))
    assert payload == by_hand  # the unused bits 2..1 of the second byte are sent as 0
    for i, byte in enumerate(payload):
        assert bin(byte).count("1") % 2 == 1, f"byte {i} lacks odd parity"
        b0, b1 = payload[i - i % 2], payload[i - i % 2 + 1]
        assert (b0 >> 1) * 32 + (b1 >> 3) == wire[i // 2]
    assert tsf.decode_raw_spi(payload) == tuple(words)
    decoded, ok = tsf.decode_raw_spi_many(np.frombuffer(payload * 3, np.uint8).reshape(3, 88))
    assert ok.all() and (decoded == np.array(words)).all()


def test_raw_spi_parity_error_on_every_single_bit_flip():
    words = list(range(0, 4096, 94))[:44]
    payload = bytearray(tsf.encode_raw_spi(words))
    for bit in range(len(payload) * 8):
        bad = bytearray(payload)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(tsf.MalformedPayload, match="parity"):
            tsf.decode_raw_spi(bytes(bad))
        _, ok = tsf.decode_raw_spi_many(np.frombuffer(bytes(bad), np.uint8))
        assert not ok[0]


def test_raw_spi_through_the_parser_counts_parity_errors_as_malformed():
    words = [(7 * i) % 4096 for i in range(44)]
    good = tsf.encode_raw_spi(words)
    bad = bytearray(good)
    bad[10] ^= 0x80  # parity now even; the frame CRC is recomputed, so only parity catches it
    stream = (
        tsf.encode_frame(tsf.BIOTAC_RAW_SPI, 0, 0, 0, good)
        + tsf.encode_frame(tsf.BIOTAC_RAW_SPI, 0, 1, 10, bytes(bad))
        + tsf.encode_frame(tsf.BIOTAC_RAW_SPI, 0, 2, 20, good)
    )
    p = tsf.FrameParser()
    frames = p.feed(stream, 0)
    assert [f.seq for f in frames] == [0, 2]
    assert all(f.value == tuple(words) for f in frames)
    assert p.stats.malformed == 1 and p.stats.lost == 0 and p.stats.skipped_bytes == 0


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.integers(0, 65535), min_size=0, max_size=255),
    st.lists(st.floats(width=32, allow_nan=False), min_size=0, max_size=20),
    st.text(max_size=40),
)
def test_payload_roundtrips(taxels, disp, text):
    assert tsf.decode_payload(tsf.CYSKIN, tsf.encode_cyskin(taxels)) == tuple(taxels)
    assert tsf.decode_payload(tsf.DISPLACEMENT, tsf.encode_displacement(disp)) == tuple(disp)
    assert tsf.decode_payload(tsf.EVENT, tsf.encode_event(3, text)) == (3, text)
    words = [(v * 31) % 65536 for v in range(44)]
    assert tsf.decode_payload(tsf.BIOTAC, tsf.encode_biotac(words)) == tuple(words)


@pytest.mark.parametrize(
    ("typ", "payload"),
    [
        (tsf.BIOTAC, bytes(86)),
        (tsf.CYSKIN, bytes([7]) + bytes(12)),
        (tsf.CYSKIN, b""),
        (tsf.DISPLACEMENT, bytes([3]) + bytes(8)),
        (tsf.EVENT, bytes([9]) + b"x"),
        (tsf.EVENT, bytes([1]) + b"\xff\xfe"),
        (tsf.BIOTAC_RAW_SPI, bytes(88)),  # all-zero bytes have even parity
    ],
)
def test_malformed_payloads_are_counted_and_skipped(typ, payload):
    ok = tsf.encode_frame(tsf.CYSKIN, 0, 0, 0, tsf.encode_cyskin([1, 2, 3]))
    mid = tsf.encode_frame(typ, 1, 0, 5, payload)
    after = tsf.encode_frame(tsf.CYSKIN, 0, 1, 10, tsf.encode_cyskin([4, 5, 6]))
    p = tsf.FrameParser()
    frames = p.feed(ok + mid + after, 0)
    assert [f.value for f in frames] == [(1, 2, 3), (4, 5, 6)]
    assert p.stats.malformed == 1 and p.stats.skipped_bytes == 0 and p.stats.lost == 0
    with pytest.raises(tsf.MalformedPayload):
        tsf.decode(mid)


def test_decode_one_frame_and_its_errors():
    f = tsf.encode_frame(tsf.EVENT, 2, 9, 1234, tsf.encode_event(1, "contact"))
    fr = tsf.decode(f)
    assert (fr.type, fr.sensor, fr.seq, fr.device_us, fr.value) == (
        0x20,
        2,
        9,
        1234,
        (1, "contact"),
    )
    bad = bytearray(f)
    bad[-1] ^= 1
    with pytest.raises(ProtocolError, match="CRC"):
        tsf.decode(bytes(bad))
    with pytest.raises(ProtocolError, match="version"):
        tsf.decode(frame_by_hand(0x20, 0, 0, 0, b"\x01", ver=2))
    with pytest.raises(ValueError):
        tsf.encode_frame(0x03, 0, 0, 0, bytes(1025))


def _frames(n: int, seed: int = 0) -> tuple[list[bytes], list[tuple[int, ...]]]:
    rng = np.random.default_rng(seed)
    words = rng.integers(0, 4096, (n, 44))
    enc = [
        tsf.encode_frame(tsf.BIOTAC, i % 3, i // 3, 1000 * i, tsf.encode_biotac(w))
        for i, w in enumerate(words)
    ]
    return enc, [tuple(w) for w in words.tolist()]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(1, 400), min_size=1, max_size=60))
def test_any_chunking_gives_the_same_frames(cuts):
    enc, values = _frames(40)
    data = b"".join(enc)
    p = tsf.FrameParser()
    got = []
    pos = 0
    for c in cuts:
        got += p.feed(data[pos : pos + c], 0)
        pos += c
    got += p.feed(data[pos:], 0) + p.close(0)
    assert [f.value for f in got] == values
    assert p.stats.skipped_bytes == 0 and p.stats.lost == 0 and p.stats.errors == 0


def test_resync_after_junk_bad_crc_unknown_version_and_long_length():
    enc, values = _frames(7)
    bad_crc = bytearray(enc[3])  # sensor 0, seq 1
    bad_crc[20] ^= 0x04
    bad_ver = frame_by_hand(0x01, 1, 0, 0, bytes(88), ver=7)
    too_long = b"\xaa\x55\x01\x01\x00\x00\x00\x00\x00\x00\x00" + struct.pack("<H", 1025)
    junk = b"\x00\xaa\x13\xaa"  # includes lone sync halves
    stream = enc[0] + junk + bytes(bad_crc) + bad_ver + enc[1] + enc[2] + too_long
    stream += enc[4] + enc[5] + enc[6]
    p = tsf.FrameParser()
    got = p.feed(stream, 0) + p.close(0)
    kept = (0, 1, 2, 4, 5, 6)
    assert [f.value for f in got] == [values[i] for i in kept]
    st_ = p.stats
    assert st_.bad_crc == 1 and st_.bad_version == 1 and st_.bad_length == 1
    assert st_.skipped_bytes == len(junk) + len(bad_crc) + len(bad_ver) + len(too_long)
    assert st_.skipped_bytes + sum(len(enc[i]) for i in kept) == st_.bytes
    assert st_.lost == 1 and st_.lost_by_stream == {(tsf.BIOTAC, 0): 1}


def test_a_wrong_length_field_does_not_hide_the_frames_behind_it():
    enc, values = _frames(4)
    # A header claiming 1000 bytes swallows the following frames until the data runs out.
    liar = b"\xaa\x55\x01\x01\x00\x00\x00\x00\x00\x00\x00" + struct.pack("<H", 1000)
    p = tsf.FrameParser()
    got = p.feed(liar + b"".join(enc), 0)
    assert got == []  # still waiting for 1000 bytes
    got += p.close(0)
    assert [f.value for f in got] == values
    assert p.stats.skipped_bytes == len(liar)


def test_sequence_gaps_and_wrap_around():
    seqs = [65533, 65534, 65535, 0, 1, 4, 5, 65535, 2]
    data = b"".join(
        tsf.encode_frame(tsf.CYSKIN, 0, s, 100 * i, tsf.encode_cyskin([i]))
        for i, s in enumerate(seqs)
    )
    # another stream interleaved with its own numbering
    data += b"".join(
        tsf.encode_frame(tsf.CYSKIN, 1, s, 0, tsf.encode_cyskin([0])) for s in (10, 12)
    )
    p = tsf.FrameParser()
    p.feed(data, 0)
    # gaps: 1->4 loses 2; 5->65535 is a step back (reset); 65535->2 across the wrap loses 2 (0, 1)
    assert p.stats.lost_by_stream == {(tsf.CYSKIN, 0): 4, (tsf.CYSKIN, 1): 1}
    assert p.stats.lost == 5 and p.stats.seq_resets == 1


def test_device_time_unwraps_and_tolerates_small_steps_back():
    raw = [2**32 - 3000, 2**32 - 1000, 500, 300, 2500, 2**31 + 10, 5, 7]
    # unwrap by hand: cumulative signed differences modulo 2**32
    expect = [raw[0]]
    for a, b in itertools.pairwise(raw):
        d = (b - a) % 2**32
        expect.append(expect[-1] + (d if d < 2**31 else d - 2**32))
    data = b"".join(tsf.encode_frame(tsf.EVENT, 0, i, r, b"\x03") for i, r in enumerate(raw))
    got = tsf.FrameParser().feed(data, 0)
    assert [f.device_us for f in got] == expect
    assert expect[2] == 2**32 + 500 and expect[3] == 2**32 + 300 and expect[-1] == 2**33 + 7


def test_clock_offset_is_the_min_latency_and_follows_drift():
    rng = np.random.default_rng(4)
    clock = tsf.ClockMap(window_s=3)
    offset = 7_000_000_000
    dev_us = np.arange(0, 20_000_000, 10_000)  # 20 s at 100 Hz
    latency = rng.exponential(2_000_000, len(dev_us)).astype(np.int64) + 300_000
    host = dev_us * 1000 + offset + latency
    for h, d in zip(host.tolist(), dev_us.tolist(), strict=True):
        clock.observe(h, d)
    # The estimate is the smallest host-device difference of the last ~3 one-second blocks.
    recent = host - dev_us * 1000
    in_window = recent[host >= host[-1] - 4_000_000_000]
    assert in_window.min() <= clock.estimate_ns <= recent[host >= host[-1] - 3_000_000_000].min()
    assert clock.offset_ns == recent[0]  # latched on the first frame until asked
    clock.latch()
    assert clock.to_host(1_000) == 1_000_000 + clock.estimate_ns
    assert abs(clock.offset_ns - (offset + 300_000)) < 1_000_000


def test_line_mode_header_bad_lines_and_sensor_column():
    header = tsf.csv_header(tsf.BIOTAC, 44)
    assert header.startswith("t_us,e1,") and header.endswith(",pac22")
    rows = [tuple(range(i, i + 44)) for i in range(3)]
    text = "garbage before header\n" + header + "\r\n"
    text += tsf.csv_line(100, rows[0]) + "\n"
    text += "1,2,3\n"  # too few fields
    text += tsf.csv_line(200, rows[1]).replace(",5,", ",x,") + "\n"  # not a number
    text += "\n" + tsf.csv_line(300, rows[2]) + "\n"
    text += tsf.csv_header(tsf.CYSKIN, 3, with_sensor=True) + "\n" + "400,2,7,8,9\n" + "500,1,1,1,1"
    p = tsf.LineParser()
    data = text.encode()
    got = p.feed(data[:57], 1) + p.feed(data[57:], 1) + p.close(1)
    assert [(f.type, f.sensor, f.device_us, f.value) for f in got] == [
        (tsf.BIOTAC, 0, 100, rows[0]),
        (tsf.BIOTAC, 0, 300, rows[2]),
        (tsf.CYSKIN, 2, 400, (7, 8, 9)),
        (tsf.CYSKIN, 1, 500, (1, 1, 1)),
    ]
    assert p.stats.bad_lines == 3 and p.stats.frames == 4


@settings(max_examples=50, deadline=None)
@given(
    rid=st.integers(0, 65535),
    code=st.sampled_from(tsf.COMMAND_CODES),
    status=st.sampled_from(tsf.REPLY_STATUSES),
    text=st.text(max_size=200),
)
def test_commands_and_replies_round_trip_through_the_parser(rid, code, status, text):
    cmd = struct.pack("<HB", rid, code) + text.encode()  # PROTOCOL.md's layout, by hand
    assert tsf.encode_command(rid, code, text) == cmd
    rep = struct.pack("<HB", rid, status) + text.encode()
    assert tsf.encode_reply(rid, status, text) == rep
    wire = tsf.encode_frame(tsf.COMMAND, 0, 1, 5, cmd) + tsf.encode_frame(tsf.REPLY, 0, 1, 6, rep)
    p = tsf.FrameParser()
    a, b = p.feed(wire)
    assert (a.type, a.value) == (tsf.COMMAND, (rid, code, text))
    assert (b.type, b.value) == (tsf.REPLY, (rid, status, text))


@pytest.mark.parametrize(
    ("typ", "payload"),
    [
        (0x30, b"\x01\x00"),  # no code
        (0x30, b"\x01\x00\x09{}"),  # unknown command code
        (0x31, b"\x01\x00\x04"),  # unknown status
        (0x31, b"\x01\x00\x01\xff"),  # text not UTF-8
    ],
)
def test_malformed_commands_and_replies_are_counted_and_skipped(typ, payload):
    p = tsf.FrameParser()
    ok = tsf.encode_frame(tsf.REPLY, 0, 0, 0, tsf.encode_reply(7, tsf.DONE, "{}"))
    frames = p.feed(tsf.encode_frame(typ, 0, 0, 0, payload) + ok)
    assert [f.value for f in frames] == [(7, tsf.DONE, "{}")]
    assert p.stats.malformed == 1
