"""Every target of issue 14 in one table: ours beside the reference, the ratio, met or MISSED.

Measured on the real datasets (Scimeca 2020 experiment_1 and PHAC-2 HOLD, imported into MCAP
first) and on the paths the CLI takes. The machine is shared, so each figure is the median of
runs alternated with its reference, and everything is timed in CPU seconds (user + system; of
the process for in-process calls, of the child for CLI commands and the Rust reference), which
other people's load inflates far less than wall time. Issue 12's CSV import target is the
``csv`` row (1,000 generated BioTac logs of 800 rows, as ``benchmarks/bench_csv.py``).

    python benchmarks/run_all.py                 # every target, short runs (a few minutes)
    python benchmarks/run_all.py --only read,cache
    python benchmarks/run_all.py --only floor    # what no Python path on Scimeca can avoid
    python benchmarks/run_all.py --only replay   # target 5 (replay coopt runs 50 seeds twice)

The Rust reference (benchmarks/mcap_ref, the ``mcap`` crate with prost) is built with cargo
when cargo is on the PATH (the first build takes minutes); without it the write and read rows
compare with the Python ``mcap`` Writer/reader and zstd alone instead.
"""

from __future__ import annotations

import argparse
import json
import os
import re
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
from _harness import print_table

ROOT = Path(__file__).resolve().parent.parent
REF = Path(__file__).resolve().parent / "mcap_ref"


# ------------------------------------------------------------------------------ helpers
def env(**extra: str) -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    e.setdefault("OPENBLAS_NUM_THREADS", "1")
    e.setdefault("OMP_NUM_THREADS", "1")
    e.update(extra)
    return e


def cpu_of(cmd: list[str], **kw: Any) -> float:
    """CPU seconds (user + system) of a child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kw)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def alternate(fns: list[Callable[[], float]], repeat: int) -> list[float]:
    """Median of each measurement, the measurements run in turn ``repeat`` times."""
    runs: list[list[float]] = [[] for _ in fns]
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            runs[i].append(fn())
    return [statistics.median(r) for r in runs]


def row(
    target: str,
    what: str,
    ours: float,
    ref: float,
    ref_name: str,
    goal: str,
    ok: bool,
    unit: str = "s",
    faster: bool = False,
) -> dict[str, Any]:
    """One table row; the ratio is ours / reference (``faster``: reference / ours)."""
    ratio = (ref / ours if faster else ours / ref) if ref and ours else float("nan")
    return {
        "target": target,
        "measure": what,
        "ours": f"{ours:.4g} {unit}",
        "reference": f"{ref:.4g} {unit} ({ref_name})" if ref_name else "",
        "ratio": (f"{ratio:.2f}x" + (" faster" if faster else "")) if ref_name else "",
        "goal": goal,
        "": "met" if ok else "MISSED",
    }


def tacticli(*args: str) -> list[str]:
    return [sys.executable, "-m", "tacticli", *args]


# ------------------------------------------------------------------------------ data
class Data:
    """The real datasets imported once into a temporary folder."""

    def __init__(self, tmp: Path):
        from tacticli.paths import datasets_dir

        self.tmp = tmp
        d = datasets_dir()
        self.sci = tmp / "scimeca-exp1.mcap"
        self.phac = tmp / "phac2-hold.mcap"
        e = env(TACTICLI_CACHE=str(tmp / "import-cache"))
        for kind, src, out in (
            ("scimeca", d / "scimeca2020" / "experiment_1", self.sci),
            ("phac", d / "phac2-hold", self.phac),
        ):
            subprocess.run(
                tacticli("import", kind, str(src), "-o", str(out)),
                check=True,
                env=e,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )

    @property
    def files(self) -> list[tuple[str, Path]]:
        return [("Scimeca exp1", self.sci), ("PHAC-2 HOLD", self.phac)]


def rust_ref() -> Path | None:
    """The reference binary, built if cargo is present; None without cargo."""
    exe = REF / "target" / "release" / "mcap_ref"
    if exe.exists():
        return exe
    if shutil.which("cargo") is None:
        return None
    print(
        "building the Rust reference (benchmarks/mcap_ref, cargo build --release) ...",
        file=sys.stderr,
    )
    subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=REF, check=True)
    return exe


def rust_seconds(exe: Path, *args: str) -> float:
    """The reference's CPU seconds (every thread: the crate compresses with zstd workers)."""
    out = subprocess.run([str(exe), *args], check=True, capture_output=True, text=True).stdout
    got = json.loads(out)
    return float(got.get("cpu_seconds", got["seconds"]))


def cpu(fn: Callable[[], Any]) -> float:
    """CPU seconds of this process (user + system) spent in ``fn()``."""
    t = time.process_time()
    fn()
    return time.process_time() - t


# ------------------------------------------------------------------------------ targets
def t_write(data: Data, repeat: int) -> list[dict[str, Any]]:
    from tacticli.store import read_trials, write_session

    exe = rust_ref()
    rows = []
    for name, path in data.files:
        trials = read_trials(path)
        out = data.tmp / "w-ours.mcap"

        def ours(out: Path = out, trials: list = trials) -> float:
            return cpu(lambda: write_session(out, trials))  # import phac/scimeca's writer

        n = sum(len(s) for t in trials for s in t.streams.values())
        if exe is not None:

            def ref(path: Path = path) -> float:
                return rust_seconds(exe, "write", str(path), str(data.tmp / "w-ref.mcap"), "1")

            o, r = alternate([ours, ref], repeat)
            rows.append(
                row(
                    "1 write",
                    f"{name}: {n} frames, CPU",
                    o,
                    r,
                    "Rust mcap+prost",
                    "<= 2x",
                    o <= 2 * r,
                )
            )
        plain = _plain_mcap_writer(path, data.tmp / "w-plain.mcap")
        o, p = alternate([ours, plain], repeat)
        rows.append(
            row(
                "1 write",
                f"{name}: vs the Python mcap Writer, pre-serialised",
                o,
                p,
                "mcap Writer",
                "(context)",
                True,
            )
        )
    return rows


def t_floor(data: Data, repeat: int) -> list[dict[str, Any]]:
    """What any Python path must do on Scimeca's 2,160 trials of 4 frames, beside the Rust
    crate (which neither writes nor parses the trial records' JSON, nor makes objects):

    - write: each trial's start and end record as JSON, the exact bytes (``Trial.header`` and
      one JSON encoder built once, as ``store.batch`` does); no frame, no MCAP record, no
      compression;
    - read: the 4,320 records parsed in one ``json.loads`` (the cheapest way) and a Trial with
      one Stream of three array slices per trial, movements and morphologies shared; no frame
      decoded, no chunk read.
    """
    from mcap.reader import make_reader

    from tacticli.records import Morphology, Movement, Stream, Trial
    from tacticli.store import read_trials
    from tacticli.store.batch import _encode

    exe = rust_ref()
    if exe is None:
        return []
    path = data.sci
    trials = read_trials(path)
    frames = sum(len(s) for t in trials for s in t.streams.values())
    with open(path, "rb") as f:
        events = [
            bytes(m.data)
            for _, c, m in make_reader(f).iter_messages()
            if c.topic == "/tacticli/trial"
        ]
    t_ns = np.arange(frames, dtype=np.int64)
    taxels = np.zeros((frames, 7), np.int32)

    def write() -> float:
        def run() -> None:
            for t in trials:
                _encode({"event": "start", **t.header()}).encode()
                end = {"event": "end", "trial_id": t.trial_id, "end_ns": t.start_ns}
                _encode({**end, "frames": {n: len(s) for n, s in t.streams.items()}}).encode()

        return cpu(run)

    def read() -> float:
        def run() -> None:
            docs = json.loads(b"[" + b",".join(events) + b"]")
            mv, mo, a = Movement("a0"), Morphology(), 0
            for h in docs:
                if h["event"] != "start":
                    continue
                b = a + 4
                s = Stream(t_ns[a:b], {"taxels": taxels[a:b]}, t_ns[a:b])
                Trial(h["trial_id"], h["sensor"], h["object"], mv, mo, h["session"],
                      h["labels"], h["start_ns"], {"cyskin/0": s}, h["source"])  # fmt: skip
                a = b

        return cpu(run)

    def ref_w() -> float:
        return rust_seconds(exe, "write", str(path), str(data.tmp / "w-ref.mcap"), "1")

    def ref_r() -> float:
        return rust_seconds(exe, "read", str(path), "1")

    w, rw, r, rr = alternate([write, ref_w, read, ref_r], repeat)
    what = f"Scimeca exp1, {len(trials)} trials: floor of any Python path"
    return [
        row("1 write", f"{what} (trial records' JSON)", w, rw, "Rust mcap+prost", "<= 2x",
            w <= 2 * rw),
        row("2 read", f"{what} (JSON parse + Trial objects)", r, rr, "Rust mcap+prost",
            "<= 2x", r <= 2 * rr),
    ]  # fmt: skip


def _plain_mcap_writer(src: Path, dst: Path) -> Callable[[], float]:
    """The mcap library's Writer writing the same, already serialised, messages."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as f:
        msgs = [
            (s, c, m.log_time, m.publish_time, m.data, m.sequence)
            for s, c, m in make_reader(f).iter_messages()
        ]

    def run() -> float:
        t = time.process_time()
        with open(dst, "wb") as fh:
            w = Writer(fh, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
            w.start()
            ids: dict[int, int] = {}
            sids: dict[int, int] = {}
            for s, c, log, pub, payload, seq in msgs:
                if c.id not in ids:
                    if s is not None and s.id not in sids:
                        sids[s.id] = w.register_schema(s.name, s.encoding, s.data)
                    ids[c.id] = w.register_channel(
                        c.topic, c.message_encoding, sids.get(s.id, 0) if s else 0
                    )
                w.add_message(ids[c.id], log_time=log, publish_time=pub, data=payload, sequence=seq)
            w.finish()
        return time.process_time() - t

    return run


def t_read(data: Data, repeat: int) -> list[dict[str, Any]]:
    from tacticli.store import read_trials
    from tacticli.store.cache import read_cached

    exe = rust_ref()
    rows = []
    for name, path in data.files:

        def ours(path: Path = path) -> float:
            return cpu(lambda: read_trials(path))

        def cli(path: Path = path) -> float:  # what encode/evaluate do on a file never read
            fresh = Path(tempfile.mkdtemp(dir=data.tmp))
            try:
                return cpu(lambda: read_cached(path, cache_root=fresh))
            finally:
                shutil.rmtree(fresh, ignore_errors=True)

        if exe is None:
            from mcap.reader import make_reader

            def ref(path: Path = path) -> float:
                t = time.process_time()
                with open(path, "rb") as f:
                    for _ in make_reader(f).iter_messages():
                        pass
                return time.process_time() - t

            o, r = alternate([ours, ref], repeat)
            rows.append(
                row(
                    "2 read",
                    f"{name}: cold decode, CPU",
                    o,
                    r,
                    "Python mcap reader, no decode",
                    "(no cargo)",
                    True,
                )
            )
            continue

        def ref(path: Path = path) -> float:
            return rust_seconds(exe, "read", str(path), "1")

        o, c, r = alternate([ours, cli, ref], repeat)
        rows.append(
            row(
                "2 read",
                f"{name}: cold decode (read_trials), CRCs checked, CPU",
                o,
                r,
                "Rust mcap+prost",
                "<= 2x",
                o <= 2 * r,
            )
        )
        rows.append(
            row(
                "2 read",
                f"{name}: first read_cached (decode + hash + cache write), CPU",
                c,
                r,
                "Rust mcap+prost",
                "<= 2x",
                c <= 2 * r,
            )
        )
    return rows


def t_csv(data: Data, repeat: int, files: int = 1000) -> list[dict[str, Any]]:
    """Issue 12's CSV target: `import csv` of 1,000 BioTac logs of 800 rows, CPU, beside
    pyarrow.csv.read_csv of the same files (benchmarks/bench_csv.py has the breakdown)."""
    import pyarrow.csv as pacsv
    from bench_csv import LABELS, NAMES, write_files

    from tacticli.importers.csv import import_csv

    root = data.tmp / "csv"
    paths = write_files(root, files, 800)
    pattern = str(root / "*" / "*_bio.csv")
    opts = pacsv.ReadOptions(column_names=[*NAMES, "trailing"], skip_rows=1, use_threads=False)

    def ref() -> float:
        return cpu(lambda: [pacsv.read_csv(p, read_options=opts) for p in paths])

    def ours() -> float:
        out = data.tmp / "csv.mcap"
        return cpu(lambda: import_csv(pattern, out, sensor="biotac", labels=LABELS))

    ref()  # page cache and pyarrow's first call
    o, r = alternate([ours, ref], repeat)
    return [
        row(
            "12 csv",
            f"import csv, {files} files x 800 rows, CPU",
            o,
            r,
            "pyarrow.csv.read_csv",
            "< 10 s",
            o < 10.0,
        )
    ]


def t_cache(data: Data, repeat: int) -> list[dict[str, Any]]:
    """`encode`/`evaluate`'s reading step (cli.encode.load_input): first run vs second, CPU
    (wall time moved 3x with the load of the shared machine)."""
    from tacticli.cli.encode import load_input

    rows = []
    for name, path in data.files:
        firsts, seconds = [], []
        for i in range(repeat):
            os.environ["TACTICLI_CACHE"] = str(data.tmp / f"cache-{name}-{i}")
            firsts.append(cpu(lambda p=path: load_input(str(p), {})))
            seconds.append(cpu(lambda p=path: load_input(str(p), {})))
        f, s = statistics.median(firsts), statistics.median(seconds)
        rows.append(
            row(
                "3 cache",
                f"{name}: second read (CLI path), CPU",
                s,
                f,
                "first read",
                ">= 10x faster",
                f >= 10 * s,
                faster=True,
            )
        )
    return rows


def _fit_table(path: Path, pairs: int, classes: int = 8, per_class: int = 10) -> None:
    from tacticli.features import FeatureTable, write_table

    rng = np.random.default_rng(0)
    n = pairs * classes * per_class
    pair = np.repeat(np.arange(pairs), classes * per_class)
    cls = np.tile(np.repeat(np.arange(classes), per_class), pairs)
    write_table(
        FeatureTable(
            trial_id=[f"t{i}" for i in range(n)],
            object=[f"o{c}" for c in cls],
            movement=[f"a{p // 3}" for p in pair],
            morphology=[f"{p % 3}mm" for p in pair],
            X=rng.normal(size=(n, 2)) + 0.3 * cls[:, None],
            labels={"texture": [f"c{c}" for c in cls]},
            duration_s=np.full(n, 2.0),
        ),
        path,
    )


def t_fit(data: Data, repeat: int) -> list[dict[str, Any]]:
    small, big = data.tmp / "fit27.parquet", data.tmp / "fit2700.parquet"
    _fit_table(small, 27)
    _fit_table(big, 2700)
    e = env()
    out = str(data.tmp / "b.json")
    walls: dict[Path, list[float]] = {small: [], big: []}

    def run(table: Path) -> Callable[[], float]:
        def once() -> float:
            t = time.perf_counter()
            cpu = cpu_of(tacticli("fit", str(table), "--task", "texture", "-o", out), env=e)
            walls[table].append(time.perf_counter() - t)
            return cpu

        return once

    s, b = alternate([run(small), run(big)], repeat)
    bw, sw = statistics.median(walls[big]), statistics.median(walls[small])
    return [
        row(
            "4 fit",
            "2,700 pairs x 8 classes (216k rows), CLI CPU",
            b,
            2.0,
            "goal",
            "< 2 s",
            b < 2.0,
        ),
        row(
            "4 fit",
            "the same, CLI wall (machine load inflates it)",
            bw,
            2.0,
            "goal",
            "< 2 s",
            bw < 2.0,
        ),
        row("4 fit", "27 -> 2,700 pairs, CLI CPU", b, s, "27 pairs", "<= 120x", b <= 120 * s),
        row("4 fit", "27 -> 2,700 pairs, CLI wall", bw, sw, "27 pairs", "<= 120x", bw <= 120 * sw),
    ]


def t_replay(data: Data, repeat: int) -> list[dict[str, Any]]:
    """Target 5, measured by bench_replay.py: partial_fit against a plain numpy update of the
    same statistics, and ``replay coopt`` (50 runs) against the code before the replay work."""
    from bench_replay import REPLAY_REF, coopt_vs_reference, partial_fit_vs_plain

    from tacticli.encode.pca import PairPCA
    from tacticli.store import read_trials

    table = PairPCA().fit_transform(read_trials(data.sci))
    pf = partial_fit_vs_plain(table)  # its own alternations: 25 x 20 calls, fastest of each
    co = coopt_vs_reference(table, runs=50)
    return [
        row(
            "5 replay",
            f"partial_fit, {pf['rows']} rows of one pair in 2-D",
            pf["ours_s"] * 1e6,
            pf["ref_s"] * 1e6,
            "plain numpy update",
            "<= 1.5x",
            pf["ratio"] <= 1.5,
            unit="us",
        ),
        row(
            "5 replay",
            f"replay coopt texture, 50 runs, CLI CPU (identical: {co['identical']})",
            co["ours_s"],
            co["ref_s"],
            f"code of {REPLAY_REF}",
            ">= 3x faster, identical",
            co["speedup"] >= 3 and co["identical"],
            faster=True,
        ),
    ]


def t_startup(data: Data, repeat: int) -> list[dict[str, Any]]:
    e = env(TACTICLI_CACHE=str(data.tmp / "startup-cache"))
    floor = lambda: cpu_of([sys.executable, "-c", "import numpy, click"], env=e)  # noqa: E731
    rows = []
    for args in (("encode", "pca", "--help"), ("rank", "--help")):
        o, f = alternate([lambda a=args: cpu_of(tacticli(*a), env=e), floor], repeat)
        rows.append(
            row(
                "6 start-up",
                f"tacticli {' '.join(args)}, CPU",
                o,
                f,
                "python -c 'import numpy, click'",
                "< 0.2 s",
                o < 0.2,
            )
        )
    rows.append(startup_share(data, e, repeat))
    return rows


def imported_modules(cmd: list[str], env: dict[str, str]) -> list[str]:
    """The modules ``cmd`` (a ``python -m tacticli ...`` command) imports at the top level, in
    order, from ``python -X importtime``: lazy imports inside functions count too."""
    err = subprocess.run(
        [cmd[0], "-X", "importtime", *cmd[1:]], env=env, capture_output=True, text=True, check=True
    ).stderr
    return [m.group(1) for m in re.finditer(r"import time:\s+\d+ \|\s+\d+ \| (\S+)", err)]


def startup_share(data: Data, e: dict[str, str], repeat: int) -> dict[str, Any]:
    """CPU share of `encode pca` on Scimeca spent starting up: the CPU of a process that only
    starts Python and imports what the command imports, over the CPU of the command (second
    run: the decoded trials come from the cache, as they do for a user's second command)."""
    cmd = tacticli("encode", "pca", str(data.sci), "-o", str(data.tmp / "startup.parquet"))
    subprocess.run(cmd, env=e, check=True, capture_output=True)  # fills the cache
    mods = imported_modules(cmd, e)
    code = (
        "import importlib\n"
        f"for m in {mods!r}:\n"
        "    try:\n        importlib.import_module(m)\n"
        "    except Exception:\n        pass\n"
    )
    run, imp = alternate(
        [lambda: cpu_of(cmd, env=e), lambda: cpu_of([sys.executable, "-c", code], env=e)],
        repeat,
    )
    heavy = [m for m in ("sklearn", "scipy", "pandas", "rerun") if m in mods]
    return row(
        "6 start-up",
        f"encode pca Scimeca (cached): CPU importing ({imp:.2f} of {run:.2f} s; "
        f"imports {', '.join(heavy) or 'no sklearn/scipy/pandas'})",
        imp / run * 100,
        25.0,
        "goal",
        "< 25 %",
        imp / run < 0.25,
        unit="%",
    )


def t_rrd(data: Data, repeat: int) -> list[dict[str, Any]]:
    """`info --rrd` against `info` (second runs: the trials come from the cache). Any `--rrd`
    imports rerun (pandas no longer: tacticli.viz._pandas): that import alone is shown beside
    the ratio, with the ratio it leaves as the floor, the part no logging code can remove."""
    e = env(TACTICLI_CACHE=str(data.tmp / "rrd-cache"))
    rows = []
    rrd = data.tmp / "info.rrd"
    imports = [sys.executable, "-c", "import rerun"]
    bare = [sys.executable, "-c", "pass"]
    for name, path in data.files:
        subprocess.run(tacticli("info", str(path), "--rrd", str(rrd)), env=e, capture_output=True)
        w, p, i, b = alternate(
            [
                lambda p=path: cpu_of(tacticli("info", str(p), "--rrd", str(rrd)), env=e),
                lambda p=path: cpu_of(tacticli("info", str(p)), env=e),
                lambda: cpu_of(imports, env=e),
                lambda: cpu_of(bare, env=e),
            ],
            repeat,
        )
        size, src = rrd.stat().st_size / 1e6, path.stat().st_size / 1e6
        rows.append(
            row(
                "7 rrd",
                f"{name}: info --rrd size",
                size,
                src,
                "its MCAP",
                "<= 2x",
                size <= 2 * src,
                unit="MB",
            )
        )
        floor = (p + i - b) / p
        what = f"{name}: info --rrd CPU (importing rerun alone: {i - b:.2f} s, floor {floor:.2f}x)"
        rows.append(row("7 rrd", what, w, p, "info", "<= 1.2x", w <= 1.2 * p))
    return rows


TARGETS = {
    "write": t_write,
    "read": t_read,
    "csv": t_csv,
    "cache": t_cache,
    "floor": t_floor,
    "fit": t_fit,
    "replay": t_replay,
    "startup": t_startup,
    "rrd": t_rrd,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--only", default=",".join(TARGETS), help="comma-separated: " + ",".join(TARGETS)
    )
    ap.add_argument("--repeat", type=int, default=3, help="alternated runs per figure")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="tacticli-bench-"))
    os.environ["TACTICLI_CACHE"] = str(tmp / "cache")
    try:
        data = Data(tmp)
        rows: list[dict[str, Any]] = []
        for name in args.only.split(","):
            fn = TARGETS[name.strip()]
            print(f"measuring {name} ...", file=sys.stderr)
            rows += fn(data, args.repeat)
        print_table("Issue 14 targets (medians of alternated runs)", rows)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
