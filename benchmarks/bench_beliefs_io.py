"""Beliefs files: size, write and read time of JSON vs .npz, side by side.

    python benchmarks/bench_beliefs_io.py            # about a minute on 2 cores
    python benchmarks/bench_beliefs_io.py --quick    # 200 pairs instead of 1,000

Beliefs as in bench_rank's large case: 1,000 pairs x 60 classes, 8-D, full covariances (10
simulated trials per class and pair). "read" is ``read_beliefs`` (parse + rebuild the densities,
what ``tacticli rank`` pays before ranking); "parse" is only ``json.load`` or loading every
``.npz`` member, so the rest is the rebuild both formats share. The beliefs read back are
checked to predict bit-identically to the originals.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from _harness import print_table, timeit_median
from bench_rank import make_beliefs

from tacticli.beliefs import read_beliefs, write_beliefs


def _parse(path: Path) -> None:
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            [z[k] for k in z.files]
    else:
        with open(path, encoding="utf-8") as fh:
            json.load(fh)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="200 pairs instead of 1,000")
    args = ap.parse_args(argv)
    n_pairs = 200 if args.quick else 1000
    b = make_beliefs(n_pairs, 60, 8, "full")
    rng = np.random.default_rng(1)
    X = rng.normal(size=(500, 8))
    pairs = b.pairs_[rng.integers(0, n_pairs, 500)]
    ref = b.log_likelihood(X, pairs)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for ext in ("json", "npz"):
            path = Path(tmp) / f"big.beliefs.{ext}"
            t_write = timeit_median(lambda p=path: write_beliefs(p, b, task="t"), repeat=3)
            t_read = timeit_median(lambda p=path: read_beliefs(p), repeat=3)
            t_parse = timeit_median(lambda p=path: _parse(p), repeat=3)
            back, _ = read_beliefs(path)
            assert np.array_equal(back.log_likelihood(X, pairs), ref), ext
            rows[ext] = {
                "size_MB": path.stat().st_size / 1e6,
                "write_ms": t_write * 1e3,
                "read_ms": t_read * 1e3,
                "parse_ms": t_parse * 1e3,
            }
    table = [
        {
            "": key,
            "json": rows["json"][key],
            "npz": rows["npz"][key],
            "json/npz": rows["json"][key] / rows["npz"][key],
        }
        for key in rows["json"]
    ]
    print_table(
        f"beliefs file, {n_pairs} pairs x 60 classes, 8-D, full: JSON vs .npz (median of 3)",
        table,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
