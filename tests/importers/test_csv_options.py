"""``import csv --delimiter --time-unit --stream`` through the CLI (issue 19 part 4)."""

from __future__ import annotations

import numpy as np
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.store import read_trials


def _write(path, taxels, t, delimiter):
    lines = [delimiter.join(["t", *(f"taxel{i + 1}" for i in range(7))])]
    lines += [delimiter.join([str(ti), *map(str, row)]) for ti, row in zip(t, taxels, strict=True)]
    path.write_text("\n".join(lines) + "\n")


def _import(src, out, *extra):
    args = ["import", "csv", str(src), "--sensor", "cyskin", "--object", "foam"]
    args += ["--movement", "press", "-o", str(out), *extra]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    (trial,) = read_trials(out)
    return trial


def test_delimiter_time_unit_and_stream(tmp_path):
    rng = np.random.default_rng(4)
    taxels = rng.integers(-300, 60000, (5, 7))
    src = tmp_path / "foam.csv"
    # ':' is not among the guessed delimiters: without --delimiter the header is one column
    _write(src, taxels, [0, 10, 20, 30, 40], ":")
    res = CliRunner().invoke(cli, ["import", "csv", str(src), "--sensor", "cyskin",
                                   "-o", str(tmp_path / "x.mcap")])  # fmt: skip
    assert res.exit_code != 0
    trial = _import(src, tmp_path / "a.mcap", "--delimiter", ":", "--time-unit", "ms")
    s = trial.streams["cyskin/0"]
    assert np.array_equal(s["taxels"], taxels)
    assert np.array_equal(np.diff(s.t_ns), np.full(4, 10_000_000))  # 10 ms, not 10 s

    seconds = _import(src, tmp_path / "b.mcap", "--delimiter", ":")  # the default unit is s
    assert np.array_equal(np.diff(seconds.streams["cyskin/0"].t_ns), np.full(4, 10**10))

    named = _import(src, tmp_path / "c.mcap", "--delimiter", ":", "--stream", "cyskin/left")
    assert list(named.streams) == ["cyskin/left"]
    assert np.array_equal(named.streams["cyskin/left"]["taxels"], taxels)
