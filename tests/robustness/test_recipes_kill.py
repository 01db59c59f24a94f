"""A `tacticli run` killed mid-way leaves a folder the next run completes correctly (issue 16):
whatever the kill cut short is rebuilt, nothing half-written is served from the cache."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.recipes.helpers import SMALL, write


def _run(p: Path, out: Path) -> dict:
    res = subprocess.run(
        [sys.executable, "-m", "tacticli", "run", str(p), "-o", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def _summaries(report: dict) -> list:
    return [s["summary"] for s in report["steps"]]


@pytest.mark.parametrize("when", ["acquire", "encode"])
def test_sigkill_during_a_step_then_rerun_gives_the_clean_result(tmp_path: Path, when: str):
    p = write(tmp_path, SMALL.format(out=tmp_path / "unused"))
    clean = _run(p, tmp_path / "clean")
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tacticli", "run", str(p), "-o", str(out)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert proc.stderr is not None
    for line in proc.stderr:  # wait for the step to start, then kill at once
        if line.split()[:2] == [when, "running"]:
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    again = _run(p, out)
    steps = [s["id"] for s in again["steps"]]
    cut = steps.index(when)
    assert not any(s["cached"] for s in again["steps"][cut:])  # nothing after the kill served
    assert _summaries(again) == _summaries(clean)
    for name in ("sim.mcap", "sim.features.csv"):
        assert (out / name).read_bytes() == (tmp_path / "clean" / name).read_bytes()
