"""The read report: ``intact`` means nothing at all was lost, and ``as_dict`` (what
``validate --json`` prints) carries every counted field under its own name (issue 19 part 6;
``bash tests/mutation.sh tacticli/store/reader.py``)."""

from __future__ import annotations

import dataclasses

import pytest

from tacticli.errors import InputError, StoreError
from tacticli.store.reader import ReadReport, recover

DAMAGE = {
    "chunks_damaged": 1,
    "spans_damaged": 1,
    "trials_incomplete": ["t3"],
    "bytes_unreadable": 5,
    "frames_orphaned": 2,
}


def test_a_finished_file_with_no_damage_is_intact():
    assert ReadReport(finished=True, chunks_ok=3, trials_ok=4, frames_ok=9).intact
    assert not ReadReport(finished=False).intact


@pytest.mark.parametrize("name", sorted(DAMAGE))
def test_any_one_kind_of_damage_makes_it_not_intact(name):
    assert not ReadReport(finished=True, **{name: DAMAGE[name]}).intact


def test_as_dict_holds_every_counted_field_by_name():
    values = {}
    for k, f in enumerate(dataclasses.fields(ReadReport)):
        if f.type in ("int", int):
            values[f.name] = 10 + k  # all different
    rep = ReadReport(
        path="a/b.mcap",
        finished=True,
        trials_incomplete=["t1", "t2"],
        problems=["chunk at 100: bad CRC"],
        sessions=[{"session": "s"}],
        **values,
    )
    got = rep.as_dict()
    # everything but the session descriptions and the side-channel records, plus "intact"
    want = {
        f.name: getattr(rep, f.name)
        for f in dataclasses.fields(rep)
        if f.name not in ("sessions", "records", "record_schemas")
    }
    assert got == {**want, "intact": False}
    assert list(got)[:2] == ["path", "intact"]
    got["problems"].append("x")  # a copy: the report itself is not changed through it
    assert rep.problems == ["chunk at 100: bad CRC"]


def test_recover_with_nothing_to_recover_names_the_source_and_leaves_dst_alone(tmp_path):
    src = tmp_path / "junk.mcap"
    src.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    dst = tmp_path / "fixed.mcap"
    with pytest.raises(StoreError) as err:
        recover(src, dst)
    assert str(err.value) == f"{src}: nothing could be recovered"
    assert not dst.exists() and list(tmp_path.iterdir()) == [src]


def test_recover_onto_its_own_source_is_refused_before_anything_is_written(tmp_path):
    src = tmp_path / "a.mcap"
    src.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(InputError) as err:
        recover(src, tmp_path / "." / "a.mcap")
    assert str(err.value).endswith(": recover writes a new file; give another output path")
    assert src.read_bytes() == b"\x89MCAP0\r\n"
