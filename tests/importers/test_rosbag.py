"""ROS bags in (rosbags' own writers make them) and out (rosbags and mcap_ros2 read them back)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.importers.rosbag import TopicMap, read_rosbag
from tacticli.store import read_trials
from tests.importers import rosbag_writer as rw

FLAVOURS = [("ros1", "sqlite3"), ("ros2", "sqlite3"), ("ros2", "mcap")]
DT = 10_000_000  # 100 Hz


def _bag_path(tmp: Path, flavour: str, storage: str, name: str = "run") -> Path:
    return tmp / (f"{name}.bag" if flavour == "ros1" else f"{name}_{storage}")


def _hand_rows(rng: np.random.Generator, i: int, positions=(0, 2)) -> list[dict]:
    return [
        {
            "position": p,
            "tdc": int(rng.integers(1500, 2500)),
            "tac": int(rng.integers(1500, 2500)),
            "pdc": int(rng.integers(1500, 2500)),
            "pac": rng.integers(0, 4096, 22).tolist(),
            "electrodes": rng.integers(0, 4096, 19).tolist(),
        }
        for p in positions
    ]


@pytest.mark.parametrize(("flavour", "storage"), FLAVOURS)
def test_biotac_hand_and_joint_state_import_every_value(tmp_path, flavour, storage):
    ts = rw.typestore(flavour)
    rng = np.random.default_rng(1)
    msgs, hand, joints = [], [], []
    for i in range(30):
        t = rw.T0 + i * DT
        rows = _hand_rows(rng, i)
        hand.append((t, rows))
        msgs.append(("/biotac_pub", rw.BIOTAC_HAND, t, rw.biotac_hand(ts, flavour, t + 7, rows)))
        pos, eff = rng.normal(size=2).tolist(), rng.normal(size=2).tolist()
        joints.append((t + 3, pos, eff))
        msgs.append(("/joint_states", rw.JOINT, t + 3, rw.joint_state(ts, flavour, t, pos, eff)))
    bag = rw.write_bag(_bag_path(tmp_path, flavour, storage), flavour, msgs, storage)

    out = tmp_path / "run.mcap"
    res = CliRunner().invoke(
        cli,
        ["import", "rosbag", str(bag), "-o", str(out), "--object", "mug", "--movement", "grasp"],
    )
    assert res.exit_code == 0, res.output
    (trial,) = read_trials(out)
    assert (trial.object, trial.movement.id) == ("mug", "grasp")
    assert set(trial.streams) == {"biotac/F0", "biotac/F2", "robot/displacement"}
    for k, p in enumerate((0, 2)):
        s = trial.streams[f"biotac/F{p}"]
        np.testing.assert_array_equal(s.t_ns, [t for t, _ in hand])  # wall-clock log times kept
        np.testing.assert_array_equal(s.device_t_ns, [t + 7 for t, _ in hand])
        for f in ("electrodes", "pac", "pdc", "tac", "tdc"):
            np.testing.assert_array_equal(s[f], [rows[k][f] for _, rows in hand])
    d = trial.streams["robot/displacement"]
    np.testing.assert_array_equal(d.t_ns, [t for t, _, _ in joints])
    np.testing.assert_array_equal(d["disp_rad"], [p for _, p, _ in joints])
    np.testing.assert_array_equal(d["effort"], [e for _, _, e in joints])


def _shadow_messages(ts, flavour, n=40, electrodes=24, start_contact=None):
    """A Shadow hand (BiotacAll) with fingers 3 and 4 unplugged: one constant, one at -1."""
    rng = np.random.default_rng(2)
    msgs, rows_all = [], []
    for i in range(n):
        t = rw.T0 + i * DT
        rows = []
        for f in range(5):
            if f == 3:
                row = {"pac": [0, 0], "pdc": 0, "tac": 0, "tdc": 0, "electrodes": [0] * electrodes}
            elif f == 4:
                row = {"pac": [-1, -1], "pdc": -1, "tac": -1, "tdc": -1}
                row["electrodes"] = [-1] * electrodes
            else:
                pdc = 2000 + (300 if start_contact and start_contact(i) else 0)
                row = {
                    "pac": rng.integers(0, 4096, 2).tolist(),
                    "pdc": int(pdc + rng.integers(0, 3)),
                    "tac": int(rng.integers(0, 4096)),
                    "tdc": int(rng.integers(0, 4096)),
                    "electrodes": rng.integers(0, 4096, electrodes).tolist(),
                }
            rows.append(row)
        rows_all.append((t, rows))
        msgs.append(("/rh/tactile", rw.BIOTAC_ALL, t, rw.biotac_all(ts, flavour, t, rows)))
    return msgs, rows_all


@pytest.mark.parametrize(("flavour", "storage"), FLAVOURS)
def test_shadow_biotac_sp_with_unplugged_fingers(tmp_path, flavour, storage):
    ts = rw.typestore(flavour)
    msgs, rows_all = _shadow_messages(ts, flavour)
    bag = rw.write_bag(_bag_path(tmp_path, flavour, storage), flavour, msgs, storage)
    out = tmp_path / "sp.mcap"
    res = CliRunner().invoke(
        cli,
        ["import", "rosbag", str(bag), "-o", str(out), "--topic", "/rh/tactile", "--object", "mug"],
    )
    assert res.exit_code == 0, res.output
    assert "biotac/F3: left out, every channel is constant" in res.output
    assert "biotac/F4: left out, values outside 0..4095" in res.output
    (trial,) = read_trials(out)
    assert sorted(trial.streams) == ["biotac/F0", "biotac/F1", "biotac/F2"]
    for f in range(3):
        s = trial.streams[f"biotac/F{f}"]
        assert s["electrodes"].shape == (40, 24)  # BioTac SP: 24 electrodes
        assert s["pac"].shape == (40, 2)  # two PAC samples per Shadow message
        for key in ("electrodes", "pac", "pdc", "tac", "tdc"):
            np.testing.assert_array_equal(s[key], [rows[f][key] for _, rows in rows_all])


def test_trials_from_a_label_topic(tmp_path):
    ts = rw.typestore("ros2")
    msgs, rows_all = _shadow_messages(ts, "ros2", n=60, electrodes=19)
    labels = [
        (rw.T0 + 5 * DT, {"object": "mug", "movement": "press", "trial": "1", "texture": "smooth"}),
        (rw.T0 + 25 * DT, "end"),
        (rw.T0 + 30 * DT, "object=cube,movement=slide,trial=2"),
    ]
    for t, lab in labels:
        text = lab if isinstance(lab, str) else json.dumps(lab)
        msgs.append(("/experiment/labels", rw.STRING, t, rw.string(ts, text)))
    bag = rw.write_bag(tmp_path / "labelled", "ros2", msgs, "mcap")
    out = tmp_path / "l.mcap"
    res = CliRunner().invoke(
        cli, ["import", "rosbag", str(bag), "-o", str(out), "--labels-from", "/experiment/labels"]
    )
    assert res.exit_code == 0, res.output
    assert "30 frames outside every trial were dropped" in res.output  # 0-4, 25-29; 3 fingers
    a, b = read_trials(out)
    assert (a.object, a.movement.id, a.labels["texture"]) == ("mug", "press", "smooth")
    assert (b.object, b.movement.id) == ("cube", "slide")
    np.testing.assert_array_equal(a.streams["biotac/F0"].t_ns, rw.T0 + np.arange(5, 25) * DT)
    np.testing.assert_array_equal(b.streams["biotac/F1"].t_ns, rw.T0 + np.arange(30, 60) * DT)
    np.testing.assert_array_equal(
        b.streams["biotac/F2"]["pdc"], [rows[2]["pdc"] for _, rows in rows_all[30:]]
    )


def test_trials_from_pauses_in_contact(tmp_path):
    ts = rw.typestore("ros1")
    touching = lambda i: 10 <= i < 20 or 35 <= i < 45  # noqa: E731
    msgs, _ = _shadow_messages(ts, "ros1", n=60, electrodes=19, start_contact=touching)
    bag = rw.write_bag(tmp_path / "gaps.bag", "ros1", msgs)
    trials = list(read_rosbag(bag, object="mug", trial_gap_s=0.1))
    assert len(trials) == 2
    cut = rw.T0 + ((19 + 35) * DT) // 2  # the middle of the pause
    assert (
        trials[0].streams["biotac/F0"].t_ns.max() < cut <= trials[1].streams["biotac/F0"].t_ns.min()
    )
    assert sum(len(t.streams["biotac/F0"]) for t in trials) == 60  # nothing dropped


def test_generic_arrays_through_map(tmp_path):
    ts = rw.typestore("ros2")
    rng = np.random.default_rng(3)
    values = [rng.integers(0, 60000, 7).astype(float).tolist() for _ in range(20)]
    msgs = [
        ("/skin", "std_msgs/msg/Float64MultiArray", rw.T0 + i * 20_000_000, rw.float_array(ts, v))
        for i, v in enumerate(values)
    ]
    bag = rw.write_bag(tmp_path / "skin", "ros2", msgs, "sqlite3")
    out = tmp_path / "skin.mcap"
    res = CliRunner().invoke(
        cli,
        ["import", "rosbag", str(bag), "-o", str(out), "--map", "/skin=cyskin/0", "--object", "x"],
    )
    assert res.exit_code == 0, res.output
    (trial,) = read_trials(out)
    assert trial.sensor == "cyskin"
    np.testing.assert_array_equal(trial.streams["cyskin/0"]["taxels"], values)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--map", "skin=cyskin/0"], "expected TOPIC=STREAM"),
        (["--map", "/skin=biotac/F0"], "--map streams are cyskin/<module> or robot/<name>"),
        (["--topic", "/nope", "--object", "x"], "no such topic of a known type"),
        ([], "name the object (--object)"),
    ],
)
def test_bad_invocations_are_one_line_errors(tmp_path, args, message):
    ts = rw.typestore("ros2")
    msgs, _ = _shadow_messages(ts, "ros2", n=3, electrodes=19)
    bag = rw.write_bag(tmp_path / "b", "ros2", msgs, "mcap")
    res = CliRunner().invoke(
        cli, ["import", "rosbag", str(bag), "-o", str(tmp_path / "o.mcap"), *args]
    )
    assert res.exit_code != 0
    assert message in res.output and "Traceback" not in res.output
    assert not (tmp_path / "o.mcap").exists()


def test_not_a_bag_is_a_one_line_error(tmp_path):
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    res = CliRunner().invoke(
        cli, ["import", "rosbag", str(junk), "-o", str(tmp_path / "o.mcap"), "--object", "x"]
    )
    assert res.exit_code != 0 and "Traceback" not in res.output
    last = res.output.strip().splitlines()[-1]
    assert last.startswith("error: ") and "junk.bag: not a readable ROS bag" in last


def test_topic_map_parse():
    assert TopicMap.parse("/p=robot/probe:pose.x:m") == TopicMap("/p", "robot/probe", "pose.x", "m")
    assert TopicMap.parse("/s=cyskin/1") == TopicMap("/s", "cyskin/1", "data", "mm")
