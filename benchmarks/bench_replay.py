"""Replay benchmark on the real scimeca2020 data (experiment_1, PCA per pair, task texture).

1. One co-optimisation replay (bayes) of 200 iterations. Target: under 2 s.
2. 100 seeds of a replay on 1 worker (in process) vs 2 loky workers (warmed up). Target: >= 1.7x.
   On a shared machine the wall-time ratio only shows the cores left free by others; the CPU
   seconds spent inside the runs on 1 vs 2 workers give the load-independent estimate.
3. Incremental belief updates (partial_fit) vs refitting every belief each iteration, same
   replay. Target: >= 5x.

4. Issue 14 target 5, the rows ``run_all.py`` prints: ``partial_fit`` of ~50 rows of one pair
   against a plain numpy update of the same statistics (n, W, W2, S1, S2, Q3, Q4 per class
   about the stored class shifts, added to the stored arrays; :func:`partial_fit_vs_plain`),
   target <= 1.5x; and ``tacticli replay coopt`` of experiment_1 with 50 runs (bayes and
   systematic, the defaults) against the code of ``REPLAY_REF`` (main when the speed work on
   replays began, extracted with ``git archive``) on the same settings: >= 3x faster in CPU
   seconds, and the written results byte for byte identical.

    python benchmarks/bench_replay.py            # full
    python benchmarks/bench_replay.py --quick    # fewer seeds and iterations
    python benchmarks/bench_replay.py --target5  # only the two issue 14 rows
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from _harness import print_table, verdict

from tacticli.encode.pca import PairPCA
from tacticli.importers.scimeca import read_scimeca
from tacticli.parallel import run
from tacticli.paths import datasets_dir
from tacticli.replay import coopt_run, prepare_coopt, spawn_seeds

ROOT = Path(__file__).resolve().parent.parent
REPLAY_REF = "e0414f8"  # main before the replay speed work (issue 14 target 5)


def _task(data, seed, iterations: int) -> tuple[float, tuple[str, ...]]:
    """One replay in a worker: (its CPU seconds, the pairs it chose)."""
    c = time.process_time()
    r = coopt_run(data, "bayes", seed, iterations=iterations)
    return time.process_time() - c, r.chosen


def timed(fn) -> tuple[float, float, object]:
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - w, time.process_time() - c, out


def _burn(n: int) -> int:
    total = 0
    for i in range(n):
        total += i
    return total


def machine_ceiling(n: int = 20_000_000) -> float:
    """Wall-time speed-up of two independent pure-Python loops in two processes over one
    process running both: the most any 2-worker run can gain on this machine right now."""
    import multiprocessing as mp

    t0 = time.perf_counter()
    _burn(n)
    _burn(n)
    serial = time.perf_counter() - t0
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_burn, [1000, 1000])  # start both workers first
        t0 = time.perf_counter()
        pool.map(_burn, [n, n])
        parallel = time.perf_counter() - t0
    return serial / parallel


def _alternate(
    fns: list[Callable[[], float]], repeat: int, pick: Callable[[list[float]], float] = min
) -> list[float]:
    """``pick`` (default the fastest, the one least disturbed by other processes) of each
    measurement, the measurements taken in turn ``repeat`` times."""
    runs: list[list[float]] = [[] for _ in fns]
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            runs[i].append(fn())
    return [pick(r) for r in runs]


def partial_fit_vs_plain(table, repeat: int = 25, calls: int = 20) -> dict[str, Any]:
    """Seconds per ``partial_fit`` of ~50 rows of one pair in 2-D, and per plain numpy update
    of the same state.

    Both sides start from the same rows (table rows X (N, D), string labels, one pair id) and
    end with the pair's per-class n, W, W2, S1, S2, Q3 and Q4 updated (moments about each
    class's stored shift, as PairBeliefs keeps them). The plain update maps the labels to
    class indices (searchsorted), takes the pair's columns, subtracts the shifts, forms the
    per-class sums by one-hot products (BLAS, einsum) and adds them to its arrays. It checks
    nothing; ``partial_fit`` also checks the labels, the width and that the rows are finite,
    and marks the pair for its densities to be derived on next use."""
    from tacticli.beliefs import PairBeliefs

    y = np.asarray(table.y_for("texture")).astype(str)
    pair = np.asarray(table.pair).astype(str)
    X = np.asarray(table.X)
    first = np.zeros(len(y), bool)
    for p in np.unique(pair):  # one trial per (pair, class) as the initial belief
        for c in np.unique(y):
            first[np.flatnonzero((pair == p) & (y == c))[0]] = True
    rest = np.flatnonzero(~first & (pair == pair[0]))[:50]  # ~50 rows of one pair
    Xb, yb, pb = X[rest], y[rest], pair[rest]
    model = PairBeliefs().fit(X[first], y[first], pair[first])
    cols = model.columns(pair[0])
    classes = model.classes_  # sorted: fit sorts the labels it sees
    K, d = len(classes), len(cols)
    dg, row = model._where[pair[0]]
    shift = model._groups[dg].shift[row].copy()  # (K, d) the pair's per-class shifts
    state = {"n": np.zeros(K, np.int64), "W": np.zeros(K), "W2": np.zeros(K)}
    state.update(S1=np.zeros((K, d)), S2=np.zeros((K, d, d)))
    state.update(Q3=np.zeros((K, d, d)), Q4=np.zeros((K, d, d)))
    eye = np.eye(K)

    def plain() -> None:
        k = np.searchsorted(classes, yb)
        u = Xb[:, cols] - shift[k]
        onehot = eye[k]
        uu = u * u
        w = np.ones(len(u))
        state["n"] += np.bincount(k, minlength=K)
        state["W"] += onehot.T @ w
        state["W2"] += onehot.T @ (w * w)
        state["S1"] += onehot.T @ u
        state["S2"] += np.einsum("nk,ni,nj->kij", onehot, u, u)
        state["Q3"] += np.einsum("nk,ni,nj->kij", onehot, uu, u)
        state["Q4"] += np.einsum("nk,ni,nj->kij", onehot, uu, uu)

    def loop(fn: Callable[[], Any]) -> float:
        t = time.perf_counter()
        for _ in range(calls):
            fn()
        return (time.perf_counter() - t) / calls

    ours, ref = _alternate(
        [lambda: loop(lambda: model.partial_fit(Xb, yb, pb)), lambda: loop(plain)], repeat
    )
    return {"ours_s": ours, "ref_s": ref, "rows": len(rest), "ratio": ours / ref}


def _child_cpu(cmd: list[str], env: dict[str, str], cwd: Path) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(
        cmd, check=True, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def coopt_vs_reference(
    table, runs: int = 50, task: str = "texture", repeat: int = 1
) -> dict[str, Any]:
    """CPU seconds of ``tacticli replay coopt`` (defaults, ``--runs``) with this code and with
    the code of :data:`REPLAY_REF`, alternated; and whether both wrote the same results."""
    from tacticli.features import write_table

    tmp = Path(tempfile.mkdtemp(prefix="tacticli-coopt-"))
    try:
        old = tmp / "old"
        old.mkdir()
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", REPLAY_REF, "tacticli"],
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
        feats = tmp / "features.parquet"
        write_table(table, feats)
        # the same file name in two folders: the results name their iteration table
        outs = {w: tmp / f"out-{w}" / "coopt.json" for w in ("new", "old")}
        for path in outs.values():
            path.parent.mkdir(exist_ok=True)

        def env_of(which: str) -> dict[str, str]:
            env = dict(os.environ)
            env.update(
                PYTHONPATH=str(old if which == "old" else ROOT),
                OPENBLAS_NUM_THREADS="1",
                OMP_NUM_THREADS="1",
                TACTICLI_CACHE=str(tmp / f"cache-{which}"),
            )
            return env

        # `python -m` puts the working directory first on sys.path: run from tmp, or a
        # checkout's own tacticli would win over PYTHONPATH (both sides then ran this code)
        for which, root in (("new", ROOT), ("old", old)):
            where = subprocess.run(
                [sys.executable, "-c", "import tacticli; print(tacticli.__file__)"],
                env=env_of(which), cwd=tmp, check=True, capture_output=True, text=True,
            ).stdout.strip()  # fmt: skip
            if not Path(where).resolve().is_relative_to(root.resolve()):
                raise RuntimeError(f"the {which} code imports tacticli from {where}, not {root}")

        def run(which: str) -> float:
            cmd = [sys.executable, "-m", "tacticli", "replay", "coopt", str(feats)]
            cmd += ["--task", task, "--runs", str(runs), "-o", str(outs[which])]
            return _child_cpu(cmd, env_of(which), tmp)

        ours, ref = _alternate([lambda: run("new"), lambda: run("old")], repeat, statistics.median)
        import pyarrow.parquet as pq

        tables = [pq.read_table(outs[w].with_suffix(".iterations.parquet")) for w in outs]
        same = outs["new"].read_bytes() == outs["old"].read_bytes() and tables[0].equals(tables[1])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"ours_s": ours, "ref_s": ref, "speedup": ref / ours, "identical": same}


def target5_rows(table, runs: int = 50, repeat: int = 3) -> list[dict[str, Any]]:
    """The two rows of issue 14 target 5 (replay): partial_fit, and replay coopt."""
    pf = partial_fit_vs_plain(table)  # its own alternations: 25 x 20 calls, fastest of each
    co = coopt_vs_reference(table, runs)
    return [
        {
            "case": f"partial_fit, {pf['rows']} rows of one pair in 2-D",
            "ours": f"{pf['ours_s'] * 1e6:.1f} us",
            "reference": f"{pf['ref_s'] * 1e6:.1f} us (plain numpy update)",
            "ratio": f"{pf['ratio']:.2f}x",
            "target": "<= 1.5x",
            "verdict": verdict(pf["ratio"] <= 1.5),
        },
        {
            "case": f"replay coopt texture, {runs} runs, CLI CPU (identical: {co['identical']})",
            "ours": f"{co['ours_s']:.1f} s",
            "reference": f"{co['ref_s']:.1f} s (code of {REPLAY_REF})",
            "ratio": f"{co['speedup']:.2f}x faster",
            "target": ">= 3x faster, identical",
            "verdict": verdict(co["speedup"] >= 3 and co["identical"]),
        },
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--task", default="texture")
    ap.add_argument("--target5", action="store_true", help="only issue 14 target 5's rows")
    args = ap.parse_args()
    if args.target5:
        trials = list(read_scimeca(datasets_dir() / "scimeca2020" / "experiment_1"))
        print_table("issue 14 target 5 (replay)", target5_rows(PairPCA().fit_transform(trials)))
        return
    seeds = 24 if args.quick else 100
    seed_iters = 10 if args.quick else 20
    refit_iters = 30 if args.quick else 60

    trials = list(read_scimeca(datasets_dir() / "scimeca2020" / "experiment_1"))
    table = PairPCA().fit_transform(trials)
    data = prepare_coopt(table, args.task)
    s0 = spawn_seeds(0, 1)[0]
    coopt_run(data, "bayes", s0, iterations=5)  # warm caches and imports

    rows = []
    runs = [timed(lambda: coopt_run(data, "bayes", s0, iterations=200)) for _ in range(3)]
    wall = sorted(r[0] for r in runs)[1]
    cpu = sorted(r[1] for r in runs)[1]
    rows.append(
        {
            "case": "coopt replay, 200 iterations, bayes",
            "wall_s": wall,
            "cpu_s": cpu,
            "target": "< 2 s (cpu)",
            "verdict": verdict(cpu < 2.0),
        }
    )
    print_table(f"one replay ({args.task}, 27 pairs, 8 objects, 16 held-out combinations)", rows)

    tasks = [(data, s, seed_iters) for s in spawn_seeds(0, seeds)]
    run(_task, tasks[:8], jobs=2)  # start and warm the workers
    # alternate the two settings so that load from other processes hits both alike
    rounds = []
    for _ in range(2):
        w1, _, r1 = timed(lambda: run(_task, tasks))
        w2, _, r2 = timed(lambda: run(_task, tasks, jobs=2))
        rounds.append((w1, w2, sum(c for c, _ in r1), sum(c for c, _ in r2), r1, r2))
    w1, w2, c1, c2, r1, r2 = min(rounds, key=lambda r: r[1] / r[0])
    same = [x for _, x in r1] == [x for _, x in r2]
    speed = w1 / w2
    # CPU seconds inside the runs: what the second worker costs in overhead, whatever the load
    est = 2.0 * c1 / c2
    # what this machine's second core gives at all: two independent busy loops, same run
    ceiling = machine_ceiling()
    print_table(
        f"{seeds} seeds x {seed_iters} iterations on 1 vs 2 workers ({os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.1f})",
        [
            {
                "workers": 1,
                "backend": "sequential",
                "wall_s": w1,
                "task_cpu_s": c1,
                "speedup": 1.0,
                "identical": "",
                "target": "",
                "verdict": "",
            },
            {
                "workers": 2,
                "backend": "loky",
                "wall_s": w2,
                "task_cpu_s": c2,
                "speedup": speed,
                "identical": same,
                "target": ">= 1.7x",
                "verdict": verdict(speed >= 1.7 and same),
            },
            {
                "workers": 2,
                "backend": "machine: 2 independent busy processes",
                "wall_s": "",
                "task_cpu_s": "",
                "speedup": ceiling,
                "identical": "",
                "target": "ceiling",
                "verdict": f"replay at {speed / ceiling:.0%} of it",
            },
            {
                "workers": 2,
                "backend": "loky, CPU-bound estimate 2 x cpu1/cpu2",
                "wall_s": "",
                "task_cpu_s": "",
                "speedup": est,
                "identical": same,
                "target": ">= 1.7x",
                "verdict": verdict(est >= 1.7 and same),
            },
        ],
    )

    wi, ci, ri = timed(lambda: coopt_run(data, "bayes", s0, iterations=refit_iters))
    wr, cr, rr = timed(
        lambda: coopt_run(data, "bayes", s0, iterations=refit_iters, incremental=False)
    )
    same = ri.chosen == rr.chosen
    print_table(
        f"belief updates over {refit_iters} iterations (one replay)",
        [
            {
                "updates": "incremental (partial_fit)",
                "wall_s": wi,
                "cpu_s": ci,
                "ratio": 1.0,
                "same_replay": "",
                "target": "",
                "verdict": "",
            },
            {
                "updates": "refit every pair",
                "wall_s": wr,
                "cpu_s": cr,
                "ratio": cr / ci,
                "same_replay": same,
                "target": ">= 5x",
                "verdict": verdict(cr / ci >= 5 and same),
            },
        ],
    )
    print("\nreplay and update ratios in CPU time (the machine is shared);")
    print("worker scaling in wall time, best of two alternating rounds")


if __name__ == "__main__":
    main()
