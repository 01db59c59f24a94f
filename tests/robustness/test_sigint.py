"""Ctrl-C at any moment of a tacticli invocation (issue 16): one line, exit 130, no traceback.

Deterministic: the child sends itself SIGINT when an audit hook sees a given module imported
(click and the command table before the CLI is ready, the libraries a command imports inside
its body, and at interpreter shutdown after the command returned).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tacticli.store import write_session
from tests.rig.test_serial import biotac_trials

# the child: an audit hook that interrupts itself at the named import (or at exit), then the
# same entry point the console script and `python -m tacticli` run
CHILD = """
import atexit, os, signal, sys, time
target = sys.argv.pop(1)
def hook(event, args):
    if event == "import" and args[0] == target:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
sys.addaudithook(hook)
if target == "atexit":
    atexit.register(lambda: (os.kill(os.getpid(), signal.SIGINT), time.sleep(0.05)))
sys.argv[0] = "tacticli"
import runpy
runpy.run_module("tacticli", run_name="__main__", alter_sys=True)
"""


@pytest.mark.parametrize(
    "target",
    [
        "click",  # before the CLI exists
        "tacticli.cli.main",
        "tacticli.cli._common",
        "mcap",  # inside the command
        "tacticli.tables",
        "atexit",  # after the command returned, while the interpreter shuts down
    ],
)
def test_sigint_anywhere_is_one_line_and_exit_130(target: str, tmp_path: Path) -> None:
    src = tmp_path / "x.mcap"
    write_session(src, biotac_trials(n=1, frames=20))
    res = subprocess.run(
        [sys.executable, "-c", CHILD, target, "info", str(src)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 130, res.stderr
    assert "Traceback" not in res.stderr and lines[-1:] == ["interrupted"], res.stderr
    # before the command ran, nothing of it is printed; at shutdown its own output came first
    assert len(lines) == 1 or target == "atexit", res.stderr


def test_the_console_script_and_python_m_use_the_entry_point() -> None:
    import tomllib

    root = Path(__file__).resolve().parents[2]
    scripts = tomllib.loads((root / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"tacticli": "tacticli._entry:main"}
    assert "from tacticli._entry import main" in (root / "tacticli" / "__main__.py").read_text()
