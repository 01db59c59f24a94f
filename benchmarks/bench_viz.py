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

Recordings (issue 14 target 7), on the CLI's own path (``tacticli`` in a subprocess, alternated
with and without ``--rrd``, median of ``--repeat``): ``acquire sim cyskin`` (Scimeca's object
set, ``--repeats 5``: 1080 touches) and ``info`` of the file it wrote; the ``.rrd`` size over
the MCAP's for the default ``--heatmap trial`` and for ``--heatmap every`` (the old per-frame
images). Targets: ``.rrd`` <= 2x the MCAP, time with / without ``--rrd`` < 1.2.

    python benchmarks/bench_viz.py [--seeds 4] [--iterations 60] [--repeat 3] [--only recordings]
"""

from __future__ import annotations

import argparse
import resource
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


SIZE_TARGET = 2.0
OVERHEAD_TARGET = 1.2


def _cli(*args: str) -> float:
    """CPU seconds (user + system) of ``tacticli ARGS`` in a child process: on a shared machine
    other people's load inflates wall time far more than CPU time."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-m", "tacticli", *args], check=True, capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def recordings(repeat: int) -> None:
    """Recording sizes and --rrd overheads of acquire sim cyskin and info, through the CLI."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        mcap, rrd = d / "c.mcap", d / "c.rrd"
        acquire = ["acquire", "sim", "cyskin", "-o", str(mcap), "--repeats", "5", "--seed", "0"]
        times: dict[str, list[float]] = {k: [] for k in ("acq", "acq_rrd", "info", "info_rrd")}
        _cli(*acquire)  # warm-up (page cache, kernels)
        for _ in range(repeat):
            times["acq"].append(_cli(*acquire))
            times["acq_rrd"].append(_cli(*acquire, "--rrd", str(rrd)))
            times["info"].append(_cli("info", str(mcap)))
            times["info_rrd"].append(_cli("info", str(mcap), "--rrd", str(rrd)))
        med = {k: statistics.median(v) for k, v in times.items()}
        size = {"trial": rrd.stat().st_size}
        _cli("info", str(mcap), "--rrd", str(rrd), "--heatmap", "every")
        size["every"] = rrd.stat().st_size
        m = mcap.stat().st_size
        for mode in ("trial", "every"):
            r = size[mode] / m
            rows.append(
                {
                    "measure": f".rrd / .mcap (--heatmap {mode})",
                    "ours": f"{size[mode] / 1e6:.1f} MB",
                    "reference": f"{m / 1e6:.1f} MB",
                    "ratio": round(r, 2),
                    "target": f"<= {SIZE_TARGET}" if mode == "trial" else "(old default)",
                    "verdict": verdict(r <= SIZE_TARGET) if mode == "trial" else "-",
                }
            )
        for name, a, b in (("acquire sim cyskin", "acq_rrd", "acq"), ("info", "info_rrd", "info")):
            r = med[a] / med[b]
            rows.append(
                {
                    "measure": f"{name}: CPU with / without --rrd",
                    "ours": f"{med[a]:.2f} s",
                    "reference": f"{med[b]:.2f} s",
                    "ratio": round(r, 2),
                    "target": f"< {OVERHEAD_TARGET}",
                    "verdict": verdict(r < OVERHEAD_TARGET),
                }
            )
    print_table(f"recordings through the CLI (CPU, median of {repeat}, 1080 CySkin touches)", rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--iterations", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", choices=("recordings", "pipelines"), default=None)
    args = ap.parse_args()
    if args.only != "pipelines":
        recordings(args.repeat)
    if args.only == "recordings":
        return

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
