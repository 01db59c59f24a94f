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

from .conftest import assert_same_trial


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


def test_corrupted_chunk_loses_only_its_trials(
    session_file: Path, tmp_path: Path, trials: list[Trial]
) -> None:
    data = bytearray(session_file.read_bytes())
    # flip bytes in the middle of the file: inside some chunk's compressed data
    mid = len(data) // 2
    for k in range(16):
        data[mid + k] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    [rep] = validate(bad)
    assert not rep.intact
    assert rep.chunks_damaged + (rep.bytes_unreadable > 0) >= 1
    got = read_trials(bad)
    assert 0 < len(got) < len(trials)
    by_id = {t.trial_id: t for t in trials}
    for t in got:
        assert_same_trial(by_id[t.trial_id], t)
    assert len(got) + len(rep.trials_incomplete) >= len(trials) - 1
    fixed = tmp_path / "fixed.mcap"
    recover(bad, fixed)
    assert [t.trial_id for t in read_trials(fixed)] == [t.trial_id for t in got]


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


def test_garbage_between_chunks_is_skipped(session_file: Path, tmp_path: Path) -> None:
    data = session_file.read_bytes()
    # insert junk right after the header record: the scanner must resynchronise at a chunk
    junk = bytes(range(256)) * 4
    bad = tmp_path / "junk.mcap"
    bad.write_bytes(data[:200] + junk + data[200:])
    shutil.copy(bad, tmp_path / "copy.mcap")
    [rep] = validate(bad)
    assert rep.bytes_unreadable > 0 and not rep.intact
