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


@pytest.mark.parametrize("when", ["encode"])
def test_sigint_during_a_step_keeps_what_is_done_and_a_rerun_resumes_from_the_cache(
    tmp_path: Path, when: str
):
    from tacticli.features import read_table
    from tacticli.store import validate

    p = write(tmp_path, SMALL.format(out=tmp_path / "unused"))
    clean = _run(p, tmp_path / "clean")
    out = tmp_path / "interrupted"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tacticli", "run", str(p), "-o", str(out)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:  # wait for the step to start, then Ctrl-C at once
        seen.append(line)
        if line.split()[:2] == [when, "running"]:
            break
    proc.send_signal(signal.SIGINT)
    err = "".join(seen) + proc.stderr.read()
    assert proc.wait(timeout=60) == 130, err
    assert "Traceback" not in err and err.rstrip().endswith("interrupted"), err
    # what the finished step recorded is all there; the cut step left nothing half-written
    (rep,) = validate(out / "sim.mcap")
    assert rep.intact and rep.trials_ok > 0
    table = out / "sim.features.csv"
    assert not table.exists() or len(read_table(table).trial_id) > 0
    assert not [q.name for q in out.rglob("*") if q.name.endswith((".tmp", ".partial"))]
    again = _run(p, out)
    cached = {s["id"]: s["cached"] for s in again["steps"]}
    assert cached["acquire"] and not cached[when]  # resumed: the finished step is not redone
    assert _summaries(again) == _summaries(clean)
    for name in ("sim.mcap", "sim.features.csv"):
        assert (out / name).read_bytes() == (tmp_path / "clean" / name).read_bytes()
