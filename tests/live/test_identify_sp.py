"""Live identification with a BioTac SP rig (issue 15 x issue 13): type-0x04 frames carrying 24
electrodes, PDC and 2 PAC samples (no TAC/TDC) come in, the trial is encoded with the beliefs'
encoder and claimed; the session file keeps only the channels the rig sent."""

from __future__ import annotations

import numpy as np
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.live.identify import LiveOptions, explore_identify
from tacticli.rig import emulate as em
from tacticli.rig import serial as acq
from tacticli.store import read_trials, write_session
from tests.rig.test_biotac_sp_serial import OBJECTS, sp_trials

from .helpers import BridgeThread


def test_explore_identify_with_a_biotac_sp_rig_claims_each_object(tmp_path):
    trials = sp_trials(per_object=6)
    memory, world = trials[:12], trials[12:]
    write_session(tmp_path / "memory.mcap", memory)
    r = CliRunner()
    res = r.invoke(cli, ["encode", "biotac", str(tmp_path / "memory.mcap"), "--features",
                         "rich", "-o", str(tmp_path / "m.features.parquet")])  # fmt: skip
    assert res.exit_code == 0, res.output
    res = r.invoke(cli, ["fit", str(tmp_path / "m.features.parquet"), "--task", "object",
                         "-o", str(tmp_path / "m.beliefs.npz")])  # fmt: skip
    assert res.exit_code == 0, res.output
    schedule = [t.object for t in world[:6]]
    pools = em.Pools(world, np.random.default_rng(0), schedule=schedule, reuse=False)
    with BridgeThread(pools) as b:
        port = acq.open_port(b.path)
        try:
            out = explore_identify(
                port, tmp_path / "live.mcap", tmp_path / "m.beliefs.npz", sensor="biotac-sp",
                session="day2", options=LiveOptions(threshold=0.98, budget=2),
            )  # fmt: skip
        finally:
            port.close()
    assert [p["truth"] for p in out.presentations] == schedule
    assert all(p["claim"] == p["truth"] for p in out.presentations)
    got = read_trials(tmp_path / "live.mcap")
    assert got and {t.sensor for t in got} == {"biotac-sp"}
    for t in got:
        s = t.streams["biotac/F0"]
        assert set(s.fields) == {"electrodes", "pdc", "pac"}
        assert s.fields["electrodes"].shape[1] == 24 and s.fields["pac"].shape[1] == 2
    assert set(OBJECTS) == set(schedule)
