"""CSV import benchmark (issue 12 part 6): 1,000 BioTac trials of 800 rows, as published (timestamp
with 9 decimals, tdc, tac, pdc, pac1..22, ele1..19, a trailing comma on every row).

Rows, each measured in this run on one core (pyarrow's threads off, BLAS single-threaded):

1. reference: ``pyarrow.csv.read_csv`` of every file (given the 46 column names, so the trailing
   comma parses; values inferred as pyarrow does).
2. read: the trials exactly as ``tacticli import csv`` builds them (``read_csv_trials``: dialect,
   column plan, exact times, integer checks, Trial records), without writing.
3. import: ``import_csv`` end to end, the code path of ``tacticli import csv``: read + MCAP write.

Each step is timed by this process's CPU seconds (the machine is shared; wall time is printed
beside it), the steps alternated ``--repeat`` times. Target: the import under 10 s
(``--files`` scales it; the verdict is on 1,000 files); the read
path's ratio to the reference says what the CSV side costs beyond parsing.

    python benchmarks/bench_csv.py                 # 1,000 files
    python benchmarks/bench_csv.py --files 100     # quick
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pyarrow.csv as pacsv
from _harness import print_table, verdict

from tacticli.importers.csv import import_csv, read_csv_trials

NAMES = (
    ["timestamp", "tdc", "tac", "pdc"]
    + [f"pac{i}" for i in range(1, 23)]
    + [f"ele{i}" for i in range(1, 20)]
)
LABELS = "{object}/{object}_{trial}_bio.csv"


def write_files(root: Path, n_files: int, rows: int, seed: int = 0) -> list[Path]:
    rng = np.random.default_rng(seed)
    paths = []
    t0 = 1_700_000_000 * 10**9
    for k in range(n_files):
        obj = f"object{k % 10}"
        p = root / obj / f"{obj}_{k:04d}_bio.csv"
        p.parent.mkdir(parents=True, exist_ok=True)
        t = t0 + k * 20 * 10**9 + np.arange(rows) * 10_000_000 + rng.integers(0, 1000, rows)
        v = rng.integers(0, 4096, (rows, len(NAMES) - 1))
        lines = [",".join(NAMES)]
        lines += [
            f"{ti // 10**9}.{ti % 10**9:09d}," + ",".join(map(str, r)) + ","
            for ti, r in zip(t.tolist(), v.tolist(), strict=True)
        ]
        p.write_text("\n".join(lines) + "\n")
        paths.append(p)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--files", type=int, default=1000)
    ap.add_argument("--rows", type=int, default=800)
    ap.add_argument("--repeat", type=int, default=1, help="alternated runs; CPU medians")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "logs"
        paths = write_files(root, args.files, args.rows)
        pattern = str(root / "*" / "*_bio.csv")
        opts = pacsv.ReadOptions(column_names=[*NAMES, "trailing"], skip_rows=1, use_threads=False)

        def reference() -> int:
            return sum(pacsv.read_csv(p, read_options=opts).num_rows for p in paths)

        def read() -> int:
            trials = read_csv_trials(pattern, sensor="biotac", labels=LABELS)
            return sum(len(t.streams["biotac/F0"]) for t in trials)

        def full() -> int:
            s = import_csv(pattern, Path(tmp) / "out.mcap", sensor="biotac", labels=LABELS)
            return s.trials

        reference()  # warm the page cache and pyarrow's first-call set-up
        steps = (("pyarrow.csv.read_csv", reference), ("read", read), ("import", full))
        cpu: dict[str, list[float]] = {name: [] for name, _ in steps}
        walls: dict[str, list[float]] = {name: [] for name, _ in steps}
        for _ in range(args.repeat):  # alternated, so load from others hits every step alike
            for name, fn in steps:
                w, c = time.perf_counter(), time.process_time()
                fn()
                walls[name].append(time.perf_counter() - w)
                cpu[name].append(time.process_time() - c)
    timings = {name: statistics.median(v) for name, v in cpu.items()}
    ref = timings["pyarrow.csv.read_csv"]
    scale = 1000 / args.files
    rows = [
        {
            "step": name,
            "files": args.files,
            "CPU s": f"{sec:.2f}",
            "wall s": f"{statistics.median(walls[name]):.2f}",
            "ms/file": f"{1000 * sec / args.files:.2f}",
            "x reference": f"{sec / ref:.2f}",
            "1,000 files (CPU s)": f"{sec * scale:.1f}",
        }
        for name, sec in timings.items()
    ]
    print_table(f"CSV import, {args.files} files x {args.rows} rows, one core", rows)
    total = timings["import"] * scale
    write_share = (timings["import"] - timings["read"]) / timings["import"]
    print(
        f"\nimport of 1,000 files: {total:.1f} s CPU (target < 10 s): {verdict(total < 10)}; "
        f"MCAP writing is {write_share:.0%} of it"
    )


if __name__ == "__main__":
    main()
