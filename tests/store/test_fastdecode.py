"""The reader's array paths (message indexes as record offsets, frames decoded in numpy) give
exactly what walking every record and parsing every frame with protobuf gives, or step aside."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tacticli.store import SessionWriter, fastdecode, reader
from tacticli.store.reader import ReadReport, iter_file

from .conftest import make_trials


def _read(path: Path, *, fast: bool, monkeypatch: pytest.MonkeyPatch):
    calls: list[bool] = []
    if fast:
        real = fastdecode.decode

        def spy(*a):  # type: ignore[no-untyped-def]
            got = real(*a)
            calls.append(got is not None)
            return got

        monkeypatch.setattr(fastdecode, "decode", spy)
    else:  # every record walked, every frame parsed by protobuf
        monkeypatch.setattr(fastdecode, "decode", lambda *a: None)
        monkeypatch.setattr(reader, "_chain", lambda *a: None)
    rep = ReadReport()
    trials = list(iter_file(path, report=rep, partial=True))
    monkeypatch.undo()
    return trials, rep, calls


def _same(path: Path, monkeypatch: pytest.MonkeyPatch) -> list[bool]:
    fast, rf, calls = _read(path, fast=True, monkeypatch=monkeypatch)
    slow, rs, _ = _read(path, fast=False, monkeypatch=monkeypatch)
    assert rf.as_dict() == rs.as_dict()
    assert [t.header() for t in fast] == [t.header() for t in slow]
    for a, b in zip(fast, slow, strict=True):
        assert set(a.streams) == set(b.streams)
        for name, s in a.streams.items():
            r = b.streams[name]
            np.testing.assert_array_equal(s.t_ns, r.t_ns)
            np.testing.assert_array_equal(s.device_t_ns, r.device_t_ns)
            assert set(s.fields) == set(r.fields)
            for f, v in s.fields.items():
                assert v.dtype == r.fields[f].dtype and v.shape == r.fields[f].shape
                np.testing.assert_array_equal(v, r.fields[f])
    return calls


def test_a_session_decodes_the_same_in_arrays(session_file: Path, monkeypatch) -> None:
    # random 0..4095 counts: some frames have one-byte varints, so some streams step aside
    calls = _same(session_file, monkeypatch)
    assert any(calls) and not all(calls)


def test_sensor_like_counts_take_the_array_path(tmp_path: Path, monkeypatch) -> None:
    rng = np.random.default_rng(1)
    trials = []
    for t in make_trials(3, 200, seed=4):  # 12-bit counts off zero, as a BioTac gives them
        bio, sky = t.streams["biotac/F0"], t.streams["cyskin/0"]
        f = {k: rng.integers(128, 4096, v.shape).astype(np.uint16) for k, v in bio.fields.items()}
        tax = {"taxels": rng.integers(-4000, -100, (len(sky), 7)).astype(np.int32)}
        streams = {**t.streams, "biotac/F0": type(bio)(bio.t_ns, f, bio.device_t_ns),
                   "cyskin/0": type(sky)(sky.t_ns, tax, sky.device_t_ns)}  # fmt: skip
        trials.append(type(t)(t.trial_id, "biotac", "o", t.movement, start_ns=t.start_ns,
                              streams=streams))  # fmt: skip
    path = tmp_path / "sensor.mcap"
    with SessionWriter(path, chunk_size=8192) as w:
        for t in trials:
            w.write_trial(t)
    assert _same(path, monkeypatch) == [True] * 9


@settings(max_examples=12, deadline=None)
@given(
    n=st.integers(128, 200),
    seed=st.integers(0, 2**31),
    zero_share=st.sampled_from([0.0, 0.01, 0.5]),
    small_share=st.sampled_from([0.0, 0.02, 0.5]),
    big=st.sampled_from([4095, 65535, 70000]),
    taxel=st.sampled_from([300, 70000, 2**31 - 1]),
    effort=st.booleans(),
    trial_id=st.text(min_size=0, max_size=20),
)
def test_any_values_decode_the_same(tmp_path_factory, n, seed, zero_share, small_share, big,
                                    taxel, effort, trial_id) -> None:  # fmt: skip
    rng = np.random.default_rng(seed)
    (t,) = make_trials(1, n, seed=seed % 1000)
    bio = t.streams["biotac/F0"]
    fields = {}
    for k, v in bio.fields.items():
        v = rng.integers(128, big + 1, v.shape).astype(np.int64)
        v[rng.random(v.shape) < small_share] = rng.integers(0, 128)
        v[rng.random(v.shape) < zero_share] = 0
        fields[k] = v.astype(np.uint32)  # values past uint16 make the reader raise either way
    sky = t.streams["cyskin/0"]
    disp = {"disp_mm": rng.normal(size=(n, 3))}
    if effort:
        disp["effort"] = rng.normal(size=n)
    streams = {
        "biotac/F0": type(bio)(bio.t_ns, fields, bio.device_t_ns),
        "cyskin/0": type(sky)(sky.t_ns, {"taxels": rng.integers(-taxel, taxel, (len(sky), 7))}),
        "robot/displacement": type(bio)(bio.t_ns, disp),
    }
    trial = type(t)(trial_id, "biotac", "o", t.movement, start_ns=t.start_ns, streams=streams)
    path = tmp_path_factory.mktemp("fast") / "x.mcap"
    with SessionWriter(path, chunk_size=4096) as w:
        w.write_trial(trial)
    with pytest.MonkeyPatch.context() as mp:
        if big <= 65535:
            _same(path, mp)
            return
        for fast in (True, False):  # counts past uint16 are refused either way
            with pytest.raises(OverflowError):
                _read(path, fast=fast, monkeypatch=mp)


def test_frames_too_varied_for_the_array_path_step_aside(tmp_path: Path, monkeypatch) -> None:
    (t,) = make_trials(1, 300, seed=2)
    bio = t.streams["biotac/F0"]
    rng = np.random.default_rng(0)
    fields = {k: rng.integers(0, 200, v.shape).astype(np.uint16) for k, v in bio.fields.items()}
    streams = {"biotac/F0": type(bio)(bio.t_ns, fields, bio.device_t_ns)}
    trial = type(t)(t.trial_id, "biotac", "o", t.movement, start_ns=t.start_ns, streams=streams)
    path = tmp_path / "varied.mcap"
    with SessionWriter(path) as w:
        w.write_trial(trial)
    assert _same(path, monkeypatch) == [False]  # one layout per frame: protobuf parses them


def _chunks(path: Path) -> list[tuple[bytes, list[bytes]]]:
    """Each decompressed chunk and the message index records after it."""
    buf = memoryview(path.read_bytes())
    out: list[tuple[bytes, list[bytes]]] = []
    for op, payload in reader._FileScan(buf, ReadReport()).records():
        if op == reader.OP_CHUNK:
            out.append((payload, []))
        elif op == reader.OP_MESSAGE_INDEX and out:
            out[-1][1].append(payload)
    return out


@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_message_indexes_are_taken_only_when_they_are_the_walk(session_file: Path, data) -> None:
    chunks = _chunks(session_file)
    chunk, hint = chunks[data.draw(st.integers(0, len(chunks) - 1))]
    walk = [start - 9 for _, start, _ in reader._record_spans(memoryview(chunk))]
    pad = np.zeros(len(chunk) + reader._PAD, np.uint8)
    pad[: len(chunk)] = np.frombuffer(chunk, np.uint8)
    heads = reader.windows(pad, reader._HEAD)
    got = reader._chain(chunk, heads, hint)
    assert got is not None and got[0].tolist() == walk  # the writer's own indexes
    # damaged indexes: an offset moved, an entry dropped, one past the chunk, a flipped bit
    hi = data.draw(st.integers(0, len(hint) - 1))
    raw = bytearray(hint[hi])
    entry = data.draw(st.integers(0, (len(raw) - 6) // 16 - 1))
    at = 6 + 16 * entry + 8
    how = data.draw(st.sampled_from(["shift", "drop", "big", "byte"]))
    if how == "shift":
        raw[at : at + 8] = (int.from_bytes(raw[at : at + 8], "little") + 1).to_bytes(8, "little")
    elif how == "big":
        raw[at : at + 8] = (len(chunk) + 5).to_bytes(8, "little")
    elif how == "byte":
        raw[data.draw(st.integers(0, len(raw) - 1))] ^= 1 << data.draw(st.integers(0, 7))
    else:
        del raw[6 + 16 * entry : 6 + 16 * entry + 16]
        raw[2:6] = (len(raw) - 6).to_bytes(4, "little")
    damaged = list(hint)
    damaged[hi] = bytes(raw)
    got = reader._chain(chunk, heads, damaged)
    assert got is None or got[0].tolist() == walk
