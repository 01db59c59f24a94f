"""BioTac SP and partial channels end to end: the simulator, an electrodes-only CSV set and a
Shadow-hand bag with two unplugged fingers import, encode with the features their channels
allow (the others refused by name), and replay."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.features import read_table
from tacticli.store import read_trials
from tests.importers import rosbag_writer as rw
from tests.importers.test_csv import write_csv

OBJECTS = ("mug", "cup", "box")


def run(*args):
    r = CliRunner().invoke(cli, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    return r


def _press(rng, k, n=200, width=24):
    """Electrodes at rest, then a press from frame 60 whose depth depends on the object."""
    rest = rng.integers(1500, 2500, width).astype(float)
    pattern = np.linspace(0.2, 1.0, width)
    depth = (40.0 + 30.0 * k) * pattern
    x = rest + (np.arange(n)[:, None] >= 60) * depth + rng.normal(0, 2, (n, width))
    return np.clip(np.round(x), 0, 4095).astype(int)


def test_simulated_biotac_sp_encodes_and_replays(tmp_path):
    out = tmp_path / "sp.mcap"
    run("acquire", "sim", "biotac", "-o", out, "--model", "sp", "--trials", "2", "--sessions", "2",
        "--movements", "press,slide")  # fmt: skip
    trials = read_trials(out)
    assert {t.sensor for t in trials} == {"biotac-sp"}
    assert {t.streams["biotac/F0"]["electrodes"].shape[1] for t in trials} == {24}
    table = tmp_path / "sp.features.parquet"
    run("encode", "biotac", out, "--features", "rich", "-o", table)
    names = read_table(table).names_for("slide@none")
    assert "e24_delta" in names and "texture" in names  # full channels: vibration too
    r = run("replay", "identify", table, "--train-session", "day1", "--test-session", "day2",
            "--policy", "bayes", "--runs", "1", "--json")  # fmt: skip
    assert json.loads(r.stdout)["summary"]


def test_electrodes_only_csv_set_encodes_what_it_can_and_replays(tmp_path):
    rng = np.random.default_rng(0)
    for k, obj in enumerate(OBJECTS):
        for trial in range(1, 6):
            x = _press(rng, k)
            cols = {f"ff_e{i + 1}": x[:, i] for i in range(24)}
            write_csv(tmp_path / "sp" / "press" / f"{obj}{trial}.csv", cols)
    mcap = tmp_path / "sp.mcap"
    run("import", "csv", tmp_path / "sp" / "*" / "*.csv", "--sensor", "biotac-sp",
        "--rate-hz", "100", "--labels", "{movement}/{object}{trial:d}.csv", "-o", mcap)  # fmt: skip
    table = tmp_path / "sp.features.parquet"
    bad = CliRunner().invoke(
        cli, ["encode", "biotac", str(mcap), "--features", "texture", "-o", str(table)]
    )
    assert bad.exit_code != 0 and "feature texture needs pac" in bad.output
    assert "Traceback" not in bad.output and not table.exists()
    run("encode", "biotac", mcap, "--features", "rich", "-o", table)
    t = read_table(table)
    assert t.names_for("press@none") == ["electrodes_total"] + [f"e{i}_delta" for i in range(1, 25)]
    assert np.isfinite(t.X_for("press@none")).all()
    r = run("replay", "identify", table, "--folds", "5", "--policy", "bayes", "--runs", "1",
            "--json")  # fmt: skip
    (row,) = json.loads(r.stdout)["summary"]
    assert row["accuracy"] > 0.9  # the press depth tells the objects apart


@pytest.mark.parametrize(("flavour", "storage"), [("ros1", "sqlite3"), ("ros2", "mcap")])
def test_shadow_bag_with_unplugged_fingers_encodes_and_replays(tmp_path, flavour, storage):
    ts = rw.typestore(flavour)
    rng = np.random.default_rng(1)
    msgs, t = [], rw.T0
    for rep in range(5):
        for k, obj in enumerate(OBJECTS):
            label = json.dumps({"object": obj, "movement": "press", "trial": str(rep)})
            msgs.append(("/labels", rw.STRING, t, rw.string(ts, label)))
            x = _press(rng, k, n=150)
            for i in range(len(x)):
                rows = []
                for f in range(5):
                    if f in (3, 4):  # unplugged: constant, and out of range
                        v = 0 if f == 3 else -1
                        rows.append({"pac": [v, v], "pdc": v, "tac": v, "tdc": v,
                                     "electrodes": [v] * 24})  # fmt: skip
                    else:
                        rows.append({"pac": rng.integers(2000, 2100, 2).tolist(),
                                     "pdc": int(2000 + (i >= 60) * (100 + 50 * k)),
                                     "tac": 2000, "tdc": 2000,
                                     "electrodes": x[i].tolist()})  # fmt: skip
                msgs.append(("/rh/tactile", rw.BIOTAC_ALL, t, rw.biotac_all(ts, flavour, t, rows)))
                t += 10_000_000
            t += 1_000_000_000
    bag = tmp_path / ("hand.bag" if flavour == "ros1" else "hand")
    rw.write_bag(bag, flavour, msgs, storage)
    mcap = tmp_path / "hand.mcap"
    r = run("import", "rosbag", bag, "-o", mcap, "--labels-from", "/labels")
    assert "biotac/F3: left out" in r.output and "biotac/F4: left out" in r.output
    table = tmp_path / "hand.features.parquet"
    run("encode", "biotac", mcap, "--features", "rich", "-o", table)
    names = read_table(table).names_for("press@none")
    assert "e24_delta" in names and "pdc_delta" in names
    assert "texture" not in names  # 2 PAC samples a frame (200 Hz) cannot carry 20-500 Hz
    r = run("replay", "identify", table, "--folds", "5", "--policy", "bayes", "--runs", "1",
            "--json")  # fmt: skip
    (row,) = json.loads(r.stdout)["summary"]
    assert row["accuracy"] > 0.9
