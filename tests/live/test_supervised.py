"""Supervised live sessions: the operator's answers, learned after each presentation, saved
atomically with an append-only journal that a crash cannot outrun; the audit re-learns them."""

from __future__ import annotations

import io
import json
import shutil

import numpy as np
import pytest

from tacticli.beliefs import read_beliefs
from tacticli.live.audit import audit_session
from tacticli.live.identify import LiveOptions, Supervisor, explore_identify
from tacticli.live.memory import open_memory
from tacticli.rig import emulate as em
from tacticli.rig import serial as acq
from tacticli.store import ReadReport, iter_file

from .helpers import BridgeThread, xu_session


@pytest.fixture(scope="module")
def xu(tmp_path_factory):
    return xu_session(tmp_path_factory.mktemp("xu"))


def test_every_labelled_trial_is_learned_journalled_and_survives_a_crash(xu, tmp_path):
    recorded, table, original = xu
    beliefs = tmp_path / "memory.npz"
    shutil.copy(original, beliefs)
    pools = em.replay_draws(recorded, seed=2, per_object=2, session="day2")
    # the operator names the truth each time (Enter would accept the claim)
    answers = io.StringIO("".join(f"{o}\n" for o in pools.schedule))
    prompts: list[str] = []
    out = tmp_path / "sup.mcap"
    with BridgeThread(pools) as b:
        port = acq.open_port(b.path)
        try:
            res = explore_identify(port, out, beliefs, sensor="biotac", session="day2",
                                   options=LiveOptions(seed=2, budget=3, half_life=2.0),
                                   supervisor=Supervisor(answers, prompts.append))  # fmt: skip
        finally:
            port.close()
    assert "claim:" in prompts[0] and len(res.presentations) == 6
    assert [r["truth"] for r in res.presentations] == list(pools.schedule)
    rep = ReadReport()
    trials = list(iter_file(out, report=rep))
    learned = [d for _, _, d in rep.records if d.get("learned")]
    assert len(learned) == 6 and all(d["answer"] == d["claim"] or d["answer"] for d in learned)
    before, _ = read_beliefs(tmp_path / "memory.npz.before-day2.npz")
    after, meta = read_beliefs(beliefs)
    # every recorded trial joined memory under the operator's answer, per pair and class
    want = before.counts_.copy()
    by = {r["presentation"]: r["truth"] for r in res.presentations}
    cls = list(after.classes_)
    pairs = list(after.pairs_)
    for _, _, d in rep.records:
        if d["outcome"] == "done":
            want[pairs.index(d["pair"]), cls.index(by[d["presentation"]])] += 1
    assert np.array_equal(after.counts_, want) and len(trials) == int((want - before.counts_).sum())
    journal = (tmp_path / "memory.npz.journal").read_text().splitlines()
    assert json.loads(journal[0]) == {"decay": 0.5**0.5} and len(journal) == 7
    assert meta["journal_applied"] == 7
    # a crash after the journal line but before the beliefs file: nothing is lost
    crashed = tmp_path / "crashed.npz"
    shutil.copy(tmp_path / "memory.npz.before-day2.npz", crashed)
    (tmp_path / "crashed.npz.journal").write_text("\n".join(journal) + '\n{"sess')  # cut line
    mem, restored = open_memory(crashed)
    assert restored == 7 and np.array_equal(mem.beliefs.counts_, after.counts_)
    x = table.X[:5]
    p = table.pair[0]
    assert np.allclose(mem.beliefs.log_posterior(x, p), after.log_posterior(x, p), atol=1e-12)
    assert read_beliefs(crashed)[1]["journal_applied"] == 7  # saved: a second open adds nothing
    assert open_memory(crashed)[1] == 0
    # the audit starts from the memory before the session and re-learns at the same decisions
    assert audit_session(out, tmp_path / "memory.npz.before-day2.npz") == (len(rep.records), [])
    _, problems = audit_session(out, beliefs)  # the memory after: its choices differ
    assert problems
