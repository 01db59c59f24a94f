"""Expected information gain per decision: batched tacticli.explore vs the per-pair loop it
replaced (issue 18), and `replay identify --policy infogain` against `--policy bayes`.

    python benchmarks/bench_infogain.py            # a few minutes on 2 cores
    python benchmarks/bench_infogain.py --quick    # fewer cases, shorter replay

Part 1. One decision = the information gain of every one of 4 movements at a uniform prior
(the most expensive decision: nothing skipped), n = 64 draws per class (the replay default),
beliefs fitted on simulated trials (10 per class, confusable classes). "loop" is the
implementation before issue 18 (``tests.gaussians.information_gain_loop``: one pair at a time
through ``beliefs.sample`` and ``beliefs.log_posterior``); it runs on one movement and is scaled
by 4 (its cost per movement is constant). Both estimates and their standard errors are printed;
"z" is the largest |new - loop| / hypot(err_new, se_loop) over the movements (agreement within
Monte Carlo error: |z| below about 3). Times are wall and process CPU (the CPU time is what a
decision costs one core whatever else runs on the machine). 1-D/2-D problems take the Gauss-
Hermite rule where it costs at most 2 n draws per class (error then ~1e-4, not ~1e-2). Targets:
at K = 60, d = 47 (pooled covariance, the setting of issue 18's real table) >= 50x and < 50 ms
per decision.

Part 2. Through the CLI (subprocesses, the path a user takes): a synthetic 60-class, 4-movement,
47-feature table (3 sessions), `tacticli replay identify` with `--policy bayes` and with
`--policy infogain`, same seed and settings, pooled covariance. Target: ratio <= 5.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _harness import print_table, timeit_median, verdict

from tacticli.beliefs import PairBeliefs
from tacticli.explore import expected_information_gain
from tacticli.features import FeatureTable, write_table

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from tests.gaussians import information_gain_loop

MOVEMENTS = 4
N_INFO = 64


def make_beliefs(K: int, d: int, covariance: str, seed: int = 0) -> PairBeliefs:
    """4 movements of K classes in d dimensions, 10 trials each (more for full covariances)."""
    rng = np.random.default_rng(seed)
    n = 10 if covariance == "pooled" else max(10, d + 3)
    X, y, pairs = [], [], []
    for m in range(MOVEMENTS):
        centres = rng.normal(size=(K, d)) * (0.25 + 0.15 * m) * 6 / np.sqrt(d)
        for k in range(K):
            X.append(centres[k] + rng.normal(size=(n, d)))
            y += [k] * n
            pairs += [f"m{m}@none"] * n
    return PairBeliefs(covariance=covariance).fit(np.vstack(X), np.array(y), np.array(pairs))


def cpu_median(fn, repeat: int) -> float:
    """Median process CPU seconds of ``fn()``: what a decision costs a core, whatever else runs."""
    times = []
    for _ in range(repeat):
        c0 = time.process_time()
        fn()
        times.append(time.process_time() - c0)
    return float(np.median(times))


def decision_rows(cases, repeat: int) -> list[dict]:
    rows = []
    for covariance, K, d in cases:
        b = make_beliefs(K, d, covariance)
        pairs = list(b.pairs_)

        def new(b=b):
            return expected_information_gain(b, None, None, np.random.default_rng(1), N_INFO)

        t_new = timeit_median(new, repeat=repeat, warmup=1)
        c_new = cpu_median(new, repeat)
        ig, err = expected_information_gain(
            b, None, None, np.random.default_rng(1), N_INFO, return_error=True
        )
        t0, c0 = time.perf_counter(), time.process_time()
        ref1, se1 = information_gain_loop(
            b, pairs[:1], None, np.random.default_rng(2), N_INFO, return_error=True
        )
        t_loop = (time.perf_counter() - t0) * MOVEMENTS
        c_loop = (time.process_time() - c0) * MOVEMENTS
        z = float(np.abs(ig[0] - ref1[0]) / np.hypot(err[0], se1[0]))
        rows.append(
            {
                "covariance": covariance,
                "K": K,
                "d": d,
                "loop_ms": f"{1e3 * t_loop:.1f}",
                "new_ms": f"{1e3 * t_new:.2f}",
                "speedup": f"{t_loop / t_new:.0f}x",
                "loop_cpu_ms": f"{1e3 * c_loop:.1f}",
                "new_cpu_ms": f"{1e3 * c_new:.2f}",
                "cpu_speedup": f"{c_loop / c_new:.0f}x",
                "ig_new": f"{ig[0]:.3f} ± {err[0]:.3f}",
                "ig_loop": f"{ref1[0]:.3f} ± {se1[0]:.3f}",
                "z": f"{z:.1f}",
                "_t": (t_loop, t_new, c_loop, c_new),
            }
        )
    return rows


def identify_table(path: Path, K: int = 60, d: int = 47, seed: int = 0) -> None:
    """K objects, 4 movements of d features, 3 sessions of 6 trials per object and movement."""
    rng = np.random.default_rng(seed)
    n = 6
    cols: dict[str, list] = {k: [] for k in ("trial_id", "object", "movement", "session")}
    X = []
    for m in range(MOVEMENTS):
        centres = rng.normal(size=(K, d)) * (0.2 + 0.1 * m) * 6 / np.sqrt(d)
        for s in ("1", "2", "3"):
            for k in range(K):
                X.append(centres[k] + rng.normal(size=(n, d)))
                cols["object"] += [f"obj{k:02d}"] * n
                cols["movement"] += [f"m{m}"] * n
                cols["session"] += [s] * n
    N = len(cols["object"])
    cols["trial_id"] = [f"t{i}" for i in range(N)]
    ft = FeatureTable(
        morphology=["none"] * N,
        X=np.vstack(X),
        duration_s=np.full(N, 2.0),
        **cols,
    )
    write_table(ft, path)


def cli_seconds(table: Path, policy: str, presentations: int) -> float:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "tacticli",
        "replay",
        "identify",
        str(table),
        "--policy",
        policy,
        "--train-session",
        "1",
        "--test-session",
        "3",
        "--seeds",
        "1",
        "--test-presentations",
        str(presentations),
        "--covariance",
        "pooled",
        "--json",
    ]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    if args.quick:
        cases = [("pooled", 10, 8), ("pooled", 60, 47), ("full", 60, 47)]
    else:
        cases = [(c, K, d) for c in ("pooled", "full") for K in (10, 60, 200) for d in (2, 8, 47)]
    rows = decision_rows(cases, repeat=3 if args.quick else 5)
    t_loop, t_new, c_loop, c_new = next(
        r["_t"] for r in rows if (r["covariance"], r["K"], r["d"]) == ("pooled", 60, 47)
    )
    for r in rows:
        r.pop("_t")
    print_table(f"One decision: information gain of {MOVEMENTS} movements, n = {N_INFO}", rows)
    print(
        f"\npooled K=60 d=47: {t_loop / t_new:.0f}x faster in wall time, {c_loop / c_new:.0f}x "
        f"in CPU time (target >= 50x: {verdict(t_loop / t_new >= 50)} wall, "
        f"{verdict(c_loop / c_new >= 50)} CPU), {1e3 * t_new:.1f} ms per decision wall, "
        f"{1e3 * c_new:.1f} ms CPU (target < 50 ms: {verdict(t_new < 0.05)} wall, "
        f"{verdict(c_new < 0.05)} CPU; os.getloadavg() = {os.getloadavg()[0]:.1f})"
    )

    with tempfile.TemporaryDirectory() as tmp:
        table = Path(tmp) / "identify60.parquet"
        identify_table(table)
        pres = 1 if args.quick else 2
        bayes = cli_seconds(table, "bayes", pres)
        info = cli_seconds(table, "infogain", pres)
    ratio = info / bayes
    print_table(
        "replay identify through the CLI: 60 classes, 4 movements, 47 features, pooled",
        [
            {"policy": "bayes", "seconds": f"{bayes:.2f}"},
            {"policy": "infogain", "seconds": f"{info:.2f}"},
        ],
    )
    print(f"\ninfogain / bayes = {ratio:.2f} (target <= 5: {verdict(ratio <= 5)})")


if __name__ == "__main__":
    main()
