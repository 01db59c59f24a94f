"""Regenerate the README screenshots, one per main view, from the real Scimeca 2020 data (and,
for identification, the simulated Xu 2013 rig: three days of drift).

    python -m tests.viz.screenshots docs/img [raw beliefs ranking replay identify]

Each view is logged to its own .rrd (so it opens on that view), served with Rerun's web viewer on
127.0.0.1 and captured in headless Chromium by :func:`tests.viz.browser.open_in_browser`.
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


def main(out: Path, only: set[str] | None = None) -> None:
    out.mkdir(parents=True, exist_ok=True)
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
