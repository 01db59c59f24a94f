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
from tacticli.viz.charts import BAR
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
        "/explore/benefit/bars",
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
    assert top < 0.95, f"{top:.0%} of the page is one colour"
    # it opens on the ranking (the command's result, before beliefs and raw signals): the
    # benefit bars are drawn in the upper half of the page
    assert _near(res.pixels[40:400], BAR).sum() > 2000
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


def _near(px: np.ndarray, rgb, tol: int = 40) -> np.ndarray:
    """Mask of pixels within ``tol`` (per channel) of colour ``rgb``."""
    return (np.abs(px.astype(int) - np.asarray(rgb)[None, None, :]) <= tol).all(axis=-1)


def _raw(rrd: Path) -> dict:
    from tacticli.viz.raw import taxel_color

    with Sink(rrd, command="info") as sink:
        log_trials(sink, cyskin_trials(n_per=1, frames=100))
    return {"timeline": "sample_time", "colours": [taxel_color(j) for j in range(7)]}


def _beliefs(rrd: Path) -> dict:
    from tacticli.viz.beliefs import class_color, log_fit

    table = make_table()
    beliefs = PairBeliefs().fit(table.X, table.y_for("stiffness"), table.pair)
    with Sink(rrd, command="fit") as sink:
        log_fit(sink, table, "stiffness", beliefs)
    return {"timeline": None, "colours": [class_color(k).tolist() for k in range(3)]}


def _replay(rrd: Path) -> dict:
    from tacticli.replay import replay_coopt
    from tacticli.viz.beliefs import PALETTE
    from tacticli.viz.replay import log_coopt

    from .test_replay import coopt_table

    res = replay_coopt(coopt_table(), "texture", policies=("bayes", "systematic"), n_seeds=3)
    with Sink(rrd, command="run") as sink:  # a recipe's file: raw signals beside the replay
        log_trials(sink, cyskin_trials(n_per=1))
        log_coopt(sink, res, show_beliefs=False)
    return {"timeline": "iteration", "colours": PALETTE[:2].tolist()}


def _identify(rrd: Path) -> dict:
    from tacticli.replay import replay_identify
    from tacticli.viz.beliefs import PALETTE
    from tacticli.viz.replay import log_identify

    from ..test_replay import xu_like

    res = replay_identify(
        xu_like(), ("bayes", "random"), n_seeds=2, train_session="1", test_session="3"
    )
    with Sink(rrd, command="identify") as sink:
        log_identify(sink, res)
    return {"timeline": "movement", "colours": PALETTE[:2].tolist()}


@pytest.mark.parametrize(
    "build", [_raw, _beliefs, _replay, _identify], ids=lambda f: f.__name__[1:]
)
def test_each_view_opens_on_its_timeline_and_draws_its_data(tmp_path: Path, build) -> None:
    """The file opens on the timeline its first tab's data live on, and the top half of the
    page (that tab's main plot) shows the data's own colours: a replay is not an empty plot on
    ``trial``, raw signals are not collapsed onto one point per trial."""
    from tacticli.viz.readback import active_timeline

    _require_browser()
    rrd = tmp_path / "view.rrd"
    want = build(rrd)
    assert active_timeline(rrd) == want["timeline"]
    (Path(os.environ.get("TACTICLI_SCREENSHOT_DIR", tmp_path))).mkdir(parents=True, exist_ok=True)
    shot = Path(os.environ.get("TACTICLI_SCREENSHOT_DIR", tmp_path)) / f"{build.__name__[1:]}.png"
    res = open_in_browser(rrd, shot, expect_paths=set(read_rrd(rrd).entities))
    assert res.panic is None and res.saved_rrd is not None, "\n".join(res.console[-20:])
    top = res.pixels[40 : res.pixels.shape[0] // 2]  # below the viewer's menu bar
    drawn = [int(_near(top, c).sum()) for c in want["colours"]]
    assert all(n > 150 for n in drawn), f"data colours in the top half: {drawn} pixels ({shot})"
