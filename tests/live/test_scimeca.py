"""Live identification against the emulator replaying Scimeca 2020's own experiment_1 touches:
the choices, claims and draws of ``replay identify`` (texture task, 27 pairs)."""

from __future__ import annotations

import numpy as np
import pytest

from tacticli.live.audit import audit_session
from tacticli.live.identify import LiveOptions, explore_identify
from tacticli.replay import identify_run, prepare_identify, spawn_seeds
from tacticli.rig import emulate as em
from tacticli.rig import serial as acq

from .helpers import SESSION, BridgeThread, replay_memory


@pytest.mark.parametrize("policy", ["bayes", "random"])
def test_live_texture_identification_on_scimeca_touches_matches_replay(exp1, tmp_path, policy):
    trials, table, _ = exp1
    seed = 7
    data = prepare_identify(table, sessions=[SESSION], task="texture")
    beliefs = replay_memory(data, table, tmp_path / "m.npz", seed=seed, train=SESSION,
                            n_train=10, task="texture")  # fmt: skip
    rep = identify_run(
        data, policy, spawn_seeds(seed, 1)[0], train_session=SESSION, test_session=SESSION,
        n_train=10, test_presentations=1, budget=5,
    ).of("trained", "test")  # fmt: skip
    pools = em.replay_draws(trials, seed=seed, per_object=1)
    out = tmp_path / "live.mcap"
    # counts go down to -122, the wire carries u16: shift them (PCA of differences is blind to it)
    with BridgeThread(pools, taxel_offset=1000) as b:
        port = acq.open_port(b.path)
        try:
            res = explore_identify(
                port, out, beliefs, sensor="cyskin", session="live",
                options=LiveOptions(policy=policy, seed=seed, budget=5),
            )  # fmt: skip
        finally:
            port.close()
    assert res.stopped == "refused" and len(res.presentations) == len(rep) == 8
    for got, want in zip(res.presentations, rep, strict=True):
        assert got["truth"] == want.truth
        assert [m for m in got["movements"]] == list(want.movements)
        assert got["claim"] == want.claim
        # raw counts on the wire and PCA of frame differences: the very same numbers
        assert got["max_posterior"] == pytest.approx(want.max_posterior, rel=0, abs=1e-12)
    s = res.summary()
    assert s["accuracy"] == np.mean([p.correct for p in rep])
    assert s["movements"] == np.mean([len(p.movements) for p in rep])
    assert audit_session(out, beliefs)[1] == []


def test_a_trial_the_wire_cannot_carry_is_refused_with_the_reason(exp1, tmp_path):
    trials, _, beliefs = exp1
    neg = [t for t in trials if t.streams["cyskin/0"]["taxels"].min() < 0]
    pools = em.Pools(neg, np.random.default_rng(0), object=neg[0].object)
    with BridgeThread(pools) as b:
        port = acq.open_port(b.path)
        try:
            res = explore_identify(port, tmp_path / "n.mcap", beliefs, sensor="cyskin",
                                   session="live", options=LiveOptions(budget=2))  # fmt: skip
        finally:
            port.close()
    assert res.stopped == "refused" and "values must lie in 0..65535" in res.reason
    assert res.trials == 0 and b.bridge.stats.refused >= 1
