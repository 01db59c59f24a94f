"""The Python API: its docstring examples run, ``import tacticli`` stays light, and the
example notebook executes top to bottom on the simulated rig."""

from __future__ import annotations

import doctest
import subprocess
import sys
from pathlib import Path

import numpy as np

import tacticli
from tacticli import api

NOTEBOOK = Path(__file__).resolve().parent.parent / "examples" / "quickstart.ipynb"


def test_docstring_examples_run():
    res = doctest.testmod(api, optionflags=doctest.ELLIPSIS)
    assert res.attempted >= 20 and res.failed == 0


def test_every_name_is_documented_and_lazy():
    for name in tacticli.__all__:
        if name == "__version__":
            continue
        obj = getattr(tacticli, name)
        assert obj is getattr(api, name)
        assert (obj.__doc__ or "").strip(), name
    heavy = "('numpy', 'sklearn', 'tacticli.api')"
    code = f"import sys, tacticli; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"  # the shell's start-up pays nothing for the API


def test_to_pandas_names_every_column_by_pair_and_feature(tmp_path):
    d = tmp_path
    api.simulate("cyskin", d / "s.mcap", repeats=1, seed=0)
    table = api.encode_trials(d / "s.mcap", "pca")
    df = table.to_pandas()
    assert len(df) == len(table)
    for p in table.pairs:
        rows = (df["pair"] == p).to_numpy()
        block = df[[f"{p}:{n}" for n in table.names_for(p)]].to_numpy()
        np.testing.assert_array_equal(block[rows], table.X_for(p))
        assert np.isnan(block[~rows]).all()  # one column means one thing: empty elsewhere
    assert set(table.tasks) <= set(df.columns)


def test_example_notebook_runs(tmp_path):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")  # kept clean
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    last = nb.cells[-1].outputs[0]["data"]["text/plain"]
    assert "bayes" in last and "systematic" in last
