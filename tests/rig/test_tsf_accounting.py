"""Byte accounting and input checks of the TSF codec that mutation testing found unpinned
(issue 19 part 6; ``bash tests/mutation.sh tacticli/rig/tsf.py``)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tacticli.rig import tsf


@settings(max_examples=40, deadline=None)
@given(
    junk=st.lists(st.binary(max_size=40).map(lambda b: b.replace(b"\xaa", b"\x00")), max_size=6),
    cut=st.integers(1, 64),
)
def test_every_byte_is_in_a_frame_or_counted_as_skipped(junk, cut):
    frames = [
        tsf.encode_frame(tsf.CYSKIN, 0, i, 1000 * i, tsf.encode_cyskin([i, 2 * i, 65535]))
        for i in range(len(junk) + 1)
    ]
    stream = frames[0] + b"".join(j + f for j, f in zip(junk, frames[1:], strict=True))
    parser = tsf.FrameParser()
    got = []
    for k in range(0, len(stream), cut):  # fed in arbitrary pieces
        got += parser.feed(stream[k : k + cut], host_ns=0)
    got += parser.close(host_ns=0)
    assert [f.seq for f in got] == list(range(len(frames)))
    assert [list(f.value) for f in got] == [[i, 2 * i, 65535] for i in range(len(frames))]
    assert parser.stats.skipped_bytes == sum(map(len, junk))


@pytest.mark.parametrize(
    "taxels",
    [np.zeros((2, 2)), list(range(256)), [-1, 0], [0, 65536]],
    ids=["2d", "256", "negative", "65536"],
)
def test_cyskin_values_outside_the_format_are_refused(taxels):
    with pytest.raises(ValueError, match=r"255 taxel values in 0\.\.65535"):
        tsf.encode_cyskin(taxels)


def test_cyskin_edge_values_are_accepted():
    assert tsf.encode_cyskin(list(range(255)))[0] == 255
    assert tsf.encode_cyskin([0, 65535]) == b"\x02\x00\x00\xff\xff"


@pytest.mark.parametrize("bad", [b"", b"\xaa\x55\x01", b"\x55\xaa" + bytes(20)])
def test_decode_refuses_short_frames_and_a_wrong_sync(bad):
    with pytest.raises(tsf.ProtocolError):
        tsf.decode(bad)
