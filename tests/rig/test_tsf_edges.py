"""TSF edges a mutation sample found unpinned: the BioTac SP frame's count limits and the
messages that name them, and a parser that never received a byte."""

from __future__ import annotations

import pytest

from tacticli.rig import tsf


@pytest.mark.parametrize("channel", ["electrodes", "pac"])
def test_an_sp_frame_counts_at_most_255_of_a_channel_in_its_one_byte(channel):
    # 255 fit the u8 count; 256 is refused by the count check itself, naming the limit
    ok = tsf.encode_biotac_sp({channel: [1] * 255})
    assert ok[:2] == (bytes([255, 0]) if channel == "electrodes" else bytes([0, 255]))
    assert tsf.decode_biotac_sp(ok)[channel] == (1,) * 255
    with pytest.raises(ValueError, match="at most 255 electrodes and PAC samples"):
        tsf.encode_biotac_sp({channel: [1] * 256})


def test_an_sp_payload_of_only_its_header_is_malformed_by_its_counts():
    # three bytes are a header: the payload is refused for holding no word, not for lacking one
    with pytest.raises(tsf.MalformedPayload, match="does not match its counts"):
        tsf.decode_biotac_sp(b"\x00\x00\x00")
    for short in (b"", b"\x01", b"\x01\x00"):
        with pytest.raises(tsf.MalformedPayload, match="has no channel header"):
            tsf.decode_biotac_sp(short)


def test_a_parser_closed_before_any_byte_returns_nothing():
    # a port opened and closed at once (the rig never answered)
    p = tsf.FrameParser()
    assert p.pending == 0 and p.close(host_ns=1) == [] and p.stats.frames == 0
    p = tsf.LineParser()
    assert p.close(host_ns=1) == []
