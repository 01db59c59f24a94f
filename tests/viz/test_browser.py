"""End to end: a produced .rrd served by Rerun's web viewer on loopback, opened in headless
Chromium; the viewer must hold the recording (its own saved copy read back with rerun's reader)
and draw it (the screenshot is neither blank nor an error page).

Needs Debian's ``chromium`` (``apt-get install -y chromium``) and Python ``playwright`` (dev
extra); never ``playwright install``. Skipped when they are missing, except in CI (``CI=true``),
where a missing browser fails the test.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from tacticli.beliefs import PairBeliefs
from tacticli.explore import rank
from tacticli.viz import Sink
from tacticli.viz.beliefs import log_encoding, log_ranking
from tacticli.viz.blueprints import entity
from tacticli.viz.raw import log_trials
from tacticli.viz.readback import read_rrd

from .browser import chromium_available, open_in_browser
from .conftest import cyskin_trials
from .test_beliefs import make_table

pytestmark = pytest.mark.browser

# Network failures are expected: every request that would leave the machine is blocked.
_EXPECTED_ERRORS = ("Failed to load resource", "Failed to fetch", "ERR_FAILED", "examples")


def _require_browser() -> None:
    missing = []
    if not chromium_available():
        missing.append("chromium (apt-get install -y chromium)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing.append("playwright (pip install -e '.[dev]')")
    if missing:
        msg = "browser check needs " + " and ".join(missing)
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(msg)
        pytest.skip(msg)


def test_web_viewer_loads_and_draws_the_recording(tmp_path: Path) -> None:
    _require_browser()
    trials = cyskin_trials(n_per=2)
    table = make_table()
    beliefs = PairBeliefs().fit(table.X, table.y_for("stiffness"), table.pair)
    rrd = tmp_path / "results.rrd"
    with Sink(rrd, command="info") as sink:
        log_trials(sink, trials)
        log_encoding(sink, table, "stiffness", classes=beliefs.classes_)
        log_ranking(sink, rank(beliefs), classes=beliefs.classes_, beliefs=beliefs)
    expected = set(read_rrd(rrd).entities)
    assert {
        "/raw/cyskin/0/taxels",
        "/explore/benefit",
        entity("beliefs", "a0@0mm", "ellipses"),
    } <= expected

    shot = Path(os.environ.get("TACTICLI_SCREENSHOT_DIR", tmp_path)) / "browser-check.png"
    res = open_in_browser(rrd, shot, expect_paths=expected)

    assert res.panic is None, res.panic
    assert res.saved_rrd is not None, "the viewer never held the recording:\n" + "\n".join(
        res.console[-20:]
    )
    # what the viewer holds is what we logged
    got = read_rrd(res.saved_rrd)
    assert expected <= set(got.entities)
    want = np.concatenate([t.streams["cyskin/0"]["taxels"] for t in trials])
    np.testing.assert_array_equal(
        got["/raw/cyskin/0/taxels"].array("Scalars:scalars", "trial", "sample_time"), want
    )
    # it drew something: many colours, no uniform page (a blank or error page is one or two colours)
    px = res.pixels.reshape(-1, 3)
    colours = np.unique(px[::7], axis=0)
    assert len(colours) > 200, f"only {len(colours)} colours in {shot}"
    assert px.std() > 20
    top = np.bincount(np.ravel_multi_index(px.T.astype(np.int64), (256, 256, 256))).max() / len(px)
    assert top < 0.8, f"{top:.0%} of the page is one colour"
    errors = [
        m
        for m in res.console
        if m.startswith(("error", "pageerror")) and not any(e in m for e in _EXPECTED_ERRORS)
    ]
    assert not errors, errors
    # nothing left the machine
    assert all(not u.startswith(("http://127.0.0.1", "http://localhost")) for u in res.blocked)
    if shutil.which("true"):  # keep the screenshot next to the test's tmp files for inspection
        assert shot.is_file() and shot.stat().st_size > 10_000
