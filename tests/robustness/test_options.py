"""Bounds and validation (issue 16 part 7): bad numbers in options, tables and beliefs give a
one-line error and a non-zero exit, never a traceback or a silently wrong result (CliRunner)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.features import FeatureTable, read_table, write_table


def _invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def _clean_error(res, *needles: str) -> str:
    """Non-zero exit, no traceback, one error line naming what was wrong."""
    out = res.output
    assert res.exit_code not in (0, None), out
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert "Traceback" not in out
    errors = [line for line in out.splitlines() if line.lower().startswith("error")]
    assert len(errors) == 1, out
    for n in needles:
        assert n in errors[0], out
    return errors[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A 2-class table (4 objects, 2 pairs, 6 trials each), variants of it, and its beliefs."""
    tmp = tmp_path_factory.mktemp("opts")
    rng = np.random.default_rng(0)
    rows = []
    for obj, cls in (("foam", "soft"), ("sponge", "soft"), ("steel", "hard"), ("wood", "hard")):
        for pair, d, sep in (("press", 1, 5.0), ("slide", 3, 0.3)):
            for t in range(6):
                x = np.full(3, np.nan)
                x[:d] = rng.normal(size=d) + (sep if cls == "hard" else 0.0)
                rows.append((f"{obj}-{pair}-{t}", obj, pair, cls, x, str(t % 2)))
    t = FeatureTable(
        trial_id=[r[0] for r in rows],
        object=[r[1] for r in rows],
        movement=[r[2] for r in rows],
        morphology=["none"] * len(rows),
        X=np.stack([r[4] for r in rows]),
        labels={"stiffness": np.asarray([r[3] for r in rows])},
        session=[r[5] for r in rows],
        duration_s=np.full(len(rows), 2.0),
    )
    paths = {"table": write_table(t, tmp / "t.csv")}
    X = t.X.copy()
    X[:, 0] *= 1e306  # moments (x², |x|⁴) overflow float64
    paths["huge"] = write_table(dataclasses.replace(t, X=X), tmp / "huge.csv")
    X = t.X.copy()
    X[:, 1] = np.where(np.isnan(X[:, 1]), np.nan, 1.0)  # one constant feature in 'slide'
    paths["constant"] = write_table(dataclasses.replace(t, X=X), tmp / "constant.csv")
    X = t.X.copy()
    X[:, 0] = np.where(np.isnan(X[:, 0]), np.nan, 1e200)  # every density underflows
    paths["far"] = write_table(dataclasses.replace(t, X=X), tmp / "far.csv")
    soft = np.asarray([r[3] == "soft" for r in rows])
    paths["one_class"] = write_table(t.subset(soft), tmp / "one.csv")
    first = np.asarray([r[0].endswith("-0") for r in rows])  # 2 trials per class and pair
    paths["two_per_class"] = write_table(t.subset(first), tmp / "two.csv")
    paths["beliefs"] = tmp / "b.json"
    assert (
        _invoke("fit", paths["table"], "--task", "stiffness", "-o", paths["beliefs"]).exit_code == 0
    )
    doc = json.loads(paths["beliefs"].read_text())
    entry = doc["beliefs"]["pairs"][1]
    entry["S2"] = (-np.abs(np.asarray(entry["S2"]))).tolist()  # a non-definite second moment
    paths["bad_beliefs"] = tmp / "bad.json"
    paths["bad_beliefs"].write_text(json.dumps(doc))
    return paths


# ------------------------------------------------------------------ numeric options
_IDENTIFY = ["replay", "identify", "{table}", "--train-session", "0", "--test-session", "1"]
_LIVE = ["explore", "identify", "/dev/null", "--beliefs", "{beliefs}", "-o", "{tmp}/s.mcap"]
_LIVE += ["--sensor", "cyskin"]
_COOPT = [*_LIVE[:1], "coopt", *_LIVE[2:], "--objects", "scimeca2020"]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["rank", "{beliefs}", "--seed", "-1", "--info-samples", "5"], "--seed"),
        (["rank", "{beliefs}", "--info-samples", "100000000"], "--info-samples"),
        (["rank", "{beliefs}", "--top", "0"], "--top"),
        (["replay", "coopt", "{table}", "--task", "stiffness", "--seed", "-1"], "--seed"),
        (
            ["replay", "coopt", "{table}", "--task", "stiffness", "--iterations", "0"],
            "--iterations",
        ),
        (
            ["replay", "coopt", "{table}", "--task", "stiffness", "--max-combinations", "-5"],
            "--max-combinations",
        ),
        (
            ["replay", "coopt", "{table}", "--task", "stiffness", "--info-samples", "100000000"],
            "--info-samples",
        ),
        (
            [*_IDENTIFY, "--info-samples", "100000000"],
            "--info-samples",
        ),
        (
            [*_IDENTIFY, "--threshold", "nan"],
            "--threshold",
        ),
        (["evaluate", "{table}", "--task", "stiffness", "--max-combinations", "0"], "--max"),
        (["evaluate", "{table}", "--task", "stiffness", "--seed", "-3"], "--seed"),
        (["fit", "{table}", "--task", "stiffness", "-o", "{tmp}/x.json", "--reg", "nan"], "--reg"),
        (["fit", "{table}", "--task", "stiffness", "-o", "{tmp}/x.json", "--reg", "inf"], "--reg"),
        ([*_LIVE, "--info-samples", "100000"], "--info-samples"),
        ([*_LIVE, "--timeout", "nan"], "--timeout"),
        ([*_LIVE, "--baud", "0"], "--baud"),
        ([*_COOPT, "--timeout", "0"], "--timeout"),
        ([*_COOPT, "--baud", "0"], "--baud"),
        (["acquire", "serial", "/dev/null", "-o", "{tmp}/a.mcap", "--baud", "-1"], "--baud"),
    ],
)
def test_out_of_range_options_are_usage_errors(files, tmp_path, args, needle):
    args = [a.format(tmp=tmp_path, **files) for a in args]
    res = _invoke(*args)
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and needle in res.output
    assert "range" in res.output or "finite" in res.output


def test_jobs_are_bounded_by_the_cores(files):
    import os

    res = _invoke(
        "replay", "coopt", files["table"], "--task", "stiffness", "--jobs", "10000", "--seeds", "1"
    )
    _clean_error(res, "jobs", f"{4 * (os.cpu_count() or 1)}")


def test_help_shows_the_upper_bounds():
    assert "0<=x<=10000" in _invoke("rank", "--help").output
    assert "1<=x<=10000" in _invoke("replay", "identify", "--help").output
    assert "N <= 10000" in _invoke("encode", "pca", "--help").output.replace("\n", " ")


def test_sampled_unknown_pair_is_an_error(files):
    _clean_error(_invoke("rank", files["beliefs"], "--sampled", "nope@none=3"), "nope@none")
    ok = _invoke("rank", files["beliefs"], "--sampled", "press@none=3", "--json")
    assert ok.exit_code == 0
    ranked = {r["pair"]: r for r in json.loads(ok.output)["ranking"]}
    assert ranked["press@none"]["n"] == 3 and ranked["slide@none"]["n"] == 1


# ------------------------------------------------------------------ tables and beliefs
def test_fit_refuses_moments_that_overflow(files, tmp_path):
    out = tmp_path / "h.json"
    line = _clean_error(_invoke("fit", files["huge"], "--task", "stiffness", "-o", out))
    assert "huge.csv" in line and "press@none" in line and "too large" in line
    assert not out.exists()


def test_fit_reg_zero_on_a_constant_feature(files, tmp_path):
    args = ["fit", files["constant"], "--task", "stiffness", "-o", tmp_path / "c.json"]
    line = _clean_error(_invoke(*args, "--reg", "0"), "constant.csv", "slide@none", "reg")
    assert "positive definite" in line
    assert _invoke(*args).exit_code == 0  # the default ridge keeps it definite


def test_fit_refuses_one_class_as_evaluate_does(files, tmp_path):
    out = tmp_path / "o.json"
    fit = _clean_error(_invoke("fit", files["one_class"], "--task", "stiffness", "-o", out))
    ev = _clean_error(_invoke("evaluate", files["one_class"], "--task", "stiffness"))
    for line in (fit, ev):
        assert "at least 2 classes" in line and "soft" in line
    assert not out.exists()


@pytest.mark.parametrize("command", ["rank", "classify"])
def test_non_definite_beliefs_are_one_line_errors(files, command):
    args = [command, files["bad_beliefs"]] + ([files["table"]] if command == "classify" else [])
    _clean_error(_invoke(*args), "bad.json", "slide@none", "positive definite")


def test_classify_never_prints_nan(files):
    ok = _invoke("classify", files["beliefs"], files["table"], "--json")
    assert ok.exit_code == 0
    rows = json.loads(ok.output)["rows"]
    assert all(np.isfinite(r["p"]) and np.isfinite(r["posterior"]).all() for r in rows)
    line = _clean_error(_invoke("classify", files["beliefs"], files["far"]), "far.csv")
    assert "too far from every class" in line and "nan" not in line.lower()


def test_two_trials_per_class(files, tmp_path):
    t = files["two_per_class"]
    assert len(read_table(t)) == 8
    _clean_error(_invoke("replay", "coopt", t, "--task", "stiffness", "--seeds", "1"), "2 trials")
    assert _invoke("fit", t, "--task", "stiffness", "-o", tmp_path / "two.json").exit_code == 0
    assert _invoke("evaluate", t, "--task", "stiffness").exit_code == 0


# ------------------------------------------------------------------ simulators and importers
@pytest.mark.parametrize(
    "option, value, needle",
    [("--Ax", "1e308", "amplitude"), ("--Az", "-60", "amplitude"), ("--wx", "1e9", "frequency")],
)
def test_simulator_parameters_are_range_checked(tmp_path, option, value, needle):
    out = tmp_path / "s.mcap"
    args = ["acquire", "sim", "cyskin", "-o", out, "--repeats", "1", "--morphologies", "0mm"]
    _clean_error(_invoke(*args, "--Ay", "0", f"{option}={value}"), option[2:], needle)
    assert not out.exists()


def test_simulator_objects_that_are_not_yaml(tmp_path):
    png = tmp_path / "x.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    for sensor in ("cyskin", "biotac"):
        res = _invoke("acquire", "sim", sensor, "-o", tmp_path / "s.mcap", "--objects", png)
        _clean_error(res, "x.png")


@pytest.fixture
def csv_logs(tmp_path):
    rng = np.random.default_rng(0)
    for i in range(2):
        lines = ["T0,T1,T2,T3,T4,T5,T6"]
        lines += [",".join(str(v) for v in rng.integers(0, 4000, 7)) for _ in range(20)]
        (tmp_path / f"t{i}.csv").write_text("\n".join(lines) + "\n")
    return tmp_path


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--stream", "cyskin/a/b"], "--stream"),
        (["--stream", "biotac/F0"], "--stream"),
        (["--delimiter", ";;"], "--delimiter"),
        (["--rate-hz", "nan"], "--rate-hz"),
    ],
)
def test_import_csv_names_and_delimiter(csv_logs, extra, needle):
    out = csv_logs / "c.mcap"
    args = ["import", "csv", str(csv_logs / "*.csv"), "-o", out, "--sensor", "cyskin"]
    args += ["--object", "cube", "--movement", "m", "--rate-hz", "100", "--columns", "taxels=T*"]
    _clean_error(_invoke(*args, *extra), needle)
    assert not out.exists()
    assert _invoke(*args, "--stream", "cyskin/1").exit_code == 0  # a valid name still imports


def test_encode_biotac_thermal_nan_is_rejected(tmp_path):
    rec = tmp_path / "bt.mcap"
    sim = ["acquire", "sim", "biotac", "-o", rec, "--trials", "1", "--sessions", "1"]
    assert _invoke(*sim, "--movements", "static").exit_code == 0
    for value in ("nan", "inf", "-1"):
        res = _invoke("encode", "biotac", rec, "-o", tmp_path / "f.csv", "--thermal-s", value)
        assert res.exit_code == 2 and "--thermal-s" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "f.csv").exists()
