"""fastdecode on frames tacticli's writer never makes but protobuf accepts (another tool's
encoder, a field split in two, unpacked repeats, unknown fields, a string in some frames only):
the reader gives exactly what protobuf parses frame by frame, and the array path steps aside
where its fixed layout does not hold."""

from __future__ import annotations

import numpy as np
import pytest

from tacticli.store import fastdecode, reader, schemas

N = 80  # above fastdecode.MIN_FRAMES


def _varint(v: int) -> bytes:
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _key(field: int, wire: int) -> bytes:
    return _varint(field << 3 | wire)


def _packed(field: int, values) -> bytes:
    body = b"".join(_varint(int(v)) for v in values)
    return _key(field, 2) + _varint(len(body)) + body


def _biotac(i: int, rng: np.random.Generator, how: str) -> bytes:
    if how == "empty":  # every value 0 and no trial id: proto3 writes nothing at all
        return b""
    e = rng.integers(128, 4096, 19)
    pac = rng.integers(128, 4096, 22)
    pdc, tac, tdc = (int(x) for x in rng.integers(128, 4096, 3))
    tid = _key(1, 2) + _varint(3) + b"t-1"
    if how == "string_in_some" and i % 2:
        tid = b""
    head = tid + _key(2, 0) + _varint(1000 + i)
    if how == "split":  # electrodes in two packed runs: protobuf concatenates them
        elec = _packed(4, e[:10]) + _packed(4, e[10:])
    elif how == "unpacked":  # each electrode its own varint field (valid for a repeated field)
        elec = b"".join(_key(4, 0) + _varint(int(v)) for v in e)
    else:
        elec = _packed(4, e)
    extra = b""
    if how == "unknown_field":
        extra = _key(15, 0) + _varint(7)
    scal = _key(5, 0) + _varint(pdc) + _key(6, 0) + _varint(tac) + _key(7, 0) + _varint(tdc)
    if how == "wrong_wire":  # pdc as bytes: protobuf keeps it as an unknown field, pdc is 0
        scal = _key(5, 2) + _varint(2) + b"\x01\x02" + scal[len(_key(5, 0) + _varint(pdc)) :]
    if how == "overlong" and i == 5:  # a 10-byte varint for device_time_us
        head = tid + _key(2, 0) + b"\x81" * 9 + b"\x00"
    return head + elec + scal + _packed(8, pac) + extra


def _rows(payloads: list[bytes]) -> reader._Rows:
    rows = reader._Rows()
    for i, p in enumerate(payloads):
        rows.append((10 * i, 10 * i + 1, p))
    return rows


def _protobuf(payloads: list[bytes]) -> dict[str, np.ndarray]:
    msgs = [schemas.MESSAGE_CLASSES["tacticli.BioTacFrame"].FromString(p) for p in payloads]
    return {
        "electrodes": np.array([list(m.electrodes) for m in msgs], np.uint16),
        "pdc": np.array([m.pdc for m in msgs], np.uint16),
        "tac": np.array([m.tac for m in msgs], np.uint16),
        "tdc": np.array([m.tdc for m in msgs], np.uint16),
        "pac": np.array([list(m.pac) for m in msgs], np.uint16),
    }


@pytest.mark.parametrize(
    "how, array_path",
    [
        ("plain", True),
        ("split", False),  # a field twice in a frame
        ("unpacked", False),  # the wrong wire type for a packed field
        ("unknown_field", False),
        ("wrong_wire", False),  # the wrong wire type for a scalar
        ("string_in_some", False),  # trial_id in every other frame only
        ("overlong", False),  # a varint longer than 9 bytes
        ("empty", False),
    ],
)
def test_frames_of_another_encoder_decode_as_protobuf_parses_them(how, array_path):
    rng = np.random.default_rng(3)
    payloads = [_biotac(i, rng, how) for i in range(N)]
    want = _protobuf(payloads)
    wanted = {k: (w, np.uint16) for k, w in reader._BIOTAC_SHAPE.items()}
    fast = fastdecode.decode("tacticli.BioTacFrame", _rows(payloads), wanted)
    assert (fast is not None) == array_path
    s = reader.decode_stream("tacticli.BioTacFrame", _rows(payloads))
    assert set(s.fields) == set(want)
    for k, v in want.items():
        assert s.fields[k].dtype == v.dtype and s.fields[k].shape == v.shape, k
        np.testing.assert_array_equal(s.fields[k], v, err_msg=k)
    np.testing.assert_array_equal(s.t_ns, 10 * np.arange(N))
    np.testing.assert_array_equal(s.device_t_ns, 10 * np.arange(N) + 1)


def test_too_few_frames_or_an_unknown_schema_step_aside():
    rng = np.random.default_rng(0)
    payloads = [_biotac(i, rng, "plain") for i in range(N)]
    wanted = {"pdc": (None, np.uint16)}
    few = fastdecode.MIN_FRAMES - 1
    assert fastdecode.decode("tacticli.BioTacFrame", _rows(payloads[:few]), wanted) is None
    assert fastdecode.decode("tacticli.Other", _rows(payloads), wanted) is None
    got = fastdecode.decode("tacticli.BioTacFrame", _rows(payloads[: few + 1]), wanted)
    assert got is not None
    np.testing.assert_array_equal(got[0]["pdc"], _protobuf(payloads[: few + 1])["pdc"])
    assert got[1] == {"trial_id": b"t-1"}  # the first frame's strings


def _cyskin(i: int, taxels) -> bytes:
    body = b"".join(_varint(((v << 1) ^ (v >> 63)) & (2**64 - 1)) for v in taxels)  # zigzag
    return _key(1, 2) + _varint(1) + b"c" + _key(3, 0) + _varint(0) + _key(4, 2) + \
        _varint(len(body)) + body  # fmt: skip


def test_zigzag_taxels_decode_as_protobuf_and_values_past_32_bits_step_aside():
    rng = np.random.default_rng(1)
    # 4-byte varints in most frames (one layout); the extremes in frame 0 (a group of its own)
    vals = rng.integers(2**20, 2**27, (N, 7)) * rng.choice([-1, 1], (N, 7))
    vals[0, :3] = [-(2**31), 2**31 - 1, 0]
    payloads = [_cyskin(i, row.tolist()) for i, row in enumerate(vals)]
    s = reader.decode_stream("tacticli.CySkinFrame", _rows(payloads))
    assert s.fields["taxels"].dtype == np.int32
    np.testing.assert_array_equal(s.fields["taxels"], vals)
    wanted = {"taxels": (0, np.int32)}
    assert fastdecode.decode("tacticli.CySkinFrame", _rows(payloads), wanted) is not None
    # a sint64-sized value in one frame: the array path steps aside (protobuf's rules apply)
    big = list(payloads)
    big[7] = _cyskin(7, [2**40, *vals[7, 1:].tolist()])
    assert fastdecode.decode("tacticli.CySkinFrame", _rows(big), wanted) is None


def test_the_first_frame_s_unit_is_read_whatever_the_order_of_its_layout_group():
    # device times alternate between one- and two-byte varints: two layouts interleaved, and
    # the unit is taken from frame 0 (not from whichever frame heads its group)
    payloads = [
        schemas.Displacement(
            trial_id="t", device_time_us=5 if i % 2 else 500, values=[i, -i], unit="cm"
        ).SerializeToString()
        for i in range(N)
    ]
    wanted = {"values": (0, np.float64), "effort": (0, np.float64)}
    got = fastdecode.decode("tacticli.Displacement", _rows(payloads), wanted)
    assert got is not None and got[1]["unit"] == b"cm"
    s = reader.decode_stream("tacticli.Displacement", _rows(payloads))
    assert set(s.fields) == {"disp_cm"}
    np.testing.assert_array_equal(s.fields["disp_cm"], np.stack([np.arange(N), -np.arange(N)], 1))


def _layouts(k: int) -> list[bytes]:
    """N BioTac frames in ``k`` layouts: in layout g the first g electrodes take two bytes."""
    rng = np.random.default_rng(k)
    out = []
    for i in range(N):
        g = i % k
        e = np.concatenate([rng.integers(128, 4096, g), rng.integers(0, 128, 19 - g)])
        out.append(
            schemas.BioTacFrame(
                trial_id="t", electrodes=e.tolist(), pdc=200, tac=300, tdc=400, pac=[129] * 22
            ).SerializeToString()
        )
    return out


def test_up_to_sixteen_layouts_take_the_array_path():
    wanted = {k: (w, np.uint16) for k, w in reader._BIOTAC_SHAPE.items()}
    for k, array_path in ((16, True), (17, False)):
        payloads = _layouts(k)
        assert len({len(p) for p in payloads}) == k
        got = fastdecode.decode("tacticli.BioTacFrame", _rows(payloads), wanted)
        assert (got is not None) == array_path
        s = reader.decode_stream("tacticli.BioTacFrame", _rows(payloads))
        for f, v in _protobuf(payloads).items():
            np.testing.assert_array_equal(s.fields[f], v)


def test_a_count_past_uint16_in_any_layout_group_is_refused_as_protobuf_refuses_it():
    payloads = _layouts(3)
    msg = schemas.BioTacFrame.FromString(payloads[4])
    msg.electrodes[5] = 70000  # a one-byte varint made three: a length no other frame has
    payloads[4] = msg.SerializeToString()
    assert sum(len(p) == len(payloads[4]) for p in payloads) == 1
    wanted = {k: (w, np.uint16) for k, w in reader._BIOTAC_SHAPE.items()}
    assert fastdecode.decode("tacticli.BioTacFrame", _rows(payloads), wanted) is None
    with pytest.raises(OverflowError):
        reader.decode_stream("tacticli.BioTacFrame", _rows(payloads))
