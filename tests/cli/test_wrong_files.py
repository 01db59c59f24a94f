"""A file of the wrong kind, an -o the writer cannot honour, a missing folder: one line that says
what was given and what to do, exit 2, no traceback, nothing written, before any work."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli

from .test_beliefs import table_path  # noqa: F401 - the module's features table fixture


def _run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def _one_line(res) -> str:
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    (line,) = [ln for ln in res.output.strip().splitlines() if ln.startswith(("error", "Error"))]
    return line


@pytest.fixture(scope="module")
def beliefs_path(table_path, tmp_path_factory):  # noqa: F811
    out = tmp_path_factory.mktemp("b") / "s.beliefs.json"
    assert _run("fit", table_path, "--task", "stiffness", "-o", out).exit_code == 0
    return out


@pytest.mark.parametrize("command", [["rank"], ["classify"]])
def test_a_table_where_beliefs_are_expected(command, table_path, beliefs_path):  # noqa: F811
    args = [*command, table_path] + ([table_path] if command == ["classify"] else [])
    line = _one_line(_run(*args))
    assert "is a features table, not beliefs" in line and f"tacticli fit {table_path}" in line


@pytest.mark.parametrize(
    "before,after",
    [(["fit"], ["--task", "stiffness", "-o", "x.json"]), (["replay", "coopt"], ["--task", "x"])],
)
def test_beliefs_where_a_table_is_expected(before, after, beliefs_path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    line = _one_line(_run(*before, beliefs_path, *after))
    assert "is a beliefs file, not a features table" in line and "tacticli encode" in line
    assert not (tmp_path / "x.json").exists()


def test_an_output_name_the_writer_does_not_know(table_path, tmp_path):  # noqa: F811
    res = _run("fit", table_path, "--task", "stiffness", "-o", tmp_path / "x.txt")
    assert "expected a .json or .npz file name" in _one_line(res)
    assert not (tmp_path / "x.txt").exists()
    res = _run("encode", "pca", table_path, "-o", tmp_path / "t.features.json")
    assert "expected a .parquet or .csv file name" in _one_line(res)


def test_a_missing_output_folder_is_an_error_not_created(table_path, tmp_path):  # noqa: F811
    out = tmp_path / "no" / "such" / "x.beliefs.json"
    line = _one_line(_run("fit", table_path, "--task", "stiffness", "-o", out))
    assert "folder does not exist" in line and f"mkdir -p {out.parent}" in line
    assert not (tmp_path / "no").exists()
    # and the same name in a folder that exists works
    out.parent.mkdir(parents=True)
    assert _run("fit", table_path, "--task", "stiffness", "-o", out).exit_code == 0
    assert json.loads(out.read_text())["meta"]["task"] == "stiffness"
