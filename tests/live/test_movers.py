"""The two movement paths without a command channel, end to end over a real pty: a robot
command (run without a shell, its exit code checked) and the operator on stdin."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.errors import InputError
from tacticli.live.identify import LiveOptions, RobotCommand, explore_identify
from tacticli.records import Movement
from tacticli.rig import emulate as em
from tacticli.rig import serial as acq
from tacticli.store import ReadReport, iter_file, write_session

from .helpers import xu_session

ROBOT = """
import sys
fifo, pair, presentation, fail = sys.argv[1:]
if pair.startswith(fail):
    sys.stderr.write("gripper fault\\n")
    sys.exit(3)
with open(fifo, "w") as f:  # the 'robot' moves: the rig streams what it touched
    f.write(f"{pair} {presentation}\\n")
"""


@pytest.fixture(scope="module")
def xu(tmp_path_factory):
    return xu_session(tmp_path_factory.mktemp("xu"))


def fifo_lines(path: Path, stop: threading.Event):
    """Lines written to a FIFO by any number of writers, until ``stop``."""
    while not stop.is_set():
        with open(path) as f:
            yield from f


def test_robot_command_makes_the_movements_and_a_failing_one_is_recorded(xu, tmp_path):
    recorded, _, beliefs = xu
    fifo = tmp_path / "robot.fifo"
    os.mkfifo(fifo)
    script = tmp_path / "robot.py"
    script.write_text(ROBOT)
    day2 = [t for t in recorded if t.session == "day2"]
    pools = em.Pools(day2, np.random.default_rng(0), object="wood")
    stop = threading.Event()
    pty = em.PtyPort()
    bridge = em.Bridge(pty, pools, commands=False, lines=fifo_lines(fifo, stop))
    th = threading.Thread(target=bridge.run, daemon=True)
    th.start()
    # {pair} etc. substituted word by word; the 'robot' fails every slide
    robot = RobotCommand(f"{sys.executable} {script} {fifo} {{movement}}@{{morphology}} "
                         "{presentation} slide")  # fmt: skip
    port = acq.open_port(pty.path)
    try:
        res = explore_identify(port, tmp_path / "r.mcap", beliefs, sensor="biotac",
                               session="day2", mover=robot,
                               options=LiveOptions(policy="fixed", budget=3, threshold=0.999999,
                                                   presentations=1))  # fmt: skip
    finally:
        port.close()
        stop.set()
        with open(fifo, "w"):
            pass  # wake the reader so it sees stop
        th.join(10)
        pty.close()
    rep = ReadReport()
    trials = list(iter_file(tmp_path / "r.mcap", report=rep))
    got = [(d["pair"], d["outcome"]) for _, _, d in rep.records]
    assert got[:2] == [("press@none", "done"), ("slide@none", "failed")]
    assert rep.records[1][2]["reason"] == "the robot command exited 3: gripper fault"
    assert len(trials) == sum(o == "done" for _, o in got) == res.trials
    assert bridge.stats.streamed[0].startswith("day2_wood_press")


def test_robot_command_template_is_substituted_per_word_and_checked():
    mov = Movement("press", "press", {"force_n": 1.5}, 4.0)
    r = RobotCommand("ros2 action send_goal /touch t 'movement: {movement}, force: {force_n}'")
    assert r.argv(mov, "none", 2) == [
        "ros2", "action", "send_goal", "/touch", "t", "movement: press, force: 1.5",
    ]  # fmt: skip
    sh = RobotCommand("echo {movement} {params} > /dev/null", shell=True)
    assert sh.argv(mov, "none", 0) == "echo press '{\"force_n\": 1.5}' > /dev/null"
    with pytest.raises(InputError, match="unknown field 'speed'"):
        RobotCommand("go {speed}").argv(mov, "none", 0)


def test_the_operator_makes_each_movement_through_stdin(xu, tmp_path):
    recorded, _, beliefs = xu
    src = tmp_path / "day2.mcap"
    write_session(src, [t for t in recorded if t.session == "day2"])
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    emu = subprocess.Popen(
        [sys.executable, "-m", "tacticli.cli.main", "emulate", "--from", str(src),
         "--no-commands", "--object", "copper", "--speed", "max", "--json"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        path = emu.stdout.readline().split()[-1]
        # the operator's hands: the rig streams what they touch (fixed policy: press, slide)
        emu.stdin.write("press@none\nslide@none\n")
        emu.stdin.flush()
        out = tmp_path / "op.mcap"
        r = CliRunner().invoke(
            cli,
            ["explore", "identify", path, "--sensor", "biotac", "--beliefs", str(beliefs),
             "-o", str(out), "--policy", "fixed", "--budget", "2", "--threshold", "0.999999",
             "--operator", "--json"],
            input="\n\nq\n",
        )  # fmt: skip
        assert r.exit_code == 0, r.output
        assert "[presentation 0] make press (press" in r.stderr
        doc = json.loads(r.stdout)
        emu.stdin.close()
    finally:
        emu.kill()
        emu.wait(10)
    assert doc["stopped"] == "quit" and doc["presentations"] >= 1
    assert doc["rows"][0]["movements"][0] == "press@none"
    rep = ReadReport()
    trials = list(iter_file(out, report=rep))
    assert [d["outcome"] for _, _, d in rep.records] == ["done"] * len(trials)
    assert len(trials) == doc["trials"] >= 1
