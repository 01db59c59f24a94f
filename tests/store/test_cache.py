"""The decoded-trial cache: exact, never stale, never foreign, nothing executed from it."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.paths import private_dir
from tacticli.records import Movement, Stream, Trial
from tacticli.store import cache, read_trials, write_session
from tacticli.store.reader import ReadReport

from .conftest import assert_same_trial


@pytest.fixture
def root(tmp_path: Path) -> Path:
    return tmp_path / "cache"


@pytest.fixture
def no_decoding(monkeypatch: pytest.MonkeyPatch) -> None:
    def fail(*_a: object, **_k: object) -> None:
        raise AssertionError("decoded although the cache holds the file")

    monkeypatch.setattr(cache, "iter_file", fail)


def _entries(root: Path) -> list[Path]:
    return sorted(root.glob("*.trials"))


def test_cached_read_equals_decoding(
    session_file: Path, trials: list[Trial], root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    reports: list[ReadReport] = []
    first = cache.read_cached(session_file, cache_root=root, reports=reports)
    assert len(_entries(root)) == 1
    monkeypatch.setattr(cache, "iter_file", None)  # a second read decodes nothing
    again: list[ReadReport] = []
    second = cache.read_cached(session_file, cache_root=root, reports=again)
    assert [r.as_dict() for r in again] == [r.as_dict() for r in reports]
    for a, b, c in zip(trials, first, second, strict=True):
        assert_same_trial(a, b)
        assert_same_trial(a, c)
        for name, s in b.streams.items():
            for f, v in s.fields.items():
                assert c.streams[name].fields[f].dtype == v.dtype
                np.testing.assert_array_equal(c.streams[name].fields[f], v)
                assert c.streams[name].fields[f].flags.writeable


def test_filters_match_the_reader(session_file: Path, root: Path) -> None:
    cache.read_cached(session_file, cache_root=root)
    for filters in ({"objects": ["foam"]}, {"sessions": ["day1"], "movements": ["press"]}):
        got = cache.read_cached(session_file, cache_root=root, **filters)
        want = read_trials(session_file, **filters)
        assert [t.trial_id for t in got] == [t.trial_id for t in want]
    assert cache.read_cached(session_file, cache_root=root, morphologies=["0mm"]) == []


def _cyskin_file(path: Path, value: int, obj: str = "obj") -> None:
    taxels = np.tile(np.arange(7, dtype=np.int32) * 1000, (40, 1))
    taxels[17, 3] = value
    t = np.arange(40, dtype=np.int64) * 20_000_000
    trial = Trial(
        "t0", "cyskin", obj, Movement("a0"), streams={"cyskin/0": Stream(t, {"taxels": taxels})}
    )
    write_session(path, [trial])


def _rewrite_in_place(path: Path, make: object) -> object:
    """Rewrite ``path`` with other content of the same size, restoring its mtime; returns the
    argument ``make`` was called with."""
    st = path.stat()
    other = path.with_name("other.mcap")
    for candidate in range(12346, 12900):
        make(other, candidate)  # type: ignore[operator]
        if other.stat().st_size == st.st_size:
            break
    else:
        pytest.fail("no same-size variant found")
    data = other.read_bytes()
    assert data != path.read_bytes()
    with open(path, "r+b") as f:  # in place: same inode, same size
        f.write(data)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    after = path.stat()
    assert (after.st_size, after.st_mtime_ns, after.st_ino) == (
        st.st_size,
        st.st_mtime_ns,
        st.st_ino,
    )
    return candidate


def test_file_rewritten_with_same_size_and_mtime_is_decoded_again(
    tmp_path: Path, root: Path
) -> None:
    path = tmp_path / "s.mcap"
    _cyskin_file(path, 12345)
    (old,) = cache.read_cached(path, cache_root=root)
    assert old.streams["cyskin/0"]["taxels"][17, 3] == 12345
    value = _rewrite_in_place(path, _cyskin_file)
    (new,) = cache.read_cached(path, cache_root=root)
    assert new.streams["cyskin/0"]["taxels"][17, 3] == value
    assert_same_trial(new, read_trials(path)[0])
    assert len(_entries(root)) == 1  # the stale entry was replaced, not kept beside


def test_a_changed_file_is_decoded_again(tmp_path: Path, root: Path) -> None:
    path = tmp_path / "s.mcap"
    _cyskin_file(path, 5, obj="before")
    assert cache.read_cached(path, cache_root=root)[0].object == "before"
    _cyskin_file(path, 5, obj="after, longer")
    assert cache.read_cached(path, cache_root=root)[0].object == "after, longer"


def test_an_entry_is_never_served_for_another_file(tmp_path: Path, root: Path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    _cyskin_file(a, 1)
    _cyskin_file(b, 2)
    cache.read_cached(a, cache_root=root)
    cache.read_cached(b, cache_root=root)
    ea, eb = (cache._entry_path(root, p) for p in (a, b))
    shutil.copy(ea, eb)  # b's entry now holds a's (valid, hash-checked) arrays
    (t,) = cache.read_cached(b, cache_root=root)
    assert t.streams["cyskin/0"]["taxels"][17, 3] == 2


@pytest.mark.parametrize("where", [0, 20, 60, -3])
def test_a_damaged_entry_is_decoded_again(
    session_file: Path, trials: list[Trial], root: Path, where: int
) -> None:
    cache.read_cached(session_file, cache_root=root)
    (entry,) = _entries(root)
    data = bytearray(entry.read_bytes())
    data[where] ^= 0x10
    entry.write_bytes(bytes(data))
    back = cache.read_cached(session_file, cache_root=root)
    for a, b in zip(trials, back, strict=True):
        assert_same_trial(a, b)
    assert entry.read_bytes() != bytes(data)  # replaced by a good one


def _forge(entry: Path, edit: object) -> None:
    """Rewrite an entry's header with ``edit`` and a valid hash (what a planted file can do)."""
    raw = entry.read_bytes()
    head = len(cache._MAGIC) + cache._DIGEST
    (n,) = struct.unpack_from("<Q", raw, head)
    meta = json.loads(raw[head + 8 : head + 8 + n])
    edit(meta)  # type: ignore[operator]
    header = json.dumps(meta).encode()
    body = struct.pack("<Q", len(header)) + header + raw[head + 8 + n :]
    digest = hashlib.blake2b(body, digest_size=cache._DIGEST).digest()
    entry.write_bytes(cache._MAGIC + digest + body)


def _object_dtype(meta: dict) -> None:
    meta["arrays"][0]["dtype"] = "|O"


def _too_long(meta: dict) -> None:
    meta["trials"]["rows"][0][-1][0] += 5


def _fewer_rows(meta: dict) -> None:
    meta["trials"]["rows"].pop()


@pytest.mark.parametrize("edit", [_object_dtype, _too_long, _fewer_rows])
def test_a_planted_entry_is_refused(
    session_file: Path, trials: list[Trial], root: Path, edit: object
) -> None:
    cache.read_cached(session_file, cache_root=root)
    (entry,) = _entries(root)
    _forge(entry, edit)
    with pytest.raises((ValueError, TypeError)):
        cache._load(entry, cache._source(session_file))
    back = cache.read_cached(session_file, cache_root=root)
    for a, b in zip(trials, back, strict=True):
        assert_same_trial(a, b)


def test_a_pickle_entry_runs_nothing(session_file: Path, root: Path, tmp_path: Path) -> None:
    import pickle

    marker = tmp_path / "ran"

    class Plant:
        def __reduce__(self):  # type: ignore[no-untyped-def]
            return (marker.write_text, ("x",))

    cache.read_cached(session_file, cache_root=root)
    (entry,) = _entries(root)
    entry.write_bytes(pickle.dumps(Plant()))
    assert len(cache.read_cached(session_file, cache_root=root)) == 6
    assert not marker.exists()


def test_damaged_files_are_not_cached(session_file: Path, tmp_path: Path, root: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(session_file.read_bytes()[: session_file.stat().st_size // 2])
    reports: list[ReadReport] = []
    got = cache.read_cached(cut, cache_root=root, reports=reports)
    assert got and not reports[0].intact
    assert _entries(root) == []


def test_cache_folder_is_private(tmp_path: Path) -> None:
    d = private_dir(tmp_path / "a" / "b")
    assert d.stat().st_mode & 0o777 == 0o700


def test_a_folder_others_may_write_is_not_used(
    session_file: Path, trials: list[Trial], tmp_path: Path
) -> None:
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    with pytest.warns(UserWarning, match="writable by others"):
        back = cache.read_cached(session_file, cache_root=shared)
    assert list(shared.iterdir()) == []
    for a, b in zip(trials, back, strict=True):
        assert_same_trial(a, b)


def test_second_encode_decodes_nothing(
    session_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TACTICLI_CACHE", str(tmp_path / "cache"))
    runner = CliRunner()
    outs = []
    for k in range(2):
        out = tmp_path / f"f{k}.csv"
        res = runner.invoke(cli, ["encode", "pca", str(session_file), "-o", str(out), "--json"])
        assert res.exit_code == 0, res.output
        outs.append(out.read_text())
        monkeypatch.setattr(cache, "iter_file", None)
    assert outs[0] == outs[1]


def test_trial_fields_survive(tmp_path: Path, root: Path) -> None:
    """meta, incomplete flags and labels come back as they were written."""
    base = Trial(
        "x",
        "cyskin",
        "o",
        Movement("m", "press", {"force_n": 2.0}, 1.5),
        labels={"texture": "rough"},
        meta={"index": "7"},
        streams={"cyskin/0": Stream(np.arange(3), {"taxels": np.ones((3, 7), np.int32)})},
    )
    path = tmp_path / "m.mcap"
    write_session(path, [base, replace(base, trial_id="y", meta={})])
    got = cache.read_cached(path, cache_root=root)
    again = cache.read_cached(path, cache_root=root)
    assert [t.header() for t in got] == [t.header() for t in again]
    assert again[0].meta == {"index": "7"} and again[1].meta == {}


def _forge_checked(entry: Path, edit: object) -> None:
    """``_forge`` with the entry's own checksum, so only the content checks stand in the way."""
    raw = entry.read_bytes()
    head = len(cache._MAGIC) + cache._DIGEST
    (n,) = struct.unpack_from("<Q", raw, head)
    meta = json.loads(raw[head + 8 : head + 8 + n])
    edit(meta)  # type: ignore[operator]
    header = json.dumps(meta).encode()
    body = struct.pack("<Q", len(header)) + header + raw[head + 8 + n :]
    import xxhash

    entry.write_bytes(cache._MAGIC + xxhash.xxh3_128_digest(body) + body)


@pytest.mark.parametrize("edit", [_object_dtype, _too_long, _fewer_rows])
def test_a_planted_entry_with_a_valid_checksum_is_refused(
    session_file: Path, trials: list[Trial], root: Path, edit: object
) -> None:
    cache.read_cached(session_file, cache_root=root)
    (entry,) = _entries(root)
    _forge_checked(entry, lambda meta: None)
    cache._load(entry, cache._source(session_file))  # the forger's checksum is the real one
    _forge_checked(entry, edit)
    with pytest.raises((ValueError, TypeError)) as refused:
        cache._load(entry, cache._source(session_file))
    assert "hash" not in str(refused.value)
    back = cache.read_cached(session_file, cache_root=root)
    for a, b in zip(trials, back, strict=True):
        assert_same_trial(a, b)


def test_the_entry_names_exactly_the_bytes_decoded(
    tmp_path: Path, root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """One read of the file: decoded from the bytes its fingerprint was taken of."""
    import xxhash

    path = tmp_path / "s.mcap"
    _cyskin_file(path, 7)
    seen: list[bytes] = []
    real = cache.iter_file

    def spy(f: Path, **kw: object):  # type: ignore[no-untyped-def]
        seen.append(kw["content"])  # type: ignore[arg-type]
        return real(f, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(cache, "iter_file", spy)
    cache.read_cached(path, cache_root=root)
    (entry,) = _entries(root)
    raw = entry.read_bytes()
    head = len(cache._MAGIC) + cache._DIGEST
    (n,) = struct.unpack_from("<Q", raw, head)
    source = json.loads(raw[head + 8 : head + 8 + n])["source"]
    assert seen == [path.read_bytes()]
    assert source["hash"] == xxhash.xxh3_128_hexdigest(seen[0]) == cache.file_hash(path)
    assert source["size"] == len(seen[0])


def test_a_file_changed_while_decoded_is_not_cached(
    tmp_path: Path, root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "s.mcap"
    _cyskin_file(path, 7)
    real = cache.iter_file

    def rewrite_midway(f: Path, **kw: object):  # type: ignore[no-untyped-def]
        out = list(real(f, **kw))  # type: ignore[arg-type]
        _cyskin_file(path, 8)
        os.utime(path, ns=(1, 2))
        return out

    monkeypatch.setattr(cache, "iter_file", rewrite_midway)
    (t,) = cache.read_cached(path, cache_root=root)
    assert t.streams["cyskin/0"]["taxels"][17, 3] == 7  # what was read, not what is there now
    assert _entries(root) == []
    monkeypatch.setattr(cache, "iter_file", real)
    (t,) = cache.read_cached(path, cache_root=root)
    assert t.streams["cyskin/0"]["taxels"][17, 3] == 8


def test_movements_equal_but_for_the_sign_of_a_zero_stay_apart(tmp_path: Path, root: Path) -> None:
    base = Trial(
        "x",
        "cyskin",
        "o",
        Movement("m", "slide", {"speed_mm_s": 0.0}, 0.0),
        streams={"cyskin/0": Stream(np.arange(3), {"taxels": np.ones((3, 7), np.int32)})},
    )
    signed = replace(
        base, trial_id="y", movement=Movement("m", "slide", {"speed_mm_s": -0.0}, -0.0)
    )
    path = tmp_path / "m.mcap"
    write_session(path, [base, signed, replace(base, trial_id="z")])
    cache.read_cached(path, cache_root=root)
    got = cache.read_cached(path, cache_root=root)
    want = read_trials(path)
    assert [t.header() for t in got] == [t.header() for t in want]
    signs = [
        np.copysign(1.0, [t.movement.params["speed_mm_s"], t.movement.duration_s]) for t in got
    ]
    np.testing.assert_array_equal(signs, [[1, 1], [-1, -1], [1, 1]])
