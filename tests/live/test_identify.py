"""Live identification over a real pty pair against a commanded emulator: the same choices,
claims and draws as ``replay identify``, every decision recorded and re-checked offline."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jsonschema
import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.live.audit import audit_session
from tacticli.live.identify import DECISION_SCHEMA, DECISION_TOPIC, LiveOptions, explore_identify
from tacticli.replay import identify_run, prepare_identify, spawn_seeds
from tacticli.replay.common import movement_name
from tacticli.rig import emulate as em
from tacticli.rig import serial as acq
from tacticli.store import ReadReport, SessionWriter, iter_file, read_trials

from .helpers import BridgeThread, replay_memory, xu_session


@pytest.fixture(scope="module")
def xu(tmp_path_factory):
    return xu_session(tmp_path_factory.mktemp("xu"))


def live(pools, beliefs, out, **options):
    with BridgeThread(pools) as b:
        port = acq.open_port(b.path)
        try:
            return explore_identify(
                port, out, beliefs, sensor="biotac", session="day2", options=LiveOptions(**options)
            )
        finally:
            port.close()


@pytest.mark.parametrize("policy", ["bayes", "per_second", "fixed", "random", "infogain"])
def test_live_identification_makes_replay_identifys_choices_and_claims(xu, tmp_path, policy):
    recorded, table, _ = xu
    seed, per_object = 3, 2
    data = prepare_identify(table, sessions=["day1", "day2"])
    beliefs = replay_memory(data, table, tmp_path / "m.npz", seed=seed, train="day1", n_train=3)
    rep = identify_run(
        data, policy, spawn_seeds(seed, 1)[0], train_session="day1", test_session="day2",
        n_train=3, test_presentations=per_object, threshold=0.999, budget=3,
        n_info_samples=16,
    ).of("trained", "test")  # fmt: skip
    pools = em.replay_draws(recorded, seed=seed, per_object=per_object, session="day2")
    res = live(pools, beliefs, tmp_path / "live.mcap", policy=policy, seed=seed,
               threshold=0.999, budget=3, n_info_samples=16)  # fmt: skip
    # the world ran out of presentations: that is how the session ended
    assert res.stopped == "refused" and "presentation 6" in res.reason
    assert len(res.presentations) == len(rep) == 6
    for got, want in zip(res.presentations, rep, strict=True):
        assert got["truth"] == want.object
        assert [movement_name(m) for m in got["movements"]] == list(want.movements)
        assert got["claim"] == want.claim
        # same trials, same encoder; the memory's sums are only added in another order
        assert got["max_posterior"] == pytest.approx(want.max_posterior, abs=1e-12)
    s = res.summary()
    assert s["accuracy"] == np.mean([p.correct for p in rep])
    assert s["movements"] == np.mean([len(p.movements) for p in rep])
    # the streamed trials are the ones replay drew, in order
    ids = [t.trial_id for t in recorded]
    assert pools.reused == sum(p.reused for p in rep)
    live_trials = read_trials(tmp_path / "live.mcap")
    assert len(live_trials) == sum(len(p.movements) for p in rep)
    src = [recorded[ids.index(table.trial_id[r])] for p in rep for r in p.rows]
    for got_t, src_t in zip(live_trials, src, strict=True):
        assert got_t.movement.id == src_t.movement.id
        assert np.array_equal(got_t.streams["biotac/F0"]["pdc"], src_t.streams["biotac/F0"]["pdc"])


def test_every_decision_is_recorded_valid_and_reproduced_and_tampering_is_reported(xu, tmp_path):
    recorded, _, beliefs = xu
    out = tmp_path / "live.mcap"
    pools = em.replay_draws(recorded, seed=1, per_object=2, session="day2")
    res = live(pools, beliefs, out, seed=1, threshold=0.9999, budget=3)
    rep = ReadReport()
    trials = list(iter_file(out, report=rep))
    decisions = [d for topic, _, d in rep.records if topic == DECISION_TOPIC]
    done = [d for d in decisions if d["outcome"] == "done"]
    assert len(done) == len(trials) == res.trials > len(res.presentations) == 6
    # the 7th presentation: the world had no object left, and refused what bayes asked twice
    assert [d["outcome"] for d in decisions[len(done) :]] == ["refused"] * 2
    for d in decisions:
        jsonschema.validate(d, DECISION_SCHEMA)
        assert sum(d["posterior_after"].values()) == pytest.approx(1.0)
    assert [d["trial_id"] for d in done] == [t.trial_id for t in trials]
    # the schema travels in the file, so any MCAP reader can check the channel
    assert json.loads(rep.record_schemas[DECISION_TOPIC][1])["title"] == "tacticli.Decision"
    assert audit_session(out, beliefs) == (len(decisions), [])
    r = CliRunner().invoke(cli, ["replay", "session", str(out), "--beliefs", str(beliefs)])
    assert r.exit_code == 0, r.output
    # tamper with one decision: the audit names it, one line, and fails
    bad = tmp_path / "tampered.mcap"
    k = 2
    with SessionWriter(bad) as w:
        for t in trials:
            w.write_trial(t)
        for i, (topic, t_ns, d) in enumerate(rep.records):
            if i == k:
                d = {**d, "posterior_after": {c: 1.0 - p for c, p in d["posterior_after"].items()}}
            name, schema = rep.record_schemas[topic]
            w.write_record(topic, name, json.loads(schema), t_ns, d)
    checked, problems = audit_session(bad, beliefs)
    d = decisions[k]
    assert checked == len(decisions) and len(problems) == 1
    assert problems[0].startswith(f"presentation {d['presentation']} step {d['step']}: posterior")
    r = CliRunner().invoke(cli, ["replay", "session", str(bad), "--beliefs", str(beliefs)])
    assert r.exit_code == 1 and f"presentation {d['presentation']} step {d['step']}" in r.output


def test_a_refused_movement_is_recorded_and_counts_against_the_budget(xu, tmp_path):
    recorded, _, beliefs = xu
    # the world holds no press trials: the bridge refuses every press
    kept = [t for t in recorded if t.movement.id != "press" and t.session == "day2"]
    pools = em.Pools(kept, np.random.default_rng(0), object="foam")
    res = live(pools, beliefs, tmp_path / "r.mcap", policy="fixed", budget=2, presentations=1)
    rep = ReadReport()
    trials = list(iter_file(tmp_path / "r.mcap", report=rep))
    outcomes = [(d["pair"], d["outcome"], d["trial_id"]) for _, _, d in rep.records]
    assert outcomes == [("press@none", "refused", None), ("slide@none", "done", "day2-001")]
    assert "no recorded trial of foam under press@none" in rep.records[0][2]["reason"]
    assert [t.trial_id for t in trials] == ["day2-001"]
    assert res.presentations[0]["n_movements"] == 2 and res.trials == 1
    assert audit_session(tmp_path / "r.mcap", beliefs) == (2, [])


def test_explore_identify_cli_against_the_emulate_cli(xu, tmp_path):
    recorded, _, beliefs = xu
    src = tmp_path / "xu.mcap"
    from tacticli.store import write_session

    write_session(src, recorded)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    emu = subprocess.Popen(
        [sys.executable, "-m", "tacticli.cli.main", "emulate", "--from", str(src), "--commands",
         "--session", "day2", "--per-object", "1", "--seed", "0", "--speed", "max", "--json"],
        stdout=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        path = emu.stdout.readline().split()[-1]
        out = tmp_path / "cli.mcap"
        r = CliRunner().invoke(
            cli,
            ["explore", "identify", path, "--sensor", "biotac", "--beliefs", str(beliefs),
             "-o", str(out), "--session", "day2", "--json"],
        )  # fmt: skip
        assert r.exit_code == 0, r.output
        doc = json.loads(r.stdout)
        assert doc["presentations"] == 3 and doc["stopped"] == "refused"
        assert doc["accuracy"] is not None
        stats = json.loads(emu.communicate(timeout=20)[0])
    finally:
        emu.kill()
        emu.wait(10)
    # bayes asks twice for its best movement at the 4th presentation, then the session ends
    assert stats["trials_streamed"] == doc["trials"] and stats["refused"] == 2
    r = CliRunner().invoke(cli, ["replay", "session", str(out), "--beliefs", str(beliefs)])
    assert r.exit_code == 0, r.output
