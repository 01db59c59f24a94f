"""Logging to Rerun imports no pandas, and pandas imported afterwards works as anywhere else."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tacticli.live.identify import DECISION_TOPIC
from tacticli.viz.live import DECISION_TOPIC as VIZ_DECISION_TOPIC

CODE = """
import math, sys
import numpy as np
from tacticli.store import read_trials
from tacticli.viz import Sink
from tacticli.viz.raw import log_trials

trials = read_trials(sys.argv[1])
with Sink(sys.argv[2], command="info") as sink:
    log_trials(sink, trials + read_trials(sys.argv[4]))  # CySkin heatmaps, BioTac PAC charts
    print("while logging:", "pandas" in sys.modules)
    import pandas as pd  # a user's own import, with the sink open

import pyarrow as pa
s = pd.Series([1.0, math.nan])
print("series nulls:", pa.array(s).null_count, pa.array(s, from_pandas=False).null_count)
df = pd.DataFrame({"a": [1.0, math.nan], "b": ["x", None]})
t = pa.table(df)
print("pandas metadata:", t.schema.pandas_metadata is not None, t.column("b").null_count)
print("round trip:", t.to_pandas().equals(df), pa.Table.from_pandas(df).equals(t))
print("sequence NA:", pa.array([pd.NA, 1.0], from_pandas=True).null_count)
with Sink(sys.argv[3], command="info") as sink:  # pandas loaded: nothing is deferred
    log_trials(sink, trials[:1])
print("pandas module:", type(pd.__loader__).__name__, pd.__spec__.loader is pd.__loader__)
"""


def test_rrd_logging_imports_no_pandas_and_pandas_after_it_is_whole(
    tmp_path: Path, cyskin_file: Path, biotac
) -> None:
    from tacticli.store import write_session

    write_session(tmp_path / "b.mcap", biotac)
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            CODE,
            str(cyskin_file),
            str(tmp_path / "a.rrd"),
            str(tmp_path / "b.rrd"),
            str(tmp_path / "b.mcap"),
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    assert out == [
        "while logging: False",
        # pyarrow's shim answered "no pandas" inside the block; re-armed, a Series is a Series
        "series nulls: 1 0",
        "pandas metadata: True 1",
        "round trip: True True",
        "sequence NA: 1",
        "pandas module: SourceFileLoader True",
    ]
    from tacticli.store import read_trials
    from tacticli.viz.readback import read_rrd

    n_all = len(read_trials(cyskin_file)) + len(biotac)
    for name, n in (("a.rrd", n_all), ("b.rrd", 1)):
        assert len(read_rrd(tmp_path / name)["/raw/trials"].rows) == n


def test_raw_logging_knows_the_live_loops_decision_topic() -> None:
    # viz.raw asks viz.live for it: importing the loop's module would import scikit-learn
    assert VIZ_DECISION_TOPIC == DECISION_TOPIC


CHECKS = """
import importlib.util, sys, threading
import pyarrow as pa
from tacticli.viz import _pandas

# another thread's import while the installing thread's check blocks pandas
block = _pandas._Block(threading.get_ident())
sys.meta_path.insert(0, block)
seen = []
th = threading.Thread(target=lambda: seen.append(block.find_spec("pandas") is None))
th.start(); th.join()
try:
    block.find_spec("pandas")
except ModuleNotFoundError:
    seen.append("blocked here")
sys.meta_path.remove(block)
print("other thread:", seen)

print("deferred:", _pandas.deferred())
print("available:", importlib.util.find_spec("pandas") is not None)  # loads nothing
import pandas as pd
print("series nulls:", pa.array(pd.Series([1.0, float("nan")])).null_count)
print("hooks left:", [type(f).__name__ for f in sys.meta_path if "_pandas" in type(f).__module__])
"""


def test_an_availability_check_before_the_import_leaves_pandas_whole() -> None:
    out = subprocess.run(
        [sys.executable, "-c", CHECKS], capture_output=True, text=True, check=True
    ).stdout.splitlines()
    assert out == [
        "other thread: [True, 'blocked here']",
        "deferred: True",
        "available: True",
        # the hook waited for the real import: a Series' NaN is a null, as without tacticli
        "series nulls: 1",
        "hooks left: []",
    ]


RACE = """
import threading
import pyarrow as pa
from tacticli.viz import _pandas

started = []
find_spec = _pandas._Block.find_spec


def check_under_way(self, name, path=None, target=None):
    if name == "pandas" and not started:  # another thread's first import of pandas, now
        started.append(threading.Thread(target=__import__, args=("pandas",)))
        started[0].start()
    return find_spec(self, name, path, target)


_pandas._Block.find_spec = check_under_way
print("deferred:", _pandas.deferred())
started[0].join()
import pandas as pd
print("series nulls:", pa.array(pd.Series([1.0, float("nan")])).null_count)
"""


def test_pandas_imported_by_another_thread_during_the_check_is_whole() -> None:
    out = subprocess.run(
        [sys.executable, "-c", RACE], capture_output=True, text=True, check=True, timeout=120
    ).stdout.splitlines()
    # the other thread's import went through, and the shim was re-armed after the check
    assert out == ["deferred: True", "series nulls: 1"]
