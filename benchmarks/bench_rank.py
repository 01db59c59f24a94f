"""Ranking pairs by Bhattacharyya confusion: vectorised tacticli.explore vs a plain Python loop.

    python benchmarks/bench_rank.py            # about a minute on 2 cores
    python benchmarks/bench_rank.py --quick    # smaller loop sample

Cases: Scimeca's scale (27 pairs x 8 classes, 2-D) and a large one (1,000 pairs x 60 classes,
8-D) with full, shrunk, diagonal and pooled covariances. "rank" is one call of
``explore.rank(beliefs)`` (confusion + benefits + sorting); "loop" computes the same confusion
matrices with a Python double loop over class pairs per pair (numpy slogdet/solve per class
pair, symmetric half only). For the large case the loop runs on a sample of pairs and is scaled
to all pairs (its cost per pair is constant); its results are checked equal on that sample.

Full and diagonal covariances of the large case go through the compiled kernel
(:mod:`tacticli._kernels`, numba) on all usable cores; the second table measures the same
ranking side by side on one thread and on numpy alone (no numba).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time

import numpy as np
from _harness import print_table, timeit_median, verdict

from tacticli import _kernels
from tacticli.beliefs import PairBeliefs
from tacticli.explore import confusion_matrix, rank


def make_beliefs(
    n_pairs: int, n_classes: int, d: int, covariance: str, seed: int = 0
) -> PairBeliefs:
    """Beliefs fitted on simulated trials: 10 per class and pair, random class centres."""
    rng = np.random.default_rng(seed)
    n = 10
    spread = rng.uniform(0.2, 3.0, n_pairs)  # pairs differ in how well they separate classes
    centres = rng.normal(size=(n_pairs, n_classes, 1, d)) * spread[:, None, None, None]
    A = rng.normal(size=(n_pairs, n_classes, d, d)) * 0.3 + np.eye(d)
    X = centres + rng.normal(size=(n_pairs, n_classes, n, d)) @ np.swapaxes(A, -1, -2)
    y = np.broadcast_to(np.arange(n_classes)[None, :, None], (n_pairs, n_classes, n)).ravel()
    pairs = np.broadcast_to(np.arange(n_pairs)[:, None, None], (n_pairs, n_classes, n)).ravel()
    names = np.asarray([f"m{p:04d}@none" for p in range(n_pairs)])
    return PairBeliefs(covariance=covariance).fit(X.reshape(-1, d), y, names[pairs])


def bc_loop(m: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Confusion of one pair, (K, K), the straightforward way."""
    K = len(m)
    C = np.eye(K)
    ld = [np.linalg.slogdet(S[k])[1] for k in range(K)]
    for i in range(K):
        for j in range(i + 1, K):
            Sb = 0.5 * (S[i] + S[j])
            dm = m[i] - m[j]
            db = dm @ np.linalg.solve(Sb, dm) / 8 + 0.5 * (
                np.linalg.slogdet(Sb)[1] - 0.5 * (ld[i] + ld[j])
            )
            C[i, j] = C[j, i] = np.exp(-db)
    return C


def run_case(
    label: str,
    n_pairs: int,
    n_classes: int,
    d: int,
    cov: str,
    loop_pairs: int,
    target_ms: float,
    repeat: int,
):
    b = make_beliefs(n_pairs, n_classes, d, cov)
    g = b.groups()[0]
    t_rank = timeit_median(lambda: rank(b), repeat=repeat, warmup=1)
    t_conf = timeit_median(
        lambda: confusion_matrix(g.means, g.covariances), repeat=repeat, warmup=1
    )
    sample = np.linspace(0, n_pairs - 1, min(loop_pairs, n_pairs)).astype(int)
    ref = np.stack([bc_loop(g.means[p], g.covariances[p]) for p in sample])
    t_loop = timeit_median(
        lambda: [bc_loop(g.means[p], g.covariances[p]) for p in sample],
        repeat=5 if n_pairs <= 100 else 1,
    ) * (n_pairs / len(sample))
    fast = confusion_matrix(g.means[sample], g.covariances[sample])
    err = float(np.max(np.abs(fast - ref)))
    assert err < 1e-9, f"{label}: vectorised and loop confusions differ by {err}"
    by_name = {r.pair: r for r in rank(b)}
    full = confusion_matrix(g.means, g.covariances)
    assert all(np.array_equal(by_name[p].confusion, full[i]) for i, p in enumerate(g.pairs))
    return {
        "case": label,
        "cov": cov,
        "rank_ms": t_rank * 1e3,
        "confusion_ms": t_conf * 1e3,
        "loop_ms": t_loop * 1e3,
        "loop_pairs": f"{len(sample)}/{n_pairs}",
        "x_faster": t_loop / t_rank,
        "max_abs_diff": err,
        "target_ms": target_ms,
        "rank<target": verdict(t_rank * 1e3 < target_ms),
        ">=30x": verdict(t_loop / t_rank >= 30),
    }


@contextlib.contextmanager
def mode(kernel: bool, threads: int | None):
    """Rank with or without the compiled kernel, on ``threads`` threads (None: all cores)."""
    saved_min, saved_env = _kernels.MIN_MATRICES, os.environ.get("TACTICLI_THREADS")
    if not kernel:
        _kernels.MIN_MATRICES = sys.maxsize
    if threads is not None:
        os.environ["TACTICLI_THREADS"] = str(threads)
    try:
        yield
    finally:
        _kernels.MIN_MATRICES = saved_min
        if saved_env is None:
            os.environ.pop("TACTICLI_THREADS", None)
        else:
            os.environ["TACTICLI_THREADS"] = saved_env


def compare_modes(cov: str) -> dict:
    """The large case ranked three ways, side by side."""
    b = make_beliefs(1000, 60, 8, cov)
    row: dict = {"case": "1000 pairs x 60 classes, 8-D", "cov": cov}
    ref = None
    for label, kernel, threads in (
        ("numpy_ms", False, None),
        ("kernel_1thread_ms", True, 1),
        (f"kernel_{_kernels.threads()}threads_ms", True, None),
    ):
        with mode(kernel, threads):
            row[label] = timeit_median(lambda: rank(b), repeat=3, warmup=1) * 1e3
            out = {r.pair: r.confusion for r in rank(b)}
        if ref is None:
            ref = out
        else:  # every way gives the same confusion matrices
            assert max(float(np.max(np.abs(out[p] - ref[p]))) for p in ref) < 1e-12
    row["1thread_vs_numpy"] = row["numpy_ms"] / row["kernel_1thread_ms"]
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="loop over fewer pairs of the large case")
    args = ap.parse_args(argv)
    kernel = "numba" if _kernels.available() else "not installed (numpy only)"
    print(f"compiled kernel: {kernel}; threads: {_kernels.threads()}")
    if _kernels.available():
        # what a process pays once: numba's import plus the disk cache (or the first compile)
        t0 = time.perf_counter()
        m, S = np.zeros((1, 3, 8)), np.broadcast_to(np.eye(8), (1, 3, 8, 8)).copy()
        for diag in (False, True):
            _kernels.confusion(m, S, diag=diag)
        took = time.perf_counter() - t0
        print(f"first use of the d = 8 kernels in this process: {took:.2f} s (not in the timings)")
    big_loop = 5 if args.quick else 20
    rows = [run_case("27 pairs x 8 classes, 2-D", 27, 8, 2, "full", 27, 1.0, repeat=51)]
    for cov in ("full", "shrunk", "diag", "pooled"):
        rows.append(
            run_case("1000 pairs x 60 classes, 8-D", 1000, 60, 8, cov, big_loop, 200.0, repeat=3)
        )
    print_table(
        "explore.rank: median time per ranking vs a Python double loop over class pairs", rows
    )
    if _kernels.available():
        print_table(
            "the large case: numpy alone, the compiled kernel on one thread, on all threads",
            [compare_modes(cov) for cov in ("full", "diag")],
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
