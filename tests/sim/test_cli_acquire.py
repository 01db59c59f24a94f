"""``tacticli acquire sim``: the commands write what they say and reject impossible requests."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.store import read_trials


def run(*args: str):
    return CliRunner().invoke(cli, ["acquire", "sim", *args])


def test_cyskin_writes_the_requested_grid(tmp_path):
    out = tmp_path / "cy.mcap"
    res = run("cyskin", "-o", str(out), "--repeats", "2", "--morphologies", "cone3mm",
              "--Ax=-2.5,2.5", "--Ay", "0", "--seed", "1")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "cy.mcap" in res.output and " 32 " in res.output  # 8 objects x 2 actions x 2
    trials = read_trials(out)
    assert len(trials) == 32
    assert {t.pair for t in trials} == {"a0@3mm", "a1@3mm"}
    a1 = next(t for t in trials if t.movement.id == "a1")
    assert dict(a1.movement.params) == {
        "Ax": 2.5, "Ay": 0.0, "Az": 1.0, "wx": 3.0, "wy": 3.0, "wz": 1.0,
    }  # fmt: skip
    again = tmp_path / "again.mcap"
    run("cyskin", "-o", str(again), "--repeats", "2", "--morphologies", "cone3mm",
        "--Ax=-2.5,2.5", "--Ay", "0", "--seed", "1")  # fmt: skip
    assert again.read_bytes() == out.read_bytes()


def test_cyskin_grid_from_yaml_and_probe_path(tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text("Ax: [0]\nAy: [1.5]\nwy: [2, 4]\n")
    out = tmp_path / "g.mcap"
    res = run("cyskin", "-o", str(out), "--repeats", "1", "--morphologies", "5mm",
              "--grid", str(grid), "--displacement", "--json")  # fmt: skip
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    assert rows[0]["trials"] == 8 * 2 and rows[0]["pairs"] == 2
    t = read_trials(out, movements=["a1"])[0]
    path = t.streams["robot/displacement"]["disp_mm"]
    assert path.shape == (100, 3)
    # y = 1.5 (cos(4 t) - 1): back to the start after 2 pi / 4 s, 3 mm away at pi / 4 s
    np.testing.assert_allclose(path[:, 1].min(), -3.0, atol=0.01)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--repeats", "-1"], "-1 is not in the range"),
        (["--repeats", "0"], "0 is not in the range"),
        (["--objects", "scimeca2021"], "unknown object set 'scimeca2021'"),
        (["--objects", "missing.yaml"], "no such object file"),
        (["--morphologies", "cones"], "unknown morphology 'cones'"),
        (["--morphologies", "3mm,cone3mm"], "given twice"),
        (["--Ax", "1,x"], "--Ax: expected comma-separated numbers"),
        (["--wx=-3"], "angular frequency"),
        (["--seed", "-4"], "-4 is not in the range"),
    ],
)
def test_cyskin_rejects_impossible_parameters(tmp_path, args, message):
    res = run("cyskin", "-o", str(tmp_path / "x.mcap"), *args)
    assert res.exit_code == 2
    assert message in res.output
    assert "Traceback" not in res.output
    assert not (tmp_path / "x.mcap").exists()


def test_biotac_one_file_or_one_file_per_day(tmp_path):
    out = tmp_path / "bt.mcap"
    res = run("biotac", "-o", str(out), "--objects", "xu2013", "--trials", "1",
              "--sessions", "2", "--movements", "press,slide", "--json")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)[0]["trials"] == 10 * 2 * 2
    trials = read_trials(out)
    assert {t.session for t in trials} == {"day1", "day2"}
    assert {t.movement.id for t in trials} == {"press", "slide"}

    days = tmp_path / "days"
    res = run("biotac", "-o", str(days), "--trials", "1", "--sessions", "2", "--movements",
              "press")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in days.iterdir()) == ["day1.mcap", "day2.mcap"]
    day2 = read_trials(days / "day2.mcap")
    same = [t for t in read_trials(out, sessions=["day2"]) if t.movement.id == "press"]
    assert [t.trial_id for t in day2] == [t.trial_id for t in same]
    np.testing.assert_array_equal(
        day2[0].streams["biotac/F0"]["electrodes"], same[0].streams["biotac/F0"]["electrodes"]
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--sessions", "0"], "0 is not in the range"),
        (["--trials", "-5"], "-5 is not in the range"),
        (["--objects", "xu2012"], "unknown object set 'xu2012'"),
        (["--movements", "press,poke"], "unknown movement 'poke'"),
    ],
)
def test_biotac_rejects_impossible_parameters(tmp_path, args, message):
    res = run("biotac", "-o", str(tmp_path / "b.mcap"), *args)
    assert res.exit_code == 2 and message in res.output and "Traceback" not in res.output


def test_biotac_objects_from_a_yaml_file(tmp_path):
    objs = tmp_path / "mine.yaml"
    objs.write_text(
        "- {name: cork, compliance_mm_n: 0.3, roughness: 40, fineness_hz: 90, effusivity: 120}\n"
    )
    out = tmp_path / "cork.mcap"
    res = run("biotac", "-o", str(out), "--objects", str(objs), "--trials", "1",
              "--sessions", "1", "--movements", "press")  # fmt: skip
    assert res.exit_code == 0, res.output
    (t,) = read_trials(out)
    assert t.object == "cork" and t.labels == {"object": "cork"}
    bad = tmp_path / "bad.yaml"
    bad.write_text("- {name: cork}\n")
    res = run("biotac", "-o", str(out), "--objects", str(bad))
    assert res.exit_code == 2 and "bad.yaml" in res.output and "missing key" in res.output


def test_serial_is_part_of_the_acquire_group():
    res = CliRunner().invoke(cli, ["acquire", "--help"])
    assert res.exit_code == 0 and "serial" in res.output and "sim" in res.output
