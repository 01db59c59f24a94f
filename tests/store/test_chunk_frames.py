"""A chunk's frames filed in the reader's tight loop follow the same rules as record by record."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tacticli.store import SessionWriter, reader
from tacticli.store.reader import ReadReport, iter_file

from .conftest import make_trials


def _read(path: Path, *, slow: bool, monkeypatch: pytest.MonkeyPatch):
    if slow:  # every record through _dispatch, as before the tight loop existed

        def chunk(self, data):  # type: ignore[no-untyped-def]
            out = []
            view = memoryview(data)
            for op, start, end in reader._record_spans(view):
                out += reader._dispatch(self, op, view[start:end])
            return out

        monkeypatch.setattr(reader._Assembler, "chunk", chunk)
    rep = ReadReport()
    trials = list(iter_file(path, report=rep, partial=True))
    monkeypatch.undo()
    return trials, rep


def _same(path: Path, monkeypatch: pytest.MonkeyPatch) -> ReadReport:
    fast, rf = _read(path, slow=False, monkeypatch=monkeypatch)
    slow, rs = _read(path, slow=True, monkeypatch=monkeypatch)
    assert rf.as_dict() == rs.as_dict()
    assert [t.header() for t in fast] == [t.header() for t in slow]
    for a, b in zip(fast, slow, strict=True):
        for name, s in a.streams.items():
            for f, v in s.fields.items():
                np.testing.assert_array_equal(v, b.streams[name].fields[f])
    return rf


def test_frames_naming_another_trial_are_orphaned(tmp_path: Path, monkeypatch) -> None:
    a, b = make_trials(2, 60)
    path = tmp_path / "mixed.mcap"
    with SessionWriter(path) as w:
        w.write_trial(a)
        w.begin_trial(b)
        s = b.streams["biotac/F0"]
        row = {k: v[0] for k, v in s.fields.items()}
        w.write_frame("biotac/F0", int(s.t_ns[0]), row)
        w._open["trial_id"] = "someone-else"  # a frame whose trial is not the open one
        w.write_frame("biotac/F0", int(s.t_ns[1]), row)
        w._open["trial_id"] = b.trial_id
        w.end_trial(int(s.t_ns[1]))
    rep = _same(path, monkeypatch)
    assert rep.frames_orphaned == 1


def test_records_inside_a_trial_are_not_frames(tmp_path: Path, monkeypatch) -> None:
    (t,) = make_trials(1, 60)
    path = tmp_path / "records.mcap"
    with SessionWriter(path) as w:
        w.begin_trial(t)
        s = t.streams["cyskin/0"]
        for i in range(3):
            w.write_frame("cyskin/0", int(s.t_ns[i]), {"taxels": s["taxels"][i]})
            w.write_record("/tacticli/decision", "tacticli.Decision", {}, int(s.t_ns[i]), {"i": i})
        w.end_trial(int(s.t_ns[2]))
    rep = _same(path, monkeypatch)
    assert [doc for _, _, doc in rep.records] == [{"i": 0}, {"i": 1}, {"i": 2}]


def test_a_session_reads_the_same_either_way(session_file: Path, monkeypatch) -> None:
    _same(session_file, monkeypatch)
