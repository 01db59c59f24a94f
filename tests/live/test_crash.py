"""SIGKILL in the middle of a live presentation: ``recover`` restores every finished trial and
every decision made, and a restarted session continues on the rig."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.store import ReadReport, iter_file, write_session

from .helpers import xu_session


def _wait_for(pred, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.05)


def test_sigkill_mid_presentation_loses_no_finished_trial_and_a_restart_continues(tmp_path):
    recorded, _, beliefs = xu_session(tmp_path)
    src = tmp_path / "day2.mcap"
    write_session(src, [t for t in recorded if t.session == "day2"])
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # a slow rig (real rate / 4): the kill lands inside a trial
    emu = subprocess.Popen(
        [sys.executable, "-m", "tacticli.cli.main", "emulate", "--from", str(src), "--commands",
         "--object", "foam", "--speed", "4", "--serve"],
        stdout=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    out = tmp_path / "live.mcap"
    try:
        path = emu.stdout.readline().split()[-1]
        live = subprocess.Popen(
            [sys.executable, "-m", "tacticli.cli.main", "explore", "identify", path,
             "--sensor", "biotac", "--beliefs", str(beliefs), "-o", str(out), "--session", "d2",
             "--policy", "fixed", "--threshold", "0.999999", "--budget", "3"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
        )  # fmt: skip

        def recording():  # the session is written beside its name until it is finished
            found = sorted(out.parent.glob(out.name + ".*.partial"))
            return found[0] if found else None

        def seen() -> tuple[int, int]:
            rec = recording()
            if rec is None or rec.stat().st_size < 100:
                return 0, 0
            rep = ReadReport()
            n = len(list(iter_file(rec, report=rep, partial=True)))
            return n, len(rep.records)

        # kill once the flushed file shows two trials and a third under way
        _wait_for(lambda: seen()[0] >= 3)
        before = seen()
        live.send_signal(signal.SIGKILL)
        live.wait(10)
        fixed = tmp_path / "fixed.mcap"
        assert not out.exists()
        r = CliRunner().invoke(cli, ["recover", str(recording()), "-o", str(fixed)])
        assert r.exit_code == 0, r.output
        rep = ReadReport()
        trials = list(iter_file(fixed, report=rep, partial=True))
        assert len(trials) >= before[0] >= 3
        done = [t for t in trials if t.complete]
        assert len(done) >= 2 and not trials[-1].complete  # cut mid-trial, kept and flagged
        decisions = [d for _, _, d in rep.records]
        assert len(decisions) >= before[1] >= 2
        assert {d["trial_id"] for d in decisions} <= {t.trial_id for t in trials}
        # the rig is still there: a restarted session continues into its own file
        again = tmp_path / "again.mcap"
        r = CliRunner().invoke(
            cli,
            ["explore", "identify", path, "--sensor", "biotac", "--beliefs", str(beliefs),
             "-o", str(again), "--session", "d2b", "--presentations", "1", "--json"],
        )  # fmt: skip
        assert r.exit_code == 0, r.output
        assert '"trials": ' in r.stdout and list(iter_file(again))
    finally:
        emu.kill()
        emu.wait(10)
