"""The BioTac SP frame (type 0x04, docs/tsf-biotac-sp.md) against a layout packed by hand."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tacticli.rig import tsf
from tests.rig.test_tsf import frame_by_hand

WORD = st.integers(0, 0xFFFF)


def sp_by_hand(
    electrodes: list[int], pdc: int | None, tac: int | None, tdc: int | None, pac: list[int]
) -> bytes:
    """u8 E, u8 P, u8 mask (bit 0 PDC, 1 TAC, 2 TDC), then E + scalars + P words, little-endian."""
    scalars = [v for v in (pdc, tac, tdc) if v is not None]
    mask = (pdc is not None) | (tac is not None) << 1 | (tdc is not None) << 2
    words = [*electrodes, *scalars, *pac]
    return bytes([len(electrodes), len(pac), mask]) + struct.pack(f"<{len(words)}H", *words)


@st.composite
def sp_frames(draw):
    e = draw(st.lists(WORD, max_size=30))
    pdc, tac, tdc = (draw(st.none() | WORD) for _ in range(3))
    pac = draw(st.lists(WORD, max_size=24))
    if not e and not pac and pdc is tac is tdc is None:
        e = [draw(WORD)]
    return e, pdc, tac, tdc, pac


@settings(max_examples=60, deadline=None)
@given(sp_frames(), st.integers(0, 255), st.integers(0, 0xFFFF))
def test_sp_frame_round_trips_against_the_hand_packed_layout(frame, sensor, seq):
    e, pdc, tac, tdc, pac = frame
    fields = {
        k: v
        for k, v in (("electrodes", e), ("pdc", pdc), ("tac", tac), ("tdc", tdc), ("pac", pac))
        if v is not None and (not isinstance(v, list) or v)
    }
    want = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    payload = sp_by_hand(e, pdc, tac, tdc, pac)
    assert tsf.encode_biotac_sp(fields) == payload
    assert tsf.decode_biotac_sp(payload) == want
    # the vectorised encoder gives the same bytes, frame by frame
    many = {k: np.asarray([v, v]) for k, v in fields.items()}
    assert tsf.encode_biotac_sp_many(many) == [payload, payload]
    # and the stream parser hands it over as the channels present, nothing else
    wire = frame_by_hand(tsf.BIOTAC_SP, sensor, seq, 1234, payload)
    assert tsf.encode_frame(tsf.BIOTAC_SP, sensor, seq, 1234, payload) == wire
    parser = tsf.FrameParser()
    (got,) = parser.feed(wire, 0)
    assert (got.type, got.sensor, got.seq, got.value) == (tsf.BIOTAC_SP, sensor, seq, want)
    assert parser.stats.malformed == parser.stats.skipped_bytes == 0


GOOD = sp_by_hand(list(range(24)), 100, None, None, [1, 2])


@pytest.mark.parametrize(
    "payload",
    [
        b"",  # no header
        b"\x18\x02",  # header cut short
        b"\x00\x00\x00",  # no channel at all
        GOOD[:-1],  # one byte short of its counts
        GOOD + b"\0\0",  # one word too many
        bytes([24, 2, 0b1000]) + GOOD[3:],  # a reserved mask bit
        bytes([24, 2, 0b011]) + GOOD[3:],  # mask says two scalars, one was sent
        bytes([25, 2, 0b001]) + GOOD[3:],  # one electrode more than sent
    ],
)
def test_malformed_sp_frames_are_counted_and_the_stream_goes_on(payload):
    parser = tsf.FrameParser()
    frames = [
        tsf.encode_frame(tsf.BIOTAC_SP, 0, 0, 0, GOOD),
        tsf.encode_frame(tsf.BIOTAC_SP, 0, 1, 10_000, payload),
        tsf.encode_frame(tsf.BIOTAC_SP, 0, 2, 20_000, GOOD),
    ]
    got = parser.feed(b"".join(frames), 0) + parser.close(0)
    assert [f.seq for f in got] == [0, 2]
    assert all(f.value == tsf.decode_biotac_sp(GOOD) for f in got)
    assert parser.stats.malformed == 1 and parser.stats.lost == 0
    assert parser.stats.skipped_bytes == 0  # an intact frame: not junk, only not decodable
    with pytest.raises(tsf.MalformedPayload):
        tsf.decode_payload(tsf.BIOTAC_SP, payload)


@pytest.mark.parametrize(
    "fields",
    [
        {},
        {"electrodes": list(range(256))},
        {"electrodes": [70000]},
        {"pdc": [1, 2]},
        {"pac": [-1]},
        {"pdc": 1, "thermal": 3},
        {"electrodes": [0] * 255, "pdc": 0, "pac": [0] * 255},  # 511 words: over 1024 bytes
    ],
)
def test_sp_encoder_refuses_what_the_frame_cannot_carry(fields):
    with pytest.raises(ValueError):
        tsf.encode_biotac_sp(fields)


def test_the_largest_sp_frame_fits_the_payload_limit():
    fields = {"electrodes": [7] * 255, "pdc": 1, "tac": 2, "tdc": 3, "pac": [9] * 252}
    payload = tsf.encode_biotac_sp(fields)
    assert len(payload) == 3 + 2 * tsf.SP_MAX_WORDS <= tsf.MAX_PAYLOAD
    assert tsf.decode(tsf.encode_frame(tsf.BIOTAC_SP, 0, 0, 0, payload)).value["pac"] == (9,) * 252
