"""``tacticli replay coopt|identify`` end to end with CliRunner."""

from __future__ import annotations

import csv
import json

import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from distributed import Client, LocalCluster

from tacticli.cli.main import cli
from tacticli.features import write_table
from tests.test_replay import coopt_table, xu_like


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    return {
        "coopt": write_table(
            coopt_table(n=4, pairs=("p0", "p1", "good")), d / "small.features.csv"
        ),
        "xu": write_table(xu_like(test_b=-3.0), d / "xu.features.parquet"),
        "dir": d,
    }


def invoke(*args: str):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_coopt_prints_the_summary_and_writes_results(tables):
    out = tables["dir"] / "coopt.json"
    res = invoke(
        "replay",
        "coopt",
        tables["coopt"],
        "--task",
        "kind",
        "--policy",
        "bayes",
        "--policy",
        "systematic",
        "--seeds",
        3,
        "--iterations",
        4,
        "-o",
        out,
    )
    assert res.exit_code == 0, res.output
    assert "best pair good@none (full-data accuracy 100.0%" in res.output
    lines = res.output.splitlines()
    header = next(line for line in lines if line.startswith("task") and "found best" in line)
    bayes = next(line for line in lines if line.startswith("kind") and " bayes " in line)
    assert bayes.index("1.0 [1.0, 1.0]") >= header.index("found best")  # aligned under its column
    assert "systematic/bayes" in res.output
    payload = json.loads(out.read_text())
    task = payload["tasks"][0]
    assert task["best_pairs"] == ["good@none"] and len(task["runs"]) == 6
    assert {r["policy"] for r in task["summary"]} == {"bayes", "systematic"}
    rows = pq.read_table(tables["dir"] / payload["table"]).to_pylist()
    assert len(rows) == 2 * 3 * 4
    assert (
        rows[0]["iteration"] == 1
        and rows[0]["policy"] == "bayes"
        and rows[0]["pair"] == "good@none"
    )


def test_coopt_json_and_csv_table_and_threads(tables):
    out = tables["dir"] / "c2.json"
    res = invoke(
        "replay",
        "coopt",
        tables["coopt"],
        "--task",
        "kind",
        "--policy",
        "random",
        "--seeds",
        2,
        "--iterations",
        3,
        "--jobs",
        2,
        "--backend",
        "threading",
        "-o",
        out,
        "--table-format",
        "csv",
        "--json",
    )
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["summary"][0]["policy"] == "random" and data["best_pairs"] == {
        "kind": ["good@none"]
    }
    with open(tables["dir"] / "c2.iterations.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 2 * 3


def test_identify_prints_both_arms_and_writes_presentations(tables):
    out = tables["dir"] / "xu.json"
    res = invoke(
        "replay",
        "identify",
        tables["xu"],
        "--policy",
        "bayes",
        "--policy",
        "fixed",
        "--train-session",
        1,
        "--correct-session",
        2,
        "--test-session",
        3,
        "--n-train",
        2,
        "--correct-presentations",
        3,
        "--test-presentations",
        2,
        "--seeds",
        2,
        "-o",
        out,
    )
    assert res.exit_code == 0, res.output
    rows = [line.split() for line in res.output.splitlines()]
    bayes = {r[1]: r for r in rows if r and r[0] == "bayes"}
    assert bayes["uncorrected"][3] == "50.0%" and bayes["corrected"][3] == "100.0%"
    payload = json.loads(out.read_text())
    assert payload["protocol"] == "identify" and payload["classes"] == ["A", "B"]
    pres = pq.read_table(tables["dir"] / "xu.presentations.parquet").to_pylist()
    assert {p["phase"] for p in pres} == {"correct", "test"} and all("movements" in p for p in pres)


def test_identify_on_a_dask_scheduler_address(tables):
    with (
        LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
        ) as lc,
        Client(lc, set_as_default=False),
    ):
        res = invoke(
            "replay",
            "identify",
            tables["xu"],
            "--policy",
            "bayes",
            "--train-session",
            1,
            "--test-session",
            3,
            "--n-train",
            2,
            "--test-presentations",
            1,
            "--seeds",
            2,
            "--backend",
            "dask",
            "--scheduler",
            lc.scheduler_address,
            "--json",
        )
    assert res.exit_code == 0, res.output
    (row,) = json.loads(res.stdout)["summary"]
    assert row["arm"] == "trained" and row["presentations"] == 2 * 2


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["coopt", "{coopt}", "--task", "colour"], "small.features.csv: colour: no task 'colour'"),
        (["coopt", "{dir}/missing.parquet", "--task", "kind"], "missing.parquet: no such file"),
        (
            [
                "coopt",
                "{coopt}",
                "--task",
                "kind",
                "--seeds",
                "1",
                "--iterations",
                "1",
                "-o",
                "{dir}/r.txt",
            ],
            "--output: expected a results file name ending in .json",
        ),
        (
            ["coopt", "{coopt}", "--task", "kind", "--iterations", "99"],
            "small.features.csv: iterations: at most 9 iterations",
        ),
        (
            ["identify", "{xu}", "--train-session", "1", "--test-session", "7"],
            "session: no trials of session '7'",
        ),
        (
            [
                "identify",
                "{xu}",
                "--train-session",
                "1",
                "--test-session",
                "3",
                "--scheduler",
                "tcp://x:1",
                "--backend",
                "loky",
            ],
            "needs --backend dask",
        ),
    ],
)
def test_bad_input_is_one_line_naming_file_and_field(tables, args, message):
    res = invoke("replay", *[a.format(**{k: str(v) for k, v in tables.items()}) for a in args])
    assert res.exit_code == 2, res.output
    assert res.stderr.strip().startswith("error:") and message in res.stderr
    assert "Traceback" not in res.output


def test_runs_counts_replays_and_the_old_seeds_name_still_works(tables):
    def runs(*opt):
        res = invoke(
            "replay", "coopt", tables["coopt"], "--task", "kind", "--iterations", 2, *opt, "--json"
        )
        assert res.exit_code == 0, res.output
        return json.loads(res.stdout)["summary"]

    new, old = runs("--runs", 2), runs("--seeds", 2)
    assert {r["seeds"] for r in new} == {2} and new == old  # two runs of each policy
