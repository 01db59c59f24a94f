"""A 100k-frame BioTac session: writing it, cold MCAP decode and cached reads.

Targets (issue 2): >= 100k frames/s cold on one core; a cached read within 2x of np.load.
Issue 14: writing and cold decoding within 2x of the Rust ``mcap`` crate (benchmarks/mcap_ref,
built with cargo when present) on the same file, in CPU seconds, alternated in one run.
    python benchmarks/bench_store.py [--frames 100000]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

import numpy as np
from _harness import print_table, timeit_median, verdict

from tacticli.records import Movement, Stream, Trial
from tacticli.store import read_trials, write_session
from tacticli.store.cache import read_cached


def make_session(path: Path, frames: int, per_trial: int = 1000) -> None:
    rng = np.random.default_rng(0)
    trials = []
    for i in range(frames // per_trial):
        t = i * 20_000_000_000 + np.arange(per_trial, dtype=np.int64) * 10_000_000
        fields = {
            "electrodes": rng.integers(1, 4096, (per_trial, 19)).astype(np.uint16),
            "pdc": rng.integers(1, 4096, per_trial).astype(np.uint16),
            "tac": rng.integers(1, 4096, per_trial).astype(np.uint16),
            "tdc": rng.integers(1, 4096, per_trial).astype(np.uint16),
            "pac": rng.integers(1, 4096, (per_trial, 22)).astype(np.uint16),
        }
        trials.append(
            Trial(
                f"t{i}",
                "biotac",
                "copper",
                Movement("static", "static", {}, 15.0),
                start_ns=int(t[0]),
                streams={"biotac/F0": Stream(t_ns=t, fields=fields)},
            )
        )
    write_session(path, trials)


def _against_rust(path: Path, trials: list, tmp: Path, repeat: int = 5) -> list[dict]:
    """Write and cold-decode rows beside benchmarks/mcap_ref (empty without cargo)."""
    import statistics
    import time

    from run_all import rust_ref, rust_seconds

    exe = rust_ref()
    if exe is None:
        return []

    def cpu(fn) -> float:  # type: ignore[no-untyped-def]
        t = time.process_time()
        fn()
        return time.process_time() - t

    runs: dict[str, list[float]] = {k: [] for k in ("w", "rw", "r", "rr")}
    for _ in range(repeat):  # alternated: the load of others hits both alike
        runs["w"].append(cpu(lambda: write_session(tmp / "w.mcap", trials)))
        runs["rw"].append(rust_seconds(exe, "write", str(path), str(tmp / "rw.mcap"), "1"))
        runs["r"].append(cpu(lambda: read_trials(path)))
        runs["rr"].append(rust_seconds(exe, "read", str(path), "1"))
    m = {k: statistics.median(v) for k, v in runs.items()}
    return [
        {
            "step": step,
            "ours (s)": f"{m[a]:.3f}",
            "Rust (s)": f"{m[b]:.3f}",
            "ratio": f"{m[a] / m[b]:.2f}x",
            "target": "<= 2x",
            "": verdict(m[a] <= 2 * m[b]),
        }
        for step, a, b in (("write_session", "w", "rw"), ("cold decode", "r", "rr"))
    ]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=100_000)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="tacticli-bench-"))
    try:
        path = tmp / "session.mcap"
        make_session(path, args.frames)
        cache = tmp / "cache"
        cold = timeit_median(lambda: read_trials(path), repeat=3)
        read_cached(path, cache_root=cache)
        cached = timeit_median(lambda: read_cached(path, cache_root=cache), repeat=7, warmup=1)
        trials = read_trials(path)
        npy = tmp / "npy"
        npy.mkdir()
        for f in trials[0].streams["biotac/F0"].fields:
            np.save(npy / f"{f}.npy", np.concatenate([t.streams["biotac/F0"][f] for t in trials]))
        np.save(npy / "t_ns.npy", np.concatenate([t.streams["biotac/F0"].t_ns for t in trials]))
        files = sorted(npy.glob("*.npy"))
        base = timeit_median(lambda: [np.load(f) for f in files], repeat=7, warmup=1)
        n = args.frames
        native = _against_rust(path, trials, tmp)
        print_table(
            f"BioTac session decode, {n} frames ({path.stat().st_size / 1e6:.1f} MB MCAP)",
            [
                {
                    "read": "np.load of the same arrays (.npy)",
                    "seconds": base,
                    "frames/s": n / base,
                    "x np.load": 1.0,
                    "target": "",
                    "": "",
                },
                {
                    "read": "MCAP cold decode",
                    "seconds": cold,
                    "frames/s": n / cold,
                    "x np.load": cold / base,
                    "target": ">= 100k frames/s",
                    "": verdict(n / cold >= 100_000),
                },
                {
                    "read": "cached read",
                    "seconds": cached,
                    "frames/s": n / cached,
                    "x np.load": cached / base,
                    "target": "<= 2x np.load",
                    "": verdict(cached / base <= 2.0),
                },
            ],
        )
        if native:
            print_table("The same session against the Rust mcap crate (CPU seconds)", native)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
