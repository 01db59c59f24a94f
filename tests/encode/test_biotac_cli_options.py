"""``encode biotac --thermal-s --onset`` through the CLI (issue 19 part 4), on a trial whose TAC
is flat until contact (1 s in, where PDC steps up) and then rises one count per frame, so every
read-out moves by a known number of counts."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.features import read_table
from tacticli.records import Movement, Stream, Trial
from tacticli.store import write_session


@pytest.fixture(scope="module")
def ramp(tmp_path_factory):
    n = 600  # 6 s at 100 Hz
    t = np.arange(n, dtype=np.int64) * 10_000_000
    pdc = np.full(n, 2000, np.uint16)
    pdc[100:] += 500  # contact 1 s in
    bio = Stream(
        t_ns=t,
        device_t_ns=t,
        fields={
            "electrodes": np.full((n, 19), 2000, np.uint16),
            "pdc": pdc,
            "tac": (1000 + np.maximum(np.arange(n) - 100, 0)).astype(np.uint16),
            "tdc": np.full(n, 2500, np.uint16),
            "pac": np.full((n, 22), 2000, np.uint16),
        },
    )
    trial = Trial(
        trial_id="r0",
        sensor="biotac",
        object="copper",
        movement=Movement("hold", "hold", {}, 6.0),
        session="d1",
        labels={"material": "metal"},
        start_ns=0,
        streams={"biotac/F0": bio},
    )
    path = tmp_path_factory.mktemp("ramp") / "ramp.mcap"
    write_session(path, [trial])
    return path


def _thermal(src, out, *extra) -> float:
    args = ["encode", "biotac", str(src), "-o", str(out), "--features", "thermal", *extra]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    X = read_table(out).X
    assert X.shape == (1, 1)
    return float(X[0, 0])


def test_thermal_s_moves_the_read_out(ramp, tmp_path):
    at2 = _thermal(ramp, tmp_path / "a.csv", "--onset", "start", "--thermal-s", "2")
    at4 = _thermal(ramp, tmp_path / "b.csv", "--onset", "start", "--thermal-s", "4")
    assert at4 - at2 == pytest.approx(200.0, abs=1e-6)  # 2 s later = 200 frames = 200 counts


def test_onset_pdc_starts_the_clock_at_contact(ramp, tmp_path):
    start = _thermal(ramp, tmp_path / "a.csv", "--onset", "start", "--thermal-s", "2")
    pdc = _thermal(ramp, tmp_path / "b.csv", "--onset", "pdc", "--thermal-s", "2")
    # both references sit on the flat part; the read-out moves 1 s (100 frames) later
    assert pdc - start == pytest.approx(100.0, abs=5.0)  # the reference window edge: ~2.5
