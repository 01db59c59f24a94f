"""Shared CLI output helpers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tacticli.beliefs import read_beliefs
from tacticli.cli import _common
from tacticli.cli._common import to_json

from .conftest import invoke


def test_json_is_indented_unless_large(monkeypatch):
    doc = {"pair": "a0@0mm", "confusion": np.eye(3), "b_hat": np.float64(0.5)}
    small = to_json(doc)
    assert "\n  " in small and json.loads(small)["confusion"] == np.eye(3).tolist()
    monkeypatch.setattr(_common, "PRETTY_JSON_LIMIT", 20)
    large = to_json(doc)
    assert "\n" not in large and json.loads(large) == json.loads(small)


def test_density_gaussian_beside_covariance_auto_is_a_one_line_error(cyskin_table, tmp_path):
    """auto chooses each pair's density (Student-t included): an explicit --density gaussian
    would be silently overruled, so every command with both options refuses it in one line."""
    out = tmp_path / "b.json"
    runs = {
        "fit": ["fit", cyskin_table, "--task", "texture", "-o", out],
        "evaluate": ["evaluate", cyskin_table, "--task", "texture"],
        "replay coopt": ["replay", "coopt", cyskin_table, "--task", "texture", "--runs", "1"],
        "replay identify": ["replay", "identify", cyskin_table, "--folds", "2", "--runs", "1"],
    }
    for name, args in runs.items():
        res = invoke(*args, "--density", "gaussian", ok=False)
        assert res.exit_code == 2, (name, res.output)
        [line] = res.output.strip().splitlines()
        assert line.startswith("error: --density: covariance auto chooses"), (name, line)
        assert "Traceback" not in res.output
    assert not out.exists()
    # with a fixed covariance it is honoured; auto with student keeps to Student-t candidates;
    # auto without --density (the default) may choose Student-t for some pair
    choices = {}
    for label, extra in (
        ("full", ["--covariance", "full", "--density", "gaussian"]),
        ("student", ["--density", "student"]),
        ("default", []),
    ):
        invoke(*runs["fit"], *extra)
        beliefs, _ = read_beliefs(out)
        choices[label] = set(beliefs.choice_.values())
    assert choices["full"] == {"full"}
    assert choices["student"] <= {"student", "student-diag"}
    assert choices["default"] - {"student", "student-diag"}  # auto's Gaussian candidates too


@pytest.mark.filterwarnings("error::DeprecationWarning")
def test_progress_goes_to_stderr_without_a_click_deprecation(cyskin_dir, tmp_path):
    # the bar is on sys.stderr (click.get_text_stream is deprecated in click 8.5): the table and
    # JSON on stdout stay clean
    res = invoke("encode", "pca", cyskin_dir, "-o", tmp_path / "t.parquet", "--json")
    assert "reading" in res.stderr and "reading" not in res.stdout
    assert json.loads(res.stdout)["trials"] == 96  # 2 sessions x 4 objects x 4 pairs x 3


def test_the_command_list_shows_without_a_deprecation_warning():
    # a fresh interpreter, so that the imports are seen too: click 8.5 deprecates
    # click.utils.make_default_short_help, which the lazy command list used
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-W", "error::DeprecationWarning", "-m", "tacticli",
                          "--help"], capture_output=True, text=True)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Commands:" in res.stdout and "replay" in res.stdout
