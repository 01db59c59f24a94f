"""Damaged and unfinished files: every intact trial survives, and what was lost is reported."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tacticli.records import Trial
from tacticli.store import SessionWriter, iter_file, read_trials, recover, validate
from tacticli.store.reader import ReadReport

from .conftest import Record, assert_same_trial, record_map, trials_touching


@pytest.fixture(scope="module")
def flushed(
    tmp_path_factory: pytest.TempPathFactory, trials: list[Trial]
) -> tuple[bytes, list[int]]:
    """A session flushed after each trial, and the byte offset by which each trial is on disk."""
    path = tmp_path_factory.mktemp("flushed") / "full.mcap"
    offsets = []
    with SessionWriter(path, chunk_size=16 * 1024) as w:
        for t in trials:
            w.write_trial(t)
            w.flush()
            offsets.append(w.partial_path.stat().st_size)  # written there until finished
    return path.read_bytes(), offsets


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(frac=st.floats(0.0, 1.0))
def test_cut_at_any_point_keeps_all_intact_trials(
    frac: float, tmp_path: Path, trials: list[Trial], flushed: tuple[bytes, list[int]]
) -> None:
    data, ends = flushed
    cut = max(8, int(frac * len(data)))
    damaged = tmp_path / "cut.mcap"
    damaged.write_bytes(data[:cut])
    rep = ReadReport()
    got = list(iter_file(damaged, report=rep))
    n_expected = sum(1 for e in ends if e <= cut)
    # every trial flushed before the cut is back, bit-exact; none is invented
    assert n_expected <= len(got) <= len(trials)
    for a, b in zip(trials, got, strict=False):
        assert_same_trial(a, b)
    if cut < len(data):
        assert not rep.intact
    # recover writes a finished file holding exactly those trials
    if got:
        fixed = tmp_path / "fixed.mcap"
        recover(damaged, fixed)
        [vrep] = validate(fixed)
        assert vrep.finished and vrep.trials_ok == len(got)


@pytest.fixture(scope="module")
def records(session_file: Path) -> list[Record]:
    return record_map(session_file)


def _expect_back(
    got: list[Trial], trials: list[Trial], lost: set[str], *, exact: bool = True
) -> None:
    """``got`` holds the trials not in ``lost`` (all of them if ``exact``), in recorded order
    and bit-exact: a trial missing a frame fails here."""
    want = [t for t in trials if t.trial_id not in lost]
    ids = [t.trial_id for t in got]
    if exact:
        assert ids == [t.trial_id for t in want]
    else:
        assert set(ids) >= {t.trial_id for t in want} and len(ids) == len(set(ids))
    by_id = {t.trial_id: t for t in trials}
    for t in got:
        assert_same_trial(by_id[t.trial_id], t)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(where=st.floats(0.0, 1.0, exclude_max=True), width=st.integers(1, 16))
def test_corrupted_chunk_loses_only_its_trials(
    where: float,
    width: int,
    session_file: Path,
    records: list[Record],
    tmp_path: Path,
    trials: list[Trial],
) -> None:
    """Bytes flipped anywhere: only trials with a message in a damaged record are lost, every
    other one comes back whole (frame counts checked) and recover keeps exactly those."""
    data = bytearray(session_file.read_bytes())
    lo = 8 + int(where * (len(data) - 8 - width))
    for k in range(lo, lo + width):
        data[k] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    [rep] = validate(bad)
    assert not rep.intact
    touched = trials_touching(records, lo, lo + width)
    got = read_trials(bad)
    _expect_back(got, trials, touched, exact=False)
    fixed = tmp_path / "fixed.mcap"
    if got:
        recover(bad, fixed)
        assert [t.trial_id for t in read_trials(fixed)] == [t.trial_id for t in got]


def test_every_chunk_damaged_in_turn_loses_exactly_its_trials(
    session_file: Path, records: list[Record], tmp_path: Path, trials: list[Trial]
) -> None:
    """A flipped byte in a chunk's compressed frames (caught by its CRC) loses exactly the
    trials with a message in that chunk: trials whose middle frames were there too."""
    chunks = [r for r in records if r.op == 0x06]
    assert len(chunks) >= 6
    for r in chunks:
        data = bytearray(session_file.read_bytes())
        data[(r.start + r.end) // 2] ^= 0x01
        bad = tmp_path / "bad.mcap"
        bad.write_bytes(bytes(data))
        rep = ReadReport()
        got = list(iter_file(bad, report=rep))
        _expect_back(got, trials, set(r.trials))
        assert rep.chunks_damaged == 1 and rep.spans_damaged == 1
        assert sorted(rep.trials_incomplete) == sorted(r.trials)
        # the recovered file holds the same trials, bit-exact
        fixed = tmp_path / "fixed.mcap"
        recover(bad, fixed)
        _expect_back(read_trials(fixed), trials, set(r.trials))
        # trials kept flagged incomplete hold only their own frames: none of the next trial's
        by_id = {t.trial_id: t for t in trials}
        for t in read_trials(fixed, partial=True):
            for name, st_ in t.streams.items():
                assert set(st_.t_ns.tolist()) <= set(by_id[t.trial_id].streams[name].t_ns.tolist())
    # some chunk held only middle frames of a trial (its start and end were in the chunks
    # either side): losing it must still lose that trial, by its frame counts
    assert any(
        chunks[i - 1].trials & chunks[i].trials & chunks[i + 1].trials
        for i in range(1, len(chunks) - 1)
    )


def test_a_damaged_length_is_read_by_the_record_s_fields(
    session_file: Path, records: list[Record], tmp_path: Path, trials: list[Trial]
) -> None:
    """Bit 17 of a chunk's length, or of the Header's or a metadata record's length, loses
    nothing: the record's own fields give its real length (issue 16's cases)."""
    for r in [records[0], records[1], *[r for r in records if r.op == 0x06][:3]]:
        for bit in (0, 17, 40):
            data = bytearray(session_file.read_bytes())
            data[r.start + 1 + bit // 8] ^= 1 << (bit % 8)
            bad = tmp_path / "bad.mcap"
            bad.write_bytes(bytes(data))
            rep = ReadReport()
            got = list(iter_file(bad, report=rep))
            _expect_back(got, trials, set())
            assert not rep.intact and rep.spans_damaged == 1 and rep.bytes_unreadable == 0


def test_frame_count_corruption_loses_exactly_that_trial(
    tmp_path: Path, trials: list[Trial]
) -> None:
    """An end record that counts another number of frames than were stored: the trial is
    incomplete (not returned as if whole), every other trial is back."""
    path = tmp_path / "counts.mcap"
    with SessionWriter(path, chunk_size=16 * 1024) as w:
        for i, t in enumerate(trials):
            if i in (1, 4):
                w.begin_trial(t)
                s = t.streams["cyskin/0"]
                for j in range(len(s)):
                    w.write_frame("cyskin/0", int(s.t_ns[j]), {"taxels": s["taxels"][j]})
                w._counts["cyskin/0"] += 1 if i == 1 else -1  # the end record miscounts
                w.end_trial(int(s.t_ns[-1]))
            else:
                w.write_trial(t)
    rep = ReadReport()
    got = list(iter_file(path, report=rep))
    kept = [t.trial_id for i, t in enumerate(trials) if i not in (1, 4)]
    assert [t.trial_id for t in got] == kept
    assert rep.trials_incomplete == [trials[1].trial_id, trials[4].trial_id]
    assert not rep.intact


def test_unfinished_writer_is_recoverable(tmp_path: Path, trials: list[Trial]) -> None:
    """A writer killed after flushing (no footer) leaves every flushed trial readable."""
    path = tmp_path / "live.mcap"
    w = SessionWriter(path, chunk_size=16 * 1024)
    for t in trials[:3]:
        w.write_trial(t)
    w.flush()
    w.begin_trial(trials[3])
    for i in range(5):
        w.write_frame(
            "cyskin/0",
            int(trials[3].streams["cyskin/0"].t_ns[i]),
            {"taxels": trials[3].streams["cyskin/0"]["taxels"][i]},
        )
    w.flush()
    w.abort()
    rep = ReadReport()
    got = list(iter_file(path, report=rep, partial=True))
    assert [t.trial_id for t in got] == [t.trial_id for t in trials[:4]]
    assert got[3].complete is False and len(got[3].streams["cyskin/0"]) == 5
    assert not rep.finished and rep.trials_incomplete == [trials[3].trial_id]
    fixed = tmp_path / "fixed.mcap"
    recover(path, fixed)
    back = read_trials(fixed, partial=True)
    assert [t.complete for t in back] == [True, True, True, False]


def test_garbage_between_chunks_is_skipped(
    session_file: Path, records: list[Record], tmp_path: Path, trials: list[Trial]
) -> None:
    data = session_file.read_bytes()
    junk = bytes(range(256)) * 4
    # right after the header record, and between two chunks in the middle of the file
    chunk = [r for r in records if r.op == 0x06][3]
    for at in (200, chunk.start):
        bad = tmp_path / "junk.mcap"
        bad.write_bytes(data[:at] + junk + data[at:])
        shutil.copy(bad, tmp_path / "copy.mcap")
        [rep] = validate(bad)
        assert rep.bytes_unreadable > 0 and not rep.intact
        # the scanner resynchronises after the junk: every trial is back, bit-exact
        _expect_back(read_trials(bad), trials, set())
        if at == chunk.start:
            assert rep.bytes_unreadable == len(junk) and rep.spans_damaged == 1


def test_a_ctrl_c_mid_chunk_reaches_the_caller_as_itself(session_file, monkeypatch):
    # slices of the memory map were still held by the interrupted frames, so closing the map
    # raised BufferError in place of the KeyboardInterrupt: recover printed a traceback
    # (found by the kill tests) instead of "interrupted"
    from tacticli.store import reader

    parse = reader._parse_chunk
    calls = []

    def interrupted(content, *a, **kw):
        calls.append(1)
        if len(calls) == 2:
            view = content[:16]  # a slice alive in this frame when the interrupt leaves it
            assert len(view) == 16
            raise KeyboardInterrupt
        return parse(content, *a, **kw)

    monkeypatch.setattr(reader, "_parse_chunk", interrupted)
    with pytest.raises(KeyboardInterrupt):
        list(reader.iter_file(session_file))
    assert len(calls) == 2
