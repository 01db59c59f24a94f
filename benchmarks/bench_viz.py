"""Logging to Rerun must not dominate a run: each pipeline timed with and without ``--rrd``.

Pipelines (Scimeca 2020 experiment_1: 2160 CySkin touches, 27 pairs, texture task):

- ``replay``: a co-optimisation replay (bayes + systematic policies, seeds x iterations), and
  ``log_coopt`` of its result (curves, chosen pairs, one run's beliefs rebuilt per iteration);
- ``session``: decode the 2160-trial session from MCAP, PCA per pair, fit beliefs, rank; with
  ``--rrd`` also log every raw frame (time series + hex heatmaps), encodings, ellipses, ranking.

Both are timed in one process after one warm-up of each, alternating with/without, median of
``--repeat`` runs; rerun's one-off import (about a second, paid only when an option is given) is
reported separately. Target (issue 6): a replay with / without ``--rrd`` < 1.3. The session row
is for information: it logs every raw frame (8640 frames, 8640 heatmap images) on top of a
pipeline that only decodes and fits, the worst case for logging.

    python benchmarks/bench_viz.py [--seeds 4] [--iterations 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _harness import print_table, verdict

from tacticli.beliefs import PairBeliefs
from tacticli.encode.pca import PairPCA
from tacticli.explore import rank
from tacticli.importers.scimeca import read_scimeca
from tacticli.paths import datasets_dir
from tacticli.replay import replay_coopt
from tacticli.store import read_trials, write_session

TASK = "texture"
TARGET = 1.3


def rerun_import_s() -> float:
    code = (
        "import time; t = time.perf_counter(); import tacticli.viz; print(time.perf_counter() - t)"
    )
    return float(
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        ).stdout
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--iterations", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    t0 = time.perf_counter()
    trials = list(read_scimeca(datasets_dir() / "scimeca2020" / "experiment_1"))
    print(
        f"read {len(trials)} Scimeca touches in {time.perf_counter() - t0:.1f} s (setup, not timed)"
    )
    imp = rerun_import_s()
    from tacticli.viz import Sink
    from tacticli.viz.beliefs import log_encoding, log_ranking
    from tacticli.viz.raw import log_trials
    from tacticli.viz.replay import log_coopt

    with tempfile.TemporaryDirectory() as tmp:
        session = Path(tmp) / "exp1.mcap"
        write_session(session, trials)
        rrd = Path(tmp) / "out.rrd"

        logging_s: dict[str, list[float]] = {"replay": [], "session": []}

        def replay(log: bool) -> None:
            table = PairPCA().fit_transform(trials)
            res = replay_coopt(
                table,
                TASK,
                policies=("bayes", "systematic"),
                n_seeds=args.seeds,
                iterations=args.iterations,
            )
            if log:
                t = time.perf_counter()
                with Sink(rrd, command="coopt") as s:
                    log_coopt(s, res)
                logging_s["replay"].append(time.perf_counter() - t)

        def pipeline(log: bool) -> None:
            ts = read_trials(session)
            table = PairPCA().fit_transform(ts)
            b = PairBeliefs().fit(table.X, table.y_for(TASK), table.pair)
            ranking = rank(b)
            if log:
                t = time.perf_counter()
                with Sink(rrd, command="rank") as s:
                    log_trials(s, ts)
                    log_encoding(s, table, TASK, classes=b.classes_)
                    log_ranking(s, ranking, classes=b.classes_, beliefs=b)
                logging_s["session"].append(time.perf_counter() - t)

        rows = []
        for name, fn in (("replay", replay), ("session", pipeline)):
            times: dict[bool, list[float]] = {False: [], True: []}
            fn(False)  # warm-up: first-use imports and caches count for neither side
            fn(True)
            for _ in range(args.repeat):
                for log in (False, True):
                    t = time.perf_counter()
                    fn(log)
                    times[log].append(time.perf_counter() - t)
            base, with_rrd = statistics.median(times[False]), statistics.median(times[True])
            ratio = with_rrd / base
            rows.append(
                {
                    "pipeline": name,
                    "without_s": round(base, 3),
                    "with_rrd_s": round(with_rrd, 3),
                    "logging_s": round(statistics.median(logging_s[name][1:]), 3),
                    "ratio": round(ratio, 3),
                    "ratio_incl_import": round((with_rrd + imp) / base, 3),
                    "rrd_MB": round(rrd.stat().st_size / 1e6, 2),
                    "target": f"< {TARGET}" if name == "replay" else "(info)",
                    "verdict": verdict(ratio < TARGET) if name == "replay" else "-",
                }
            )
    print_table(
        f"--rrd overhead (median of {args.repeat}; replay: 2 policies x {args.seeds} seeds"
        f" x {args.iterations} iterations)",
        rows,
    )
    print(
        f"\nimporting rerun (tacticli.viz), once per process with --rrd/--spawn/--connect:"
        f" {imp:.2f} s"
    )


if __name__ == "__main__":
    main()
