"""Options of ``replay coopt|identify|session`` checked for their effect (issue 19 part 4).

coopt: ``--sweep sorted`` (the systematic order is the pair ids'), ``--tolerance`` (every pair
within it of the best full-data accuracy), ``--covariance/--density`` (the full-data accuracy
is ``evaluate``'s under the same model), ``--keep-beliefs``, ``--scheduler`` (a dask cluster),
``--rrd/--connect/--spawn``. identify: ``--learn wrong`` and ``--half-life`` change the
corrected arm and leave the uncorrected one alone, ``--seed`` reproduces across ``--jobs``,
``--budget``, ``--no-uncorrected``, ``--table-format``, ``--task/--components`` on trials."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from distributed import Client, LocalCluster

from tacticli.features import write_table
from tests.test_replay import coopt_table, xu_like

from .conftest import invoke


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay-options")
    return {
        "coopt": write_table(coopt_table(n=4, pairs=("p0", "p1", "good")), d / "co.csv"),
        "xu": write_table(xu_like(test_b=-3.0), d / "xu.parquet"),
    }


def test_coopt_sweep_tolerance_keep_beliefs_model_and_rrd(tables, viz, tmp_path):
    out = tmp_path / "co.json"
    c = viz.run(
        "replay", "coopt", tables["coopt"], "--task", "kind", "--policy", "systematic",
        "--runs", "2", "--iterations", "3", "--sweep", "sorted", "--tolerance", "0.35",
        "--keep-beliefs", "--covariance", "diag", "--density", "student", "-o", out,
        "--table-format", "csv",
    )  # fmt: skip
    task = json.loads(out.read_text())["tasks"][0]
    assert (task["covariance"], task["density"]) == ("diag", "student")
    with open(tmp_path / "co.iterations.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for seed in {r["seed"] for r in rows}:  # sorted: the pair ids in order, every run
        assert [r["pair"] for r in rows if r["seed"] == seed] == sorted(task["pairs"])
    acc = task["full_accuracy"]
    acc = acc if isinstance(acc, dict) else dict(zip(task["pairs"], acc, strict=True))
    best = max(acc.values())
    assert sorted(task["best_pairs"]) == sorted(p for p, a in acc.items() if a >= best - 0.35)
    assert len(task["best_pairs"]) >= 2  # the tolerance made a difference here
    # the full-data accuracy is evaluate's under the same covariance and density
    ev = json.loads(
        invoke(
            "evaluate",
            tables["coopt"],
            "--task",
            "kind",
            "--covariance",
            "diag",
            "--density",
            "student",
            "--json",
        ).stdout
    )["tasks"][0]
    for p in ev["pairs"]:
        assert acc[p["pair"]] == pytest.approx(p["accuracy"], abs=1e-12)
    for run in task["runs"]:  # --keep-beliefs: the chosen pair's belief at every iteration
        assert [b["pair"] for b in run["beliefs"]] == sorted(task["pairs"])
        for b in run["beliefs"]:
            assert len(b["means"]) == len(task["classes"]) == len(b["covariances"])
    # the .rrd: the best accuracy so far, mean over runs, per iteration (as in the table)
    got = c["/replay/systematic/accuracy"].array("Scalars:scalars", "iteration")[:, 0]
    want = [
        np.mean([float(r["best_so_far"]) for r in rows if int(r["iteration"]) == i])
        for i in (1, 2, 3)
    ]
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_coopt_on_a_dask_scheduler_gives_the_local_result(tables):
    args = ["replay", "coopt", tables["coopt"], "--task", "kind", "--policy", "random",
            "--runs", "2", "--iterations", "2", "--json"]  # fmt: skip
    local = json.loads(invoke(*args).stdout)
    with (
        LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
        ) as lc,
        Client(lc, set_as_default=False),
    ):
        remote = json.loads(invoke(*args, "--scheduler", lc.scheduler_address).stdout)
    assert remote["summary"] == local["summary"]


def _posteriors(path, arm):
    with open(path, newline="") as fh:
        return [
            (r["seed"], r["index"], r["max_posterior"])
            for r in csv.DictReader(fh)
            if r["arm"] == arm and r["phase"] == "test"
        ]


def test_identify_learn_half_life_seed_jobs_budget_and_rrd(tables, viz, tmp_path):
    common = ["replay", "identify", tables["xu"], "--train-session", "1", "--correct-session",
              "2", "--test-session", "3", "--n-train", "2", "--policy", "bayes",
              "--test-presentations", "2", "--runs", "2", "--table-format", "csv"]  # fmt: skip

    def run(name, *extra, rrd=False):
        out = tmp_path / f"{name}.json"
        if rrd:
            viz.run(*common, "-o", out, *extra)
        else:
            invoke(*common, "-o", out, *extra)
        return json.loads(out.read_text()), tmp_path / f"{name}.presentations.csv"

    base, base_rows = run("base", "--seed", "3", rrd=True)
    assert {r["arm"] for r in base["summary"]} == {"corrected", "uncorrected"}
    for name, extra in (("wrong", ("--learn", "wrong")), ("forget", ("--half-life", "0.5"))):
        _, rows = run(name, "--seed", "3", *extra)
        # one training session has one weight, and nothing was learned before: same claims
        assert _posteriors(rows, "uncorrected") == _posteriors(base_rows, "uncorrected")
        assert _posteriors(rows, "corrected") != _posteriors(base_rows, "corrected"), name
    _, threads = run("threads", "--seed", "3", "--jobs", "2", "--backend", "threading")
    assert threads.read_text() == base_rows.read_text()
    _, other = run("other", "--seed", "4")
    assert _posteriors(other, "corrected") != _posteriors(base_rows, "corrected")
    tight, tight_rows = run("tight", "--seed", "3", "--budget", "1", "--no-uncorrected",
                            "--covariance", "full", "--density", "student")  # fmt: skip
    assert {r["arm"] for r in tight["summary"]} == {"corrected"}
    assert (tight["covariance"], tight["density"]) == ("full", "student")
    _, plain_rows = run("plain", "--seed", "3", "--budget", "1", "--no-uncorrected",
                        "--covariance", "full")  # fmt: skip
    # a Student-t predictive instead of the plug-in Gaussian: other posteriors, same draws
    assert _posteriors(plain_rows, "corrected") != _posteriors(tight_rows, "corrected")
    with open(tight_rows, newline="") as fh:
        n = [int(r["n_movements"]) for r in csv.DictReader(fh)]
    assert n and set(n) == {1}
    with open(base_rows, newline="") as fh:
        assert max(int(r["n_movements"]) for r in csv.DictReader(fh)) > 1


def test_identify_task_and_components_on_trials(cyskin_dir, viz, tmp_path):
    common = ["replay", "identify", cyskin_dir, "--encoder", "pca", "--task", "texture",
              "--folds", "2", "--runs", "1", "--test-presentations", "1",
              "--policy", "bayes"]  # fmt: skip
    one, two = tmp_path / "one.json", tmp_path / "two.json"
    c = viz.run(*common, "--components", "1", "-o", one, "--table-format", "csv")
    invoke(*common, "--components", "2", "-o", two, "--table-format", "csv")
    doc = json.loads(one.read_text())
    assert (doc["task"], doc["classes"]) == ("texture", ["rough", "smooth"])
    assert any(p.endswith("/posterior/rough") for p in c.paths())
    p1 = _posteriors(tmp_path / "one.presentations.csv", "trained")
    p2 = _posteriors(tmp_path / "two.presentations.csv", "trained")
    assert len(p1) == len(p2) > 0 and p1 != p2
