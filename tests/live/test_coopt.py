"""Live co-optimisation (``explore coopt``) over a real pty against the emulator replaying
Scimeca 2020's experiment_1 touches: the choices, accuracies and best pair of ``replay coopt``;
the morphology prompt only on changes; the robot-command path; --per-second's mount cost."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.encode import encoder_from_dict
from tacticli.live.audit import audit_session, device_timed
from tacticli.replay import coopt_run, prepare_coopt, spawn_seeds
from tacticli.replay.cooptimiser import coopt_seed, replay_coopt_session
from tacticli.rig import emulate as em
from tacticli.store import ReadReport, iter_file, write_session
from tacticli.viz.readback import read_rrd

from .helpers import BridgeThread

GRID = "pairs: [a0@0mm, a1@0mm, a0@3mm]\n"
PAIRS = ("a0@0mm", "a0@3mm", "a1@0mm")  # sorted, as the loop visits them
OBJECTS = ("rrh", "rsh", "srh", "ssh")  # two rough, two smooth
OBJECTS_YAML = "".join(
    f"- {{name: {n}, geometry: {'round' if n[0] == 'r' else 'edged'}, "
    f"texture: {'rough' if n[1] == 'r' else 'smooth'}, "
    f"stiffness: {'hard' if n[2] == 'h' else 'soft'}}}\n"
    for n in OBJECTS
)
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def emulator(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tacticli.cli.main", "emulate", *args, "--port", "pty",
         "--speed", "max", "--taxel-offset", "1000", "--json"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip


def explore(*args: str, input: str | None = None):
    return CliRunner().invoke(cli, ["explore", "coopt", *args, "--sensor", "cyskin"], input=input)


def small(exp1, tmp_path):
    """(recording of OBJECTS under PAIRS, objects YAML, grid YAML) for the small sessions."""
    trials = [t for t in exp1[0] if t.object in OBJECTS and t.pair in PAIRS]
    src = tmp_path / "small.mcap"
    write_session(src, trials)
    (tmp_path / "objects.yaml").write_text(OBJECTS_YAML)
    (tmp_path / "grid.yaml").write_text(GRID)
    return trials, src, str(tmp_path / "objects.yaml"), str(tmp_path / "grid.yaml")


def test_live_coopt_on_scimeca_touches_finds_replay_coopts_best_pair(exp1, tmp_path):
    _, table, beliefs = exp1
    seed, run, T = 3, 1, 40
    emu = emulator("--from", str(beliefs.with_name("exp1.mcap")), "--commands", "--coopt",
                   "--seed", str(seed), "--run", str(run))  # fmt: skip
    try:
        port = emu.stdout.readline().split()[-1]
        out = tmp_path / "live.mcap"
        r = explore(port, "--objects", "scimeca2020", "--task", "texture", "--beliefs",
                    str(beliefs), "-o", str(out), "--iterations", str(T), "--seed", str(seed),
                    "--run", str(run), "--mount", "rig", "--session", "s1", "--json")  # fmt: skip
        emu.wait(30)
    finally:
        emu.kill()
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    data = prepare_coopt(table, "texture", covariance="full")
    ss = spawn_seeds(seed, run + 1)[run]
    # the live loop has only the trials it gathered to test on: the replay's "gathered" estimate
    rep = coopt_run(data, "bayes", ss, iterations=T, held_out="gathered")
    assert [row["pair"] for row in doc["rows"]] == list(rep.chosen)
    assert [row["accuracy"] for row in doc["rows"]] == rep.accuracy.tolist()  # to the last bit
    assert [row["best_so_far"] for row in doc["rows"]] == rep.best_so_far.tolist()
    assert list(doc["initial_accuracy"].values()) == rep.initial_accuracy.tolist()
    rep = coopt_run(data, "bayes", ss, iterations=T, held_out="gathered", final=True)
    assert list(doc["final_accuracy"].values()) == rep.final_accuracy.tolist()
    assert doc["best_pair"] == rep.final_best
    assert doc["best_accuracy"] == rep.final_accuracy[data.pairs.index(rep.final_best)]
    # replay coopt's own run (every recorded trial tested: an oracle) makes the same choices and
    # rates the same pair best, the pair with the highest full-data accuracy (Table I)
    oracle = coopt_run(data, "bayes", ss, iterations=T, final=True)
    assert list(oracle.chosen) == list(rep.chosen)
    assert oracle.final_best == doc["best_pair"] == "a1@5mm" and data.best_pairs == ["a1@5mm"]
    # the running maximum (Fig. 7) is biased upwards: it first rated another pair best
    assert rep.chosen[int(np.argmax(rep.accuracy))] != doc["best_pair"]
    assert doc["trials"] == 27 * 8 + T * 8 and doc["stopped"] == "done"
    # mounts: one per morphology for the initial belief, then each change the policy made
    morphs = ["5mm"] + [p.split("@")[1] for p in rep.chosen]
    changes = sum(a != b for a, b in itertools.pairwise(morphs))
    assert doc["mounts"] == 3 + changes and doc["morphology_changes"] == 2 + changes
    rep_file = ReadReport()
    got = list(iter_file(out, report=rep_file))
    assert len(got) == doc["trials"] and got[0].trial_id.startswith("s1-")
    assert {t.labels["texture"] for t in got} == {"rough", "smooth"}
    decisions = [d for _, _, d in rep_file.records]
    assert [d["iteration"] for d in decisions] == list(range(T + 1))
    assert audit_session(out, beliefs) == (T + 1, [])
    # a tampered decision is reported, one line
    x = encoder_from_dict(table.encoder).transform([device_timed(t) for t in got])
    features = dict(zip(x.trial_id.tolist(), x.X, strict=True))
    decisions[7] = {**decisions[7], "accuracy": decisions[7]["accuracy"] + 0.01}
    n, problems = replay_coopt_session(decisions, features)
    assert n == T + 1 and len(problems) == 1 and problems[0].startswith("iteration 7: accuracy")


def test_operator_is_asked_to_mount_only_when_the_morphology_changes(exp1, tmp_path):
    _, src, objects, grid = small(exp1, tmp_path)
    beliefs = exp1[2]
    T = 4
    # the systematic sweep of seed 0 and the order the loop visits pairs and objects
    order = [PAIRS[i] for i in coopt_seed(0, 0)[1].permutation(len(PAIRS))]
    initial = ["a0@0mm", "a1@0mm", "a0@3mm"]  # 0mm's pairs, then 3mm's
    seq = initial + [order[t % len(order)] for t in range(T)]
    mounts, on = [], None
    for p in seq:
        if p.split("@")[1] != on:
            on = p.split("@")[1]
            mounts.append(on)
    touches = [(p, o) for p in seq for o in OBJECTS]
    emu = emulator("--from", str(src), "--no-commands", "--coopt")
    try:
        port = emu.stdout.readline().split()[-1]
        # the operator's hands: the rig streams what they touch
        emu.stdin.write("".join(f"{p} 0 {o}\n" for p, o in touches))
        emu.stdin.flush()
        r = explore(port, "--objects", objects, "--task", "texture", "--grid", grid,
                    "--beliefs", str(beliefs), "-o", str(tmp_path / "op.mcap"), "--iterations",
                    str(T), "--policy", "systematic", "--operator", "--json",
                    input="\n" * (len(mounts) + len(touches)))  # fmt: skip
        emu.stdin.close()
    finally:
        emu.kill()
        emu.wait(10)
    assert r.exit_code == 0, r.output
    prompts = [ln.split(" — ")[0] for ln in r.stderr.split("> ") if "mount morphology" in ln]
    assert [p.split()[2] for p in prompts] == mounts and len(mounts) < len(seq)
    assert "make a0 (" in r.stderr and "with 0mm on rrh" in r.stderr
    doc = json.loads(r.stdout)
    assert [row["pair"] for row in doc["rows"]] == seq[len(initial) :]
    assert doc["mounts"] == len(mounts) and doc["morphology_changes"] == len(mounts) - 1
    assert [row["changed"] for row in doc["rows"]] == [
        a.split("@")[1] != b.split("@")[1] for a, b in itertools.pairwise(seq[2:])
    ]


def fifo_lines(path, stop: threading.Event):
    while not stop.is_set():
        with open(path) as f:
            yield from f


def test_robot_command_path_and_per_second_weighs_the_mount_cost(exp1, tmp_path):
    trials, _, objects, grid = small(exp1, tmp_path)
    beliefs = exp1[2]
    fifo = tmp_path / "robot.fifo"
    os.mkfifo(fifo)
    # the 'robot' touches the object it is given: the rig streams that touch
    robot = f"sh -c 'echo \"$0 0 $1\" > {fifo}' {{movement}}@{{morphology}} {{object}}"
    docs = []
    rrd = tmp_path / "live.rrd"
    runs = (["--trigger", "duration", "--duration", "1.2"],
            ["--per-second", "--change-s", "1000", "--rrd", str(rrd)])  # fmt: skip
    for extra in runs:
        stop = threading.Event()
        pty = em.PtyPort()
        bridge = em.Bridge(pty, em.Pools(trials, np.random.default_rng(0)), commands=False,
                           lines=fifo_lines(fifo, stop), taxel_offset=1000)  # fmt: skip
        th = threading.Thread(target=bridge.run, daemon=True)
        th.start()
        try:
            r = explore(pty.path, "--objects", objects, "--grid", grid, "--beliefs",
                        str(beliefs), "-o", str(tmp_path / f"r{len(docs)}.mcap"),
                        "--iterations", "6", "--robot-cmd", robot, "--mount", "rig", "--json",
                        *extra)  # fmt: skip
        finally:
            stop.set()
            with open(fifo, "w"):
                pass  # wake the reader so it sees stop
            th.join(10)
            pty.close()
        assert r.exit_code == 0, r.output
        docs.append(json.loads(r.stdout))
        # every touch was the robot's: the streamed trials are the objects the loop named
        streamed = [t for t in trials if t.trial_id in set(bridge.stats.streamed)]
        assert sorted({t.object for t in streamed}) == list(OBJECTS)
        assert docs[-1]["trials"] == len(bridge.stats.streamed) == (3 + 6) * len(OBJECTS)
    plain, per_s = docs
    # run 1 cut its trials 1.2 s after their first frame (device clock), not at the trial
    # events: a touch's 4 frames are 0.5 s apart, so a cut keeps at most 3 of one touch
    cut = [t.streams["cyskin/0"] for t in iter_file(tmp_path / "r0.mcap")]
    assert all(s.device_t_ns[-1] - s.device_t_ns[0] <= 1.2e9 for s in cut)
    assert min(len(s) for s in cut) == 3
    assert plain["task"] == "texture"  # the beliefs' task
    # a change costing 1000 s against 4 touches of 1 s: per second never changes the filter
    assert per_s["morphology_changes"] == 1 < plain["morphology_changes"]
    assert {row["pair"].split("@")[1] for row in per_s["rows"]} == {"3mm"}
    # the live view: each iteration's held-out accuracy of every pair, its ranking and log line
    rep = ReadReport()
    list(iter_file(tmp_path / "r1.mcap", report=rep))
    decisions = [d for _, _, d in rep.records]
    c = read_rrd(rrd)
    bars = c["/live/accuracy/bars"].values("value", "time")
    assert bars == [list(d["accuracy_after"].values()) for d in decisions]
    assert bars[-1] == list(per_s["final_accuracy"].values())
    ranked = c["/live/ranking/bars"].values("name", "time")
    assert ranked == [[e["pair"] for e in d["ranking"]] for d in decisions if d.get("ranking")]
    log = [x[0] for x in c["/live/log"].values("TextLog:text", "time")]
    assert [x for x in log if x.startswith("iteration ")] == [
        d["message"] for d in decisions[1:]
    ] and log[-1].startswith("session ended: ")


def test_a_restarted_session_carries_on_where_it_stopped(exp1, tmp_path):
    _, src, objects, grid = small(exp1, tmp_path)
    _, table, beliefs = exp1
    emu = emulator("--from", str(src), "--commands", "--coopt", "--serve")
    common = ["--objects", objects, "--grid", grid, "--beliefs", str(beliefs), "--mount", "rig",
              "--session", "s", "--json"]  # fmt: skip
    try:
        port = emu.stdout.readline().split()[-1]
        first = tmp_path / "a.mcap"
        r1 = explore(port, *common, "-o", str(first), "--iterations", "3")
        assert r1.exit_code == 0, r1.output
        # the host stopped (here: after 3 iterations); a new one carries on, the same bridge
        # serving (its draws go on as replay coopt's)
        r2 = explore(port, *common, "-o", str(tmp_path / "b.mcap"), "--iterations", "7",
                     "--resume", str(first))  # fmt: skip
        assert r2.exit_code == 0, r2.output
        bad = explore(port, *common, "-o", str(tmp_path / "c.mcap"), "--resume", str(first),
                      "--seed", "1")  # fmt: skip
        # nothing left to do: the study's table, aligned
        table_out = explore(port, *common[:-1], "-o", str(tmp_path / "d.mcap"), "--iterations",
                            "7", "--resume", str(tmp_path / "b.mcap"))  # fmt: skip
    finally:
        emu.kill()
        emu.wait(10)
    assert bad.exit_code != 0 and "ran with seed 0, not 1" in bad.output
    assert table_out.exit_code == 0, table_out.output
    lines = table_out.stdout.splitlines()
    head = next(ln for ln in lines if ln.split()[:2] == ["iteration", "pair"])
    rows = [ln for ln in lines if ln.split() and ln.split()[0].isdigit()]
    assert len(rows) == 7 and all(ln.index(r["pair"]) == head.index("pair")
                                  for ln, r in zip(rows, json.loads(r2.stdout)["rows"],
                                                   strict=True))  # fmt: skip
    best = next(ln for ln in lines if ln.split()[:1] == ["best_pair"])
    assert best.split()[1] == json.loads(r2.stdout)["best_pair"]
    a, b = json.loads(r1.stdout), json.loads(r2.stdout)
    keep = np.isin(table.object, OBJECTS) & np.isin(table.pair, PAIRS)
    data = prepare_coopt(table.subset(keep), "texture", covariance="full")
    rep = coopt_run(data, "bayes", spawn_seeds(0, 1)[0], iterations=7, held_out="gathered")
    assert b["rows"][:3] == a["rows"]
    assert [row["pair"] for row in b["rows"]] == list(rep.chosen)
    assert [row["accuracy"] for row in b["rows"]] == rep.accuracy.tolist()
    assert b["trials"] == (3 + 7) * len(OBJECTS) and b["iterations"] == 7
    # the new file holds the whole session: it audits on its own
    assert audit_session(tmp_path / "b.mcap", beliefs) == (8, [])


def test_sigkill_mid_session_then_recover_and_resume_loses_and_wastes_no_trial(exp1, tmp_path):
    _, src, objects, grid = small(exp1, tmp_path)
    beliefs = exp1[2]
    # a rig at ten times its real rate (1.5 s a touch): the kill lands inside the session
    emu = subprocess.Popen(
        [sys.executable, "-m", "tacticli.cli.main", "emulate", "--from", str(src), "--commands",
         "--coopt", "--serve", "--port", "pty", "--idle", "0", "--speed", "10", "--taxel-offset",
         "1000"],
        stdout=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip
    out = tmp_path / "live.mcap"
    common = ["--sensor", "cyskin", "--objects", objects, "--grid", grid, "--beliefs",
              str(beliefs), "--mount", "rig", "--iterations", "5"]  # fmt: skip
    try:
        port = emu.stdout.readline().split()[-1]
        live = subprocess.Popen(
            [sys.executable, "-m", "tacticli.cli.main", "explore", "coopt", port, *common,
             "-o", str(out), "--session", "k"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV,
        )  # fmt: skip

        def decisions_so_far() -> int:
            found = sorted(out.parent.glob(out.name + ".*.partial"))
            if not found or found[0].stat().st_size < 100:
                return 0
            rep = ReadReport()
            list(iter_file(found[0], report=rep, partial=True, decode=False))
            return len(rep.records)

        end = time.monotonic() + 60
        while decisions_so_far() < 2:  # the initial belief and one iteration are in the file
            assert time.monotonic() < end and live.poll() is None, "timed out"
            time.sleep(0.05)
        live.send_signal(signal.SIGKILL)
        live.wait(10)
        fixed = tmp_path / "fixed.mcap"
        partial = sorted(out.parent.glob(out.name + ".*.partial"))[0]
        r = CliRunner().invoke(cli, ["recover", str(partial), "-o", str(fixed)])
        assert r.exit_code == 0, r.output
        again = tmp_path / "again.mcap"
        r = explore(port, *common[2:], "-o", str(again), "--session", "k", "--resume",
                    str(fixed), "--json")  # fmt: skip
    finally:
        emu.kill()
        emu.wait(10)
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    rep = ReadReport()
    before = [t for t in iter_file(fixed, report=rep, partial=True) if t.complete]
    old = [d for _, _, d in rep.records]
    rep2 = ReadReport()
    after = list(iter_file(again, report=rep2))
    new = [d for _, _, d in rep2.records]
    assert doc["iterations"] == 5 and doc["stopped"] == "done"
    assert new[: len(old)] == old  # the killed session's decisions, as made
    # every finished trial of the killed session is in the new file, and used
    used = {e["trial_id"] for d in new for e in d["trials"]}
    assert {t.trial_id for t in before} <= {t.trial_id for t in after}
    assert {t.trial_id for t in before} <= used
    assert audit_session(again, beliefs) == (6, [])


def test_a_pair_the_rig_has_no_trial_left_of_is_exhausted_as_in_the_replay(exp1, tmp_path):
    _, src, objects, grid = small(exp1, tmp_path)
    _, table, beliefs = exp1
    emu = emulator("--from", str(src), "--commands", "--coopt", "--seed", "2")
    try:
        port = emu.stdout.readline().split()[-1]
        r = explore(port, "--objects", objects, "--grid", grid, "--beliefs", str(beliefs),
                    "-o", str(tmp_path / "x.mcap"), "--iterations", "40", "--seed", "2",
                    "--mount", "rig", "--json")  # fmt: skip
    finally:
        emu.kill()
        emu.wait(10)
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    keep = np.isin(table.object, OBJECTS) & np.isin(table.pair, PAIRS)
    data = prepare_coopt(table.subset(keep), "texture", covariance="full")
    # until every pair is exhausted: 10 recorded touches per object and pair, 1 initial
    rep = coopt_run(data, "bayes", spawn_seeds(2, 1)[0], held_out="gathered")
    assert rep.iterations == data.max_iterations == 27
    assert doc["stopped"] == "exhausted" and doc["iterations"] == 27
    assert [row["pair"] for row in doc["rows"]] == list(rep.chosen)
    assert [row["accuracy"] for row in doc["rows"]] == rep.accuracy.tolist()


def test_a_session_stopped_inside_the_initial_belief_still_ends_the_live_view(exp1, tmp_path):
    trials, _, objects, grid = small(exp1, tmp_path)
    # the rig has no touch of rsh under a0@3mm: the initial belief stops there (its 10th touch)
    served = [t for t in trials if (t.object, t.pair) != ("rsh", "a0@3mm")]
    rrd = tmp_path / "live.rrd"
    with BridgeThread(em.Pools(served, np.random.default_rng(0)), taxel_offset=1000) as rig:
        r = explore(rig.path, "--objects", objects, "--grid", grid, "--beliefs", str(exp1[2]),
                    "-o", str(tmp_path / "x.mcap"), "--mount", "rig", "--rrd", str(rrd),
                    "--json")  # fmt: skip
    assert r.exit_code == 1, r.output  # the study did not finish
    doc = json.loads(r.stdout)
    assert doc["stopped"] == "refused" and doc["iterations"] == 0 and doc["trials"] == 9
    assert "initial belief: a0@3mm on rsh" in doc["reason"]
    log = [x[0] for x in read_rrd(rrd)["/live/log"].values("TextLog:text", "time")]
    assert log[-1].startswith("session ended: ") and "stopped=refused" in log[-1]


def test_timeout_cuts_a_movement_short_and_baud_is_recorded(exp1, tmp_path):
    trials, _, objects, grid = small(exp1, tmp_path)
    docs, reports = [], []
    # the beliefs give no durations (0 s): each attempt waits --timeout, not the default 10 s
    for robot in ("sleep 30", "true"):  # the robot hangs; the robot is done but nothing streams
        out = tmp_path / f"{robot[0]}.mcap"
        with BridgeThread(em.Pools(trials, np.random.default_rng(0)), taxel_offset=1000) as rig:
            r = explore(rig.path, "--objects", objects, "--grid", grid, "--beliefs",
                        str(exp1[2]), "-o", str(out), "--mount", "rig", "--robot-cmd", robot,
                        "--timeout", "0.2", "--baud", "115200", "--json")  # fmt: skip
        assert r.exit_code == 1, r.output
        docs.append(json.loads(r.stdout))
        reports.append(ReadReport())
        list(iter_file(out, report=reports[-1]))
    hung, silent = docs
    assert hung["stopped"] == silent["stopped"] == "timeout" and hung["trials"] == 0
    assert hung["reason"].endswith("the robot command did not finish in duration + timeout")
    assert silent["reason"].endswith("no trial within duration + timeout")
    assert [rep.sessions[0]["baud"] for rep in reports] == ["115200", "115200"]
