"""A recipe writes only inside its output folder; its YAML cannot run away (issue 16 part 2).

Each hostile recipe of the issue is a file:line:column error before anything runs, exit 2, no
traceback, and nothing appears outside the output folder. Reading inputs from elsewhere stays
allowed.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.errors import RecipeError
from tacticli.recipes import load_recipe, run_recipe
from tests.recipes.helpers import SMALL, quiet, write
from tests.test_yamlfile import PNG, bomb

ACQUIRE = "  - acquire:\n      rig: cyskin\n      repeats: 1\n      morphologies: [0mm]\n"
ACQUIRE += "      Ax: [2.5]\n      Ay: [0]\n"


def invoke(p: Path) -> tuple[int, str]:
    res = CliRunner().invoke(cli, ["run", str(p)])
    assert "Traceback" not in res.output
    return res.exit_code, res.output.replace(str(p), "R")


def tree(root: Path) -> set[str]:
    return {str(f.relative_to(root)) for f in root.rglob("*")}


@pytest.mark.parametrize(
    ("line", "col", "where", "expected"),
    [
        ("      output: ../../../x.mcap", 15, "steps[0].acquire.output", "climbs out with '..'"),
        ("      output: {abs}", 15, "steps[0].acquire.output", "an absolute path"),
        ("      output: ~/x.mcap", 15, "steps[0].acquire.output", "an absolute path"),
        ("      output: sub/../../x.mcap", 15, "steps[0].acquire.output", "climbs out"),
        ("      output: .cache/acquire-x.npz", 15, "steps[0].acquire.output", "tacticli itself"),
        ("      output: report.md", 15, "steps[0].acquire.output", "tacticli itself"),
        ("      id: ../../../../tmp/x", 11, "steps[0].acquire.id", "not a path"),
        ("      id: a/b", 11, "steps[0].acquire.id", "not a path"),
        ("      id: ..", 11, "steps[0].acquire.id", "not a path"),
    ],
)
def test_step_paths_that_leave_the_output_folder_are_errors(
    tmp_path: Path, line: str, col: int, where: str, expected: str
) -> None:
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    before = tree(tmp_path)
    line = line.format(abs=outside / "x.mcap")
    p = write(tmp_path, f"output: {tmp_path / 'work' / 'out'}\nsteps:\n{ACQUIRE}{line}\n")
    code, out = invoke(p)
    assert code == 2, out
    assert f"R:9:{col}: {where}: " in out and expected in out
    assert tree(tmp_path) == before | {"r.yaml"}  # nothing written, inside or out


@pytest.mark.parametrize(
    ("rrd", "expected"), [("../x.rrd", "climbs out"), ("/tmp/x.rrd", "an absolute path")]
)
def test_rrd_outside_the_output_folder_is_an_error(tmp_path: Path, rrd: str, expected: str):
    p = write(tmp_path, f"output: {tmp_path / 'out'}\nrrd: {rrd}\nsteps:\n{ACQUIRE}")
    code, out = invoke(p)
    assert code == 2 and "R:2:6: rrd: expected a file inside the output folder" in out
    assert expected in out and not (tmp_path / "out").exists()


def test_a_link_inside_the_output_folder_does_not_carry_writes_out(tmp_path: Path) -> None:
    """Names pass the checks, but ``sub`` is a link to a folder outside: refused at run time."""
    outside = tmp_path / "outside"
    outside.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(outside, out / "sub")
    p = write(tmp_path, f"output: {out}\nsteps:\n{ACQUIRE}      output: sub/x.mcap\n")
    with pytest.raises(RecipeError, match="outside the output folder"):
        run_recipe(load_recipe(p), echo=quiet)
    assert list(outside.iterdir()) == []


def test_inputs_from_elsewhere_stay_allowed(tmp_path: Path) -> None:
    first = tmp_path / "first"
    p = write(tmp_path, SMALL.format(out=first))
    run_recipe(load_recipe(p), echo=quiet)
    other = tmp_path / "a" / "b"
    other.mkdir(parents=True)
    text = (
        f"output: {tmp_path / 'second'}\nsteps:\n"
        f"  - fit: {{input: ../../first/sim.features.csv, task: texture, output: b.json}}\n"
    )
    q = write(other, text)
    report = run_recipe(load_recipe(q), echo=quiet)
    assert report["steps"][0]["files"] == ["b.json"] and (tmp_path / "second" / "b.json").exists()


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (bomb(), "expand to more than"),
        ("steps:\n" + "  " + "[" * 5000 + "]" * 5000 + "\n", "nested deeper than"),
        ("steps:\n  - !!python/object/apply:os.system ['touch {marker}']\n", "unsupported tag"),
        ("steps: !!python/name:os.system\n", "unsupported tag"),
        (PNG, "not a text file"),
    ],
)
def test_hostile_yaml_is_a_one_line_error(tmp_path: Path, content, expected: str) -> None:
    marker = tmp_path / "ran"
    p = tmp_path / "r.yaml"
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content.replace("{marker}", str(marker)))
    code, out = invoke(p)
    assert code == 2, out
    assert out.startswith("error: R:") and expected in out
    assert len(out.strip().splitlines()) == 1
    assert not marker.exists()


def test_a_misspelt_rig_reports_only_the_rig(tmp_path: Path) -> None:
    p = write(tmp_path, "steps:\n  - acquire: {rig: cyskn, repeats: 3, morphologies: [0mm]}\n")
    with pytest.raises(RecipeError) as e:
        load_recipe(p)
    assert str(e.value).replace(str(p), "R") == (
        "1 problem in recipe:\n  R:2:20: steps[0].acquire.rig: expected one of cyskin, biotac, "
        "got 'cyskn'"
    )
    # a real typo in an option is still caught beside it
    p = write(tmp_path, "steps:\n  - acquire: {rig: cyskn, repeets: 3}\n")
    with pytest.raises(RecipeError, match=r"(?s)2 problems.*repeets: unknown option"):
        load_recipe(p)


def test_shipped_recipes_write_only_inside_their_folders(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[2] / "recipes"
    for f in sorted(root.glob("*.yaml")):
        shutil.copy(f, tmp_path / f.name)
        r = load_recipe(tmp_path / f.name, output=tmp_path / "o")
        for s in r.steps:
            if "output" in s.params:
                assert (r.output / s.params["output"]).resolve().is_relative_to(r.output.resolve())


def test_two_steps_writing_one_file_is_an_error(tmp_path: Path) -> None:
    text = (
        "steps:\n  - acquire: {rig: cyskin, output: a.mcap}\n"
        "  - acquire: {id: again, rig: cyskin, seed: 1, output: ./a.mcap}\n"
    )
    p = write(tmp_path, text)
    with pytest.raises(RecipeError) as e:
        load_recipe(p)
    assert str(e.value).replace(str(p), "R") == (
        "1 problem in recipe:\n  R:3:56: steps[1].acquire.output: './a.mcap' is also written by "
        "step 'acquire' (R:2:36)"
    )
