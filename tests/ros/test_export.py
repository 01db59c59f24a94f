"""tacticli session -> ROS 2 bag -> rosbags, mcap_ros2 and `import rosbag` read every value."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from tacticli.cli.main import cli
from tacticli.ros import msg_files
from tacticli.store import read_trials, write_session
from tests.store.conftest import assert_same_trial, make_trials


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("ros2")
    src = root / "day1.mcap"
    write_session(src, make_trials(n=3, frames=40))
    out = root / "day1_ros2"
    res = CliRunner().invoke(cli, ["export", "ros2", str(src), "-o", str(out)])
    assert res.exit_code == 0, res.output
    return src, out


def _expected(src: Path) -> dict[str, list]:
    """Per topic, every message's fields as the session holds them."""
    out: dict[str, list] = {"/tacticli/trial": []}
    for t in read_trials(src):
        out["/tacticli/trial"].append(("start", t.trial_id, {"event": "start", **t.header()}))
        for name, s in t.streams.items():
            topic = {"biotac": f"/{name}/frame", "cyskin": f"/{name}/taxels"}.get(
                name.split("/")[0], f"/{name}"
            )
            for i in range(len(s)):
                row = {k: np.asarray(v[i]) for k, v in s.fields.items()}
                out.setdefault(topic, []).append(
                    (int(s.t_ns[i]), int(s.device_t_ns[i]), t.trial_id, row)
                )
        out["/tacticli/trial"].append(("end", t.trial_id, None))
    return out


def _check_frame(msg, expected, topic):
    t_ns, dev_ns, trial_id, row = expected
    assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == t_ns
    assert msg.trial_id == trial_id
    assert msg.device_time_us == dev_ns // 1000
    if topic.endswith("/frame"):
        for f in ("electrodes", "pac"):
            np.testing.assert_array_equal(np.asarray(getattr(msg, f)), row[f])
        assert (msg.pdc, msg.tac, msg.tdc) == (row["pdc"], row["tac"], row["tdc"])
    elif topic.endswith("/taxels"):
        np.testing.assert_array_equal(np.asarray(msg.taxels), row["taxels"])
    else:
        assert msg.unit == "mm"
        np.testing.assert_array_equal(np.asarray(msg.values), row["disp_mm"])


def _by_topic(messages):
    got: dict[str, list] = {}
    for topic, t, msg in messages:
        got.setdefault(topic, []).append((t, msg))
    for v in got.values():
        v.sort(key=lambda r: r[0])
    return got


def _compare(got, src):
    exp = _expected(src)
    assert set(got) == set(exp)
    for topic, rows in exp.items():
        assert len(got[topic]) == len(rows), topic
        if topic == "/tacticli/trial":
            for (_, msg), (event, tid, header) in zip(got[topic], rows, strict=True):
                assert (msg.event, msg.trial_id) == (event, tid)
                if header is not None:
                    assert json.loads(msg.header_json) == header
            continue
        rows = sorted(rows, key=lambda r: r[0])
        for (t, msg), e in zip(got[topic], rows, strict=True):
            assert t == e[0]
            _check_frame(msg, e, topic)


def test_rosbags_reads_every_value(exported):
    from rosbags.highlevel import AnyReader

    src, out = exported
    with AnyReader([out]) as reader:  # no tacticli types given: the bag's own definitions
        got = _by_topic(
            (c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()
        )
    _compare(got, src)


def test_mcap_ros2_reads_every_value(exported):
    src, out = exported
    (mcap_file,) = out.glob("*.mcap")
    with open(mcap_file, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        got = _by_topic(
            (c.topic, m.log_time, msg) for _, c, m, msg in reader.iter_decoded_messages()
        )
    _compare(got, src)


def test_bag_carries_the_shipped_definitions(exported):
    _, out = exported
    meta = (out / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in meta
    (mcap_file,) = out.glob("*.mcap")
    with open(mcap_file, "rb") as fh:
        schemas = {s.name: s.data.decode() for s in make_reader(fh).get_summary().schemas.values()}
    shipped = msg_files()
    for name in ("tacticli_msgs/msg/BioTacFrame", "tacticli_msgs/msg/TrialEvent"):
        body = "\n".join(
            ln for ln in shipped[name].splitlines() if ln.strip() and not ln.startswith("#")
        )
        assert schemas[name].startswith(body)


def test_round_trip_through_import_rosbag_is_exact(exported, tmp_path):
    src, out = exported
    back = tmp_path / "back.mcap"
    res = CliRunner().invoke(cli, ["import", "rosbag", str(out), "-o", str(back)])
    assert res.exit_code == 0, res.output
    a, b = read_trials(src), read_trials(back)
    assert len(a) == len(b) == 3
    for x, y in zip(a, b, strict=True):
        assert_same_trial(x, y)


def test_export_refuses_an_existing_folder(exported, tmp_path):
    src, _ = exported
    (tmp_path / "there").mkdir()
    res = CliRunner().invoke(cli, ["export", "ros2", str(src), "-o", str(tmp_path / "there")])
    assert res.exit_code != 0 and "already exists" in res.output
