"""write_atomic: the old file or the whole new one, never a part, and no temporary left."""

from __future__ import annotations

import pytest

from tacticli.fileio import write_atomic


def test_replaces_whole_or_not_at_all(tmp_path):
    path = tmp_path / "f.txt"
    write_atomic(path, lambda fh: fh.write("first"), binary=False)
    assert path.read_text() == "first"

    def half(fh):
        fh.write("sec")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, half, binary=False)
    assert path.read_text() == "first" and [p.name for p in tmp_path.iterdir()] == ["f.txt"]
    write_atomic(path, lambda fh: fh.write(b"\x00\x01"), binary=True)
    assert path.read_bytes() == b"\x00\x01"
    with pytest.raises(OSError):
        write_atomic(tmp_path / "missing" / "f.txt", lambda fh: None, binary=False)


def test_an_interrupt_as_the_temporary_file_appears_leaves_nothing_behind(tmp_path, monkeypatch):
    # a Ctrl-C that lands between the temporary file's creation and the writer's own cleanup
    # (seen in CI as '.o.json.<hex>.tmp' left by a Ctrl-C on `fit` the moment a file appeared)
    from tacticli import fileio

    def interrupted(*_a, **_kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(fileio, "_open", interrupted)
    target = tmp_path / "o.json"
    with pytest.raises(KeyboardInterrupt):
        fileio.write_atomic(target, lambda fh: fh.write("{}"), binary=False)
    with pytest.raises(KeyboardInterrupt), fileio.atomic_output(target) as fh:
        fh.write("{}")
    assert list(tmp_path.iterdir()) == []
