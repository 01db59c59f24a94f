"""The recipe cache key (``recipes.cache.step_key``) changes exactly when what a step reads
changes: its version, kind and options, the keys of the steps it reads, the content of every file
or folder it names; not with the order of options, file times, or the files it writes (issue 19
parts 3 and 6; ``bash tests/mutation.sh tacticli/recipes/cache.py``)."""

from __future__ import annotations

import datetime
import hashlib
import os
import shutil
from pathlib import Path

import pytest

import tacticli
import tacticli.recipes  # registers the step kinds
from tacticli.recipes.cache import fingerprint, step_key
from tacticli.recipes.spec import Mark, Recipe, RunContext, Step


def _ctx(folder: Path, keys: dict[str, str] | None = None) -> RunContext:
    recipe = Recipe(
        path=str(folder / "r.yaml"),
        name="t",
        output=folder / "out",
        rrd=None,
        steps=(),
        hash="",
        text="",
    )
    return RunContext(recipe=recipe, keys=dict(keys or {}))


def _step(kind: str, **params) -> Step:
    return Step(id=kind, kind=kind, params=params, mark=Mark("r.yaml", 1, 1))


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    (tmp_path / "data" / "sub").mkdir(parents=True)
    (tmp_path / "data" / "a.csv").write_text("x,y\n1,2\n")
    (tmp_path / "data" / "sub" / "b.csv").write_text("x,y\n3,4\n")
    (tmp_path / "table.csv").write_text("trial,f1\n0,1.5\n")
    return tmp_path


def test_a_files_fingerprint_is_the_sha256_of_its_bytes(folder):
    data = (folder / "table.csv").read_bytes()
    assert fingerprint(folder / "table.csv") == "file:" + hashlib.sha256(data).hexdigest()
    assert fingerprint(folder / "nothing-here") == "missing"


def test_a_folders_fingerprint_follows_names_and_contents_not_place_or_times(folder):
    data = folder / "data"
    before = fingerprint(data)
    assert before.startswith("dir:") and before != fingerprint(data / "sub")
    copy = folder / "elsewhere" / "copy"
    shutil.copytree(data, copy)
    os.utime(copy / "a.csv", (1, 1))
    (copy / "empty").mkdir()  # folders without files add nothing
    assert fingerprint(copy) == before
    (copy / "sub" / "b.csv").write_text("x,y\n3,5\n")  # same size, nested
    assert fingerprint(copy) != before
    shutil.rmtree(copy)
    shutil.copytree(data, copy)
    (copy / "sub" / "b.csv").rename(copy / "b.csv")  # same files, another layout
    assert fingerprint(copy) != before
    (copy / "b.csv").rename(copy / "sub" / "b.csv")
    assert fingerprint(copy) == before
    (copy / "sub" / "c.csv").write_text("")  # an empty file counts
    assert fingerprint(copy) != before


def test_the_key_follows_every_file_or_folder_an_option_names(folder):
    ctx = _ctx(folder)
    fit = _step("fit", input="table.csv", task="texture")  # relative to the recipe's folder
    key = step_key(ctx, fit)
    assert step_key(ctx, fit) == key
    (folder / "table.csv").write_text("trial,f1\n0,2.5\n")  # same size
    assert step_key(ctx, fit) != key
    on_dir = _step("fit", input=str(folder / "data"), task="texture")
    key = step_key(ctx, on_dir)
    (folder / "data" / "sub" / "b.csv").write_text("x,y\n3,5\n")
    assert step_key(ctx, on_dir) != key
    # every entry of a list option is read
    both = _step("fit", input="table.csv", task="texture", objects=["data/a.csv", "data/sub"])
    key = step_key(ctx, both)
    (folder / "data" / "a.csv").write_text("x,y\n1,3\n")
    assert step_key(ctx, both) != key


def test_the_key_follows_the_earlier_steps_it_reads_and_options_but_not_their_order(folder):
    rank = _step("rank", input="fit", top=3)
    key = step_key(_ctx(folder, {"fit": "k1"}), rank)
    assert step_key(_ctx(folder, {"fit": "k2"}), rank) != key
    assert step_key(_ctx(folder, {"fit": "k1", "other": "k9"}), rank) == key
    assert step_key(_ctx(folder, {"fit": "k1"}), _step("rank", top=3, input="fit")) == key
    assert step_key(_ctx(folder, {"fit": "k1"}), _step("rank", input="fit", top=4)) != key
    other_kind = Step(id="rank", kind="fit", params={"input": "fit", "top": 3}, mark=rank.mark)
    assert step_key(_ctx(folder, {"fit": "k1"}), other_kind) != key


def test_the_key_follows_the_version_but_not_the_files_a_step_writes(folder, monkeypatch):
    monkeypatch.chdir(folder)  # an empty name would be the current folder
    ctx = _ctx(folder)
    encode = _step("encode", method="pca", input="table.csv", output="table.csv")
    key = step_key(ctx, encode)
    # "output" names a file the step writes: rewriting it must not change the key
    written = _step("encode", method="pca", input="data/a.csv", output="table.csv")
    key_w = step_key(ctx, written)
    (folder / "table.csv").write_text("rewritten by the step\n")
    assert step_key(ctx, written) == key_w
    assert step_key(ctx, encode) != key  # but as an input it is read
    # options that are not text, or empty, name no file
    plain = _step("fit", input="table.csv", task="texture", reg=0.5, shrinkage="", seed=None)
    key_p = step_key(ctx, plain)
    (folder / "r.yaml").write_text("the recipe's folder changes, not a file it names\n")
    (folder / "0.5").write_text("a file named like a number\n")
    assert step_key(ctx, plain) == key_p
    monkeypatch.setattr(tacticli, "__version__", tacticli.__version__ + ".post1")
    assert step_key(ctx, plain) != key_p


def test_every_entry_of_a_list_is_read_whatever_comes_before_it(folder):
    ctx = _ctx(folder, {"acquire": "k1"})
    for first in ("acquire", 7, ""):  # an earlier step, a number, an empty name
        step = _step("fit", input=[first, "table.csv"], task="texture")
        key = step_key(ctx, step)
        (folder / "table.csv").write_text((folder / "table.csv").read_text() + "1,2.5\n")
        assert step_key(ctx, step) != key, first


def test_options_yaml_gives_as_dates_are_keyed_by_their_text(folder):
    ctx = _ctx(folder)
    day = _step("acquire", rig="cyskin", session=datetime.date(2026, 1, 2))
    assert step_key(ctx, day) == step_key(ctx, _step("acquire", rig="cyskin", session="2026-01-02"))
    assert step_key(ctx, day) != step_key(
        ctx, _step("acquire", rig="cyskin", session=datetime.date(2026, 1, 3))
    )
