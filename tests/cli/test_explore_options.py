"""Options of ``explore identify`` and ``replay session`` checked for their effect (issue 19
part 4), over a real pty against ``emulate --commands`` or an in-process bridge:

- ``--supervised --learn wrong --half-life``: the memory decays by 0.5**(1/half-life) and learns
  the trials of the wrong claims only; ``--policy random --seed --run --phase``: the choices
  ``replay session`` re-derives from those streams; ``emulate --seed --run --phase``: the
  trials streamed are those ``replay identify`` draws there; ``replay session --json --atol``: a
  posterior nudged by 1e-6 differs at the default tolerance and passes at 1e-3.
- ``--robot-cmd --robot-shell``: the movement is made by a shell command (its ``>>`` works only
  through a shell); ``--trigger duration --duration``: each trial is cut at that length.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading

import numpy as np
import pytest

from tacticli.beliefs import read_beliefs
from tacticli.live.identify import DECISION_TOPIC
from tacticli.rig import emulate as em
from tacticli.store import ReadReport, SessionWriter, iter_file
from tests.live.helpers import xu_session
from tests.live.test_movers import fifo_lines

from .conftest import invoke


@pytest.fixture(scope="module")
def xu(tmp_path_factory):
    return xu_session(tmp_path_factory.mktemp("xu-live"))


def _records(path):
    rep = ReadReport()
    trials = list(iter_file(path, report=rep))
    return trials, rep


# stdin and stderr are read without click.get_text_stream (deprecated in click 8.5)
@pytest.mark.filterwarnings("error::DeprecationWarning")
def test_supervised_learning_policy_streams_and_the_audit(xu, tmp_path):
    recorded, _, original = xu
    beliefs = tmp_path / "memory.npz"
    shutil.copy(original, beliefs)
    draws = dict(seed=5, run=1, phase="correct", per_object=2, session="day2")
    pools = em.replay_draws(recorded, **draws)
    answers = "".join(f"{o}\n" for o in pools.schedule)  # the operator names the truth
    out = tmp_path / "sup.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    emu = subprocess.Popen(
        [sys.executable, "-m", "tacticli", "emulate", "--from", str(original.parent / "xu.mcap"),
         "--commands", "--session", "day2", "--per-object", "2", "--seed", "5", "--run", "1",
         "--phase", "correct", "--speed", "max", "--json"],
        stdout=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        port = emu.stdout.readline().split()[-1]
        res = invoke(
            "explore", "identify", port, "--sensor", "biotac", "--beliefs", beliefs, "-o", out,
            "--session", "day2", "--policy", "random", "--seed", "5", "--run", "1", "--phase",
            "correct", "--budget", "2", "--supervised", "--learn", "wrong", "--half-life", "2",
            "--baud", "115200", "--json", input=answers,
        )  # fmt: skip
        emu.communicate(timeout=60)
    finally:
        emu.kill()
    doc = json.loads(res.stdout)
    rows = doc["rows"]
    assert [r["truth"] for r in rows] == list(pools.schedule)
    trials, rep = _records(out)
    assert rep.sessions[0]["baud"] == "115200"  # --baud: the port's rate, as acquire serial's
    decisions = [d for topic, _, d in rep.records if topic == DECISION_TOPIC]
    assert {(d["seed"], d["run"], d["phase"]) for d in decisions} == {(5, 1, "correct")}
    # emulate --seed 5 --run 1 --phase correct streamed what replay identify draws there
    done = [d for d in decisions if d["outcome"] == "done"]
    other = em.replay_draws(recorded, **{**draws, "phase": "test"})
    want = [pools.draw(d["presentation"], d["pair"]) for d in done]
    alt = [other.draw(d["presentation"], d["pair"]) for d in done]
    got = [np.asarray(t.streams["biotac/F0"]["pdc"]) for t in trials]
    assert all(
        np.array_equal(g, w.streams["biotac/F0"]["pdc"]) for g, w in zip(got, want, strict=True)
    )
    assert not all(
        np.array_equal(g, a.streams["biotac/F0"]["pdc"]) for g, a in zip(got, alt, strict=True)
    )
    # --half-life 2: the memory's weights times 0.5**(1/2) first; --learn wrong: only the
    # trials of wrong claims joined the memory
    journal = (tmp_path / "memory.npz.journal").read_text().splitlines()
    assert json.loads(journal[0]) == {"decay": pytest.approx(0.5**0.5)}
    before, _ = read_beliefs(tmp_path / "memory.npz.before-day2.npz")
    after, _ = read_beliefs(beliefs)
    wrong = {r["presentation"] for r in rows if r["claim"] != r["truth"]}
    n_wrong_trials = sum(d["outcome"] == "done" and d["presentation"] in wrong for d in decisions)
    assert 0 < len(wrong) < len(rows)  # both kinds happened, so the test can tell them apart
    assert round(float((after.counts_ - before.counts_).sum())) == n_wrong_trials
    # the audit re-derives every random choice from the recorded seed, run and phase
    audit = invoke("replay", "session", out, "--beliefs", tmp_path / "memory.npz.before-day2.npz",
                   "--json")  # fmt: skip
    assert json.loads(audit.stdout) == {"decisions": len(decisions), "differences": []}
    # a posterior nudged by 1e-6: a difference at the default --atol, none at 1e-3
    bad = tmp_path / "nudged.mcap"
    with SessionWriter(bad) as w:
        for t in trials:
            w.write_trial(t)
        for i, (topic, t_ns, d) in enumerate(rep.records):
            if topic == DECISION_TOPIC and i == 1:
                post = d["posterior_after"]
                first = next(iter(post))
                d = {**d, "posterior_after": {**post, first: post[first] + 1e-6}}
            name, schema = rep.record_schemas[topic]
            w.write_record(topic, name, json.loads(schema), t_ns, d)
    mem = tmp_path / "memory.npz.before-day2.npz"
    strict = invoke("replay", "session", bad, "--beliefs", mem, "--json", ok=False)
    assert strict.exit_code == 1 and len(json.loads(strict.stdout)["differences"]) == 1
    loose = invoke("replay", "session", bad, "--beliefs", mem, "--json", "--atol", "1e-3")
    assert json.loads(loose.stdout)["differences"] == []


def test_robot_shell_command_duration_trigger_and_rrd(xu, viz, tmp_path):
    recorded, _, beliefs = xu
    fifo = tmp_path / "robot.fifo"
    os.mkfifo(fifo)
    day2 = [t for t in recorded if t.session == "day2"]
    pools = em.Pools(day2, np.random.default_rng(0), object="wood")
    stop = threading.Event()
    pty = em.PtyPort()
    bridge = em.Bridge(pty, pools, commands=False, lines=fifo_lines(fifo, stop))
    th = threading.Thread(target=bridge.run, daemon=True)
    th.start()
    out = tmp_path / "r.mcap"
    try:
        res = viz.run(
            "explore", "identify", pty.path, "--sensor", "biotac", "--beliefs", beliefs, "-o",
            out, "--session", "day2", "--policy", "fixed", "--budget", "2", "--threshold",
            "0.999999", "--presentations", "1", "--robot-shell", "--robot-cmd",
            f"echo {{movement}}@{{morphology}} {{presentation}} >> {fifo}",
            "--trigger", "duration", "--duration", "1.5", "--json",
        )  # fmt: skip
    finally:
        stop.set()
        with open(fifo, "w"):
            pass  # wake the reader so it sees stop
        th.join(10)
        pty.close()
    doc = json.loads(res.stdout)
    trials, rep = _records(out)
    done = [d for _, _, d in rep.records if d.get("outcome") == "done"]
    assert len(done) == len(trials) == doc["trials"] == 2  # press, then slide (fixed policy)
    assert bridge.stats.streamed[0].startswith("day2_wood_press")
    for t in trials:  # cut at 1.5 s from the trial's start: 150 frames at 100 Hz
        s = t.streams["biotac/F0"]
        assert len(s) <= 151 and (s.device_t_ns[-1] - s.device_t_ns[0]) <= 1.5e9
    # the live view: every PDC value as recorded, and the presentation's posterior
    pdc = np.concatenate([t.streams["biotac/F0"]["pdc"] for t in trials])
    np.testing.assert_array_equal(
        res["/raw/biotac/F0/pdc"].array("Scalars:scalars", "time")[:, 0], pdc
    )
    assert [p for p in res.paths("/identify/") if p.endswith("/posterior")]


def test_explore_coopt_live_view_to_rrd_connect_and_spawn(
    cyskin_dir, cyskin_beliefs, viz, tmp_path
):
    """The robot-command path of ``explore coopt`` on the small CySkin session (objects and
    pairs of ``cyskin_beliefs``); the live view reaches the file and both viewers."""
    from tacticli.store import read_trials

    trials = read_trials(cyskin_dir / "day2.mcap")
    objects = tmp_path / "objects.yaml"
    objects.write_text(
        "".join(
            f"- {{name: {n}, geometry: {'round' if n[0] == 'r' else 'edged'}, "
            f"texture: {'rough' if n[1] == 'r' else 'smooth'}, "
            f"stiffness: {'hard' if n[2] == 'h' else 'soft'}}}\n"
            for n in sorted({t.object for t in trials})
        )
    )
    fifo = tmp_path / "robot.fifo"
    os.mkfifo(fifo)
    robot = f"sh -c 'echo \"$0 0 $1\" > {fifo}' {{movement}}@{{morphology}} {{object}}"
    stop = threading.Event()
    pty = em.PtyPort()
    bridge = em.Bridge(pty, em.Pools(trials, np.random.default_rng(0)), commands=False,
                       lines=fifo_lines(fifo, stop))  # fmt: skip
    th = threading.Thread(target=bridge.run, daemon=True)
    th.start()
    try:
        c = viz.run(
            "explore", "coopt", pty.path, "--sensor", "cyskin", "--objects", objects,
            "--beliefs", cyskin_beliefs, "-o", tmp_path / "co.mcap", "--iterations", "2",
            "--robot-cmd", robot, "--mount", "rig", "--json",
        )  # fmt: skip
    finally:
        stop.set()
        with open(fifo, "w"):
            pass  # wake the reader so it sees stop
        th.join(10)
        pty.close()
    doc = json.loads(c.stdout)
    _, rep = _records(tmp_path / "co.mcap")
    decisions = [d for _, _, d in rep.records]
    bars = c["/live/accuracy/bars"].values("value", "time")
    assert bars == [list(d["accuracy_after"].values()) for d in decisions]
    assert bars[-1] == list(doc["final_accuracy"].values())
