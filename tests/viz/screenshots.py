"""Regenerate the README screenshots, one per main view, from the real Scimeca 2020 data (and,
for identification, the simulated Xu 2013 rig: three days of drift).

    python -m tests.viz.screenshots docs/img [raw beliefs ranking replay identify live]

Each view is logged to its own .rrd (so it opens on that view), served with Rerun's web viewer on
127.0.0.1 and captured in headless Chromium by :func:`tests.viz.browser.open_in_browser`. The
live view (``live``) is a real session: ``explore identify --rrd`` over a pty against the
emulated rig answering at the recording's own speed (:func:`live_session`).
"""

from __future__ import annotations

import itertools
import sys
import tempfile
from pathlib import Path

from tacticli.beliefs import PairBeliefs
from tacticli.encode.pca import PairPCA
from tacticli.explore import rank
from tacticli.importers.scimeca import read_scimeca
from tacticli.paths import datasets_dir
from tacticli.replay import replay_coopt
from tacticli.viz import Sink
from tacticli.viz.beliefs import log_encoding, log_ranking
from tacticli.viz.raw import log_trials
from tacticli.viz.replay import log_coopt, log_identify

from .browser import open_in_browser

TASK = "texture"


def identify_result():
    from tacticli.encode.biotac import BioTacFeatures
    from tacticli.replay import replay_identify
    from tacticli.sim import simulate_biotac

    trials = list(simulate_biotac(trials=5, sessions=3, seed=0))
    table = BioTacFeatures().fit_transform(trials)
    return replay_identify(
        table,
        ("bayes", "random", "fixed"),
        n_seeds=3,
        train_session="day1",
        correct_session="day2",
        test_session="day3",
        density="student",
        budget=10,
    )


def live_session(viz: list[str], tmp: Path, presentations: int = 4) -> None:
    """A live identification on the simulated Xu rig (10 objects), drawn as it went: memory from
    day 1 (Student-t beliefs), the emulated rig answers from drifted day 2 in replay identify's
    draw order, in real time; ``tacticli explore identify`` with ``viz`` (``--rrd PATH`` or
    ``--connect URL``) draws it."""
    import threading

    from click.testing import CliRunner

    from tacticli.beliefs import PairBeliefs, write_beliefs
    from tacticli.cli.main import cli
    from tacticli.encode.biotac import BioTacFeatures
    from tacticli.rig import emulate as em
    from tacticli.sim import simulate_biotac

    trials = [em.as_sent(t) for t in simulate_biotac(trials=5, sessions=2, seed=0)]
    table = BioTacFeatures().fit_transform(trials)
    day1 = table.session == "day1"
    b = PairBeliefs(density="student").fit(table.X[day1], table.object[day1], table.pair[day1])
    beliefs = tmp / "memory.beliefs.npz"
    write_beliefs(beliefs, b, task="object", durations_s=table.durations(), encoder=table.encoder)
    pools = em.replay_draws([t for t in trials if t.session == "day2"], seed=0, per_object=1)
    pty = em.PtyPort()
    bridge = em.Bridge(pty, pools, speed=1.0)
    thread = threading.Thread(target=bridge.run, daemon=True)
    thread.start()
    try:
        r = CliRunner().invoke(
            cli,
            ["explore", "identify", pty.path, "--sensor", "biotac", "--beliefs", str(beliefs),
             "-o", str(tmp / "day2-live.mcap"), "--session", "day2", "--budget", "8",
             "--presentations", str(presentations), *viz],
        )  # fmt: skip
        if r.exit_code != 0:
            raise SystemExit(f"explore identify failed: {r.output}")
        print(r.stderr if hasattr(r, "stderr") else r.output)
    finally:
        thread.join(20)
        pty.close()


def shoot_live(out: Path) -> None:
    """The web viewer open while the session streams to it (``--connect``), as on a rig."""
    with tempfile.TemporaryDirectory() as tmp:
        res = open_in_browser(
            None,
            out / "live.png",
            settle_s=8.0,
            viewport=(1600, 1000),
            # the viewer (software-rendered) lags: wait until it holds the last presentation
            expect_paths={"/identify/3/posterior", "/live/claim", "/raw/biotac/F0/pdc"},
            during=lambda url: live_session(["--connect", url], Path(tmp)),
        )
        (out / "live.saved.rrd").unlink(missing_ok=True)
        print(f"{out / 'live'}.png: {res.seconds:.0f} s, viewer held the recording:"
              f" {res.saved_rrd is not None}")  # fmt: skip


def main(out: Path, only: set[str] | None = None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    if only is None or "live" in only:
        shoot_live(out)
        if only == {"live"}:
            return
    trials = list(read_scimeca(datasets_dir() / "scimeca2020" / "experiment_1"))
    table = PairPCA().fit_transform(trials)
    beliefs = PairBeliefs().fit(table.X, table.y_for(TASK), table.pair)
    ranking = rank(beliefs)
    with tempfile.TemporaryDirectory() as tmp:
        files = {}

        def sink(name: str, command: str) -> Sink:
            files[name] = Path(tmp) / f"{name}.rrd"
            return Sink(files[name], command=command)

        with sink("raw", "info") as s:
            log_trials(s, itertools.islice(trials, 54))
        with sink("beliefs", "fit") as s:
            log_encoding(s, table, TASK, classes=beliefs.classes_)
            log_ranking(s, ranking, classes=beliefs.classes_, beliefs=beliefs)
            s.views = {"beliefs": s.views["beliefs"]}
        with sink("ranking", "rank") as s:
            log_ranking(s, ranking, classes=beliefs.classes_)
        result = replay_coopt(
            table, TASK, policies=("bayes", "systematic", "random"), n_seeds=5, iterations=80
        )
        with sink("replay", "coopt") as s:
            log_coopt(s, result, show_beliefs=False)
        if not only or "identify" in only:
            with sink("identify", "identify") as s:
                log_identify(s, identify_result())
        for name, rrd in files.items():
            if only and name not in only:
                continue
            res = open_in_browser(rrd, out / f"{name}.png", settle_s=8.0)
            (out / f"{name}.saved.rrd").unlink(missing_ok=True)
            print(
                f"{out / name}.png: {res.seconds:.0f} s,"
                f" viewer held the recording: {res.saved_rrd is not None}"
            )


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/img"), set(sys.argv[2:]) or None)
