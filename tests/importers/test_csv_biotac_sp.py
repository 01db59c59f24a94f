"""BioTac SP CSV logs as published: electrodes only (ff_e1..ff_e24), no time column."""

from __future__ import annotations

import numpy as np

from tacticli.store import read_trials
from tests.importers.test_csv import write_csv


def _sp_columns(rng, n, fingers=("ff", "mf")):
    return {f"{f}_e{i}": rng.integers(0, 4096, n) for f in fingers for i in range(1, 25)}


def test_electrodes_only_biotac_sp_set_imports_every_value(tmp_path, run):
    rng = np.random.default_rng(4)
    written = {}
    for movement in ("press", "slide"):
        for obj in ("mug", "cup"):
            for trial in (1, 2):
                cols = _sp_columns(rng, 50)
                write_csv(tmp_path / "sp" / movement / f"{obj}{trial}.csv", cols)
                written[(movement, obj, str(trial))] = cols
    out = tmp_path / "sp.mcap"
    r = run(
        "import", "csv", str(tmp_path / "sp" / "*" / "*.csv"), "--sensor", "biotac-sp",
        "--rate-hz", "100", "--labels", "{movement}/{object}{trial:d}.csv", "-o", out,
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    trials = read_trials(out)
    assert len(trials) == 8
    for t in trials:
        cols = written[(t.movement.id, t.object, t.trial_id.rsplit("/", 1)[-1][len(t.object) :])]
        assert t.sensor == "biotac-sp" and sorted(t.streams) == ["biotac/F0", "biotac/F1"]
        for k, finger in enumerate(("ff", "mf")):
            s = t.streams[f"biotac/F{k}"]
            assert list(s.fields) == ["electrodes"]  # nothing invented for absent channels
            expected = np.stack([cols[f"{finger}_e{i}"] for i in range(1, 25)], axis=1)
            np.testing.assert_array_equal(s["electrodes"], expected)
            np.testing.assert_array_equal(np.diff(s.t_ns), 10_000_000)  # --rate-hz 100


def test_sp_prefix_errors_name_the_column(tmp_path, run):
    rng = np.random.default_rng(5)
    cols = {**_sp_columns(rng, 5, ("ff",)), "e1": rng.integers(0, 4096, 5)}
    write_csv(tmp_path / "mixed.csv", cols)
    r = run("import", "csv", str(tmp_path / "mixed.csv"), "--sensor", "biotac-sp",
            "--object", "x", "-o", tmp_path / "o.mcap")  # fmt: skip
    assert r.exit_code != 0 and "with and without a finger prefix" in r.output
    cols = {f"ff_e{i}": rng.integers(0, 4096, 5) for i in (1, 2, 4)}
    write_csv(tmp_path / "gap.csv", cols)
    r = run("import", "csv", str(tmp_path / "gap.csv"), "--sensor", "biotac-sp",
            "--object", "x", "-o", tmp_path / "o.mcap")  # fmt: skip
    assert r.exit_code != 0 and "missing [3]" in r.output and "Traceback" not in r.output
