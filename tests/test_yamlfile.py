"""The one YAML reader: safe, bounded, and every refusal a file:line:column error (issue 16)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.errors import FormatError, InputError
from tacticli.yamlfile import MAX_ALIAS_NODES, MAX_DEPTH, load_yaml, loads

PNG = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00\x01\x08\x06\x00\x00\x00"


def bomb(levels: int = 9, width: int = 9) -> str:
    """The "billion laughs": each level lists the previous one ``width`` times."""
    lines = ["a0: &a0 [lol]"]
    for i in range(1, levels + 1):
        refs = ", ".join([f"*a{i - 1}"] * width)
        lines.append(f"a{i}: &a{i} [{refs}]")
    return "\n".join(lines) + "\n"


def test_plain_documents_load_as_before() -> None:
    text = "name: x\nsteps:\n  - acquire: {rig: cyskin, Ax: [-2.5, 0], seed: 3}\nok: true\nn: ~\n"
    assert loads(text) == {
        "name": "x",
        "steps": [{"acquire": {"rig": "cyskin", "Ax": [-2.5, 0], "seed": 3}}],
        "ok": True,
        "n": None,
    }
    # a few aliases, and merge keys, stay allowed
    text = "base: &b {rig: cyskin, seed: 1}\nrun: {<<: *b, seed: 2}\nagain: *b\n"
    assert loads(text) == {
        "base": {"rig": "cyskin", "seed": 1},
        "run": {"rig": "cyskin", "seed": 2},
        "again": {"rig": "cyskin", "seed": 1},
    }


def test_alias_bomb_is_refused_at_once_with_its_position() -> None:
    start = time.process_time()
    with pytest.raises(FormatError) as e:
        loads(bomb(), "b.yaml")
    assert time.process_time() - start < 5  # refused while composing, nothing expanded
    msg = str(e.value)
    assert msg.startswith("b.yaml:") and f"expand to more than {MAX_ALIAS_NODES:,} nodes" in msg
    line = int(msg.split(":")[1])
    assert 2 <= line <= 10  # at the alias that crossed the budget


def test_too_many_aliases_and_recursive_aliases() -> None:
    text = "a: &a x\nb: [" + ", ".join(["*a"] * 150) + "]\n"
    with pytest.raises(FormatError, match=r"^t.yaml:2:\d+: more than 100 aliases"):
        loads(text, "t.yaml")
    with pytest.raises(FormatError, match=r"^t.yaml:1:\d+: recursive alias"):
        loads("a: &a [1, *a]\n", "t.yaml")


@pytest.mark.parametrize("flow", [True, False])
def test_deep_nesting_is_refused_not_a_recursion_error(flow: bool) -> None:
    n = 5000
    text = "[" * n + "]" * n if flow else "".join(" " * i + "- \n" for i in range(n))
    with pytest.raises(FormatError, match=rf"^d.yaml:\d+:\d+: nested deeper than {MAX_DEPTH}"):
        loads(text, "d.yaml")
    assert loads("[" * 20 + "]" * 20) is not None


@pytest.mark.parametrize(
    "doc",
    [
        "!!python/object/apply:os.system ['touch {marker}']\n",
        "x: !!python/name:os.system\n",
        "x: !custom [1, 2]\n",
        "x: !!binary aGVsbG8=\n",
        "- !!python/object/new:pathlib.Path ['{marker}']\n",
    ],
)
def test_unknown_tags_are_refused_before_anything_is_built(tmp_path: Path, doc: str) -> None:
    marker = tmp_path / "ran"
    f = tmp_path / "t.yaml"
    f.write_text(doc.format(marker=marker))
    with pytest.raises(FormatError, match=rf"^{f}:\d+:\d+: unsupported tag"):
        load_yaml(f)
    assert not marker.exists()


def test_binary_and_missing_files(tmp_path: Path) -> None:
    png = tmp_path / "x.png"
    png.write_bytes(PNG)
    with pytest.raises(FormatError, match=rf"^{png}:1:1: not a text file"):
        load_yaml(png)
    nul = tmp_path / "nul.yaml"
    nul.write_bytes(b"a: 1\nb: \x00\n")
    with pytest.raises(FormatError, match=rf"^{nul}:2:1: not a text file \(NUL byte\)"):
        load_yaml(nul)
    with pytest.raises(InputError, match="cannot read plan"):
        load_yaml(tmp_path / "missing.yaml", "plan")


def test_object_sets_and_grids_use_the_safe_reader(tmp_path: Path) -> None:
    """acquire sim's --objects and --grid files go through the same reader: a tag or a bomb
    is a one-line error, exit 2, no traceback."""
    marker = tmp_path / "ran"
    tagged = tmp_path / "objects.yaml"
    tagged.write_text(f"- !!python/object/apply:os.system ['touch {marker}']\n")
    bombed = tmp_path / "grid.yaml"
    bombed.write_text(bomb())
    for args in (
        ["acquire", "sim", "biotac", "--objects", str(tagged), "-o", str(tmp_path / "a.mcap")],
        ["acquire", "sim", "cyskin", "--grid", str(bombed), "-o", str(tmp_path / "b.mcap")],
    ):
        res = CliRunner().invoke(cli, args)
        assert res.exit_code == 2, res.output
        assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1
        assert "unsupported tag" in res.output or "expand to more than" in res.output
    assert not marker.exists()
