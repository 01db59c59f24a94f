"""Options no other test passed on a command line (issue 19 part 4): ``evaluate --covariance
--max-combinations``, ``validate --json`` on a folder with one damaged file, ``--version``.
Each checks the option's effect, against numpy where there is a number."""

from __future__ import annotations

import itertools
import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

import tacticli
from tacticli.cli.main import cli
from tacticli.features import FeatureTable, write_table
from tacticli.store import write_session
from tests.store.conftest import make_trials


def _invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    """One 2-D pair, 2 classes x 2 objects x 8 trials, correlated features."""
    rng = np.random.default_rng(2)
    rows = []
    cov = np.array([[1.0, 0.9], [0.9, 1.0]])
    for obj, cls in (("foam", "soft"), ("sponge", "soft"), ("steel", "hard"), ("wood", "hard")):
        for t in range(8):
            x = rng.multivariate_normal([0.8, -0.8] if cls == "hard" else [0.0, 0.0], cov)
            rows.append((f"{obj}-{t}", obj, cls, x))
    ft = FeatureTable(
        trial_id=[r[0] for r in rows],
        object=[r[1] for r in rows],
        movement=["press"] * len(rows),
        morphology=["none"] * len(rows),
        X=np.stack([r[3] for r in rows]),
        labels={"stiffness": np.asarray([r[2] for r in rows])},
        session=["0"] * len(rows),
        duration_s=np.full(len(rows), 2.0),
    )
    path = tmp_path_factory.mktemp("eval") / "t.csv"
    write_table(ft, path)
    return path, ft


def _held_out_accuracy(ft, diag: bool) -> float:
    """Brute force: every (hard, soft) held-out pair of objects, Gaussian plug-in classifier."""
    y = ft.labels["stiffness"]
    obj = np.asarray(ft.object)
    hard, soft = sorted(set(obj[y == "hard"])), sorted(set(obj[y == "soft"]))
    accs = []
    for h, s in itertools.product(hard, soft):
        test = np.isin(obj, [h, s])
        scores = []
        for c in ("hard", "soft"):
            Xc = ft.X[~test & (y == c)]
            mu, C = Xc.mean(0), np.cov(Xc, rowvar=False)
            C = np.diag(np.diag(C)) if diag else C
            d = ft.X[test] - mu
            q = np.einsum("ni,ij,nj->n", d, np.linalg.inv(C), d)
            scores.append(-0.5 * (q + np.linalg.slogdet(C)[1]))
        pred = np.where(scores[0] > scores[1], "hard", "soft")
        accs.append(np.mean(pred == y[test]))
    return float(np.mean(accs))


def test_evaluate_covariance_chooses_the_class_covariance(table):
    path, ft = table
    got = {}
    for cov in ("full", "diag"):
        res = _invoke("evaluate", path, "--task", "stiffness", "--covariance", cov, "--json")
        assert res.exit_code == 0, res.output
        got[cov] = json.loads(res.stdout)["tasks"][0]["mean_accuracy"]
    assert got["full"] == pytest.approx(_held_out_accuracy(ft, diag=False), abs=1e-12)
    assert got["diag"] == pytest.approx(_held_out_accuracy(ft, diag=True), abs=1e-12)
    assert got["full"] != got["diag"]  # the correlation matters on this table


def test_evaluate_max_combinations_evaluates_a_seeded_subset(table):
    path, _ = table

    def run(*extra):
        res = _invoke(
            "evaluate", path, "--task", "stiffness", "--covariance", "full", "--json", *extra
        )
        assert res.exit_code == 0, res.output
        return json.loads(res.stdout)["tasks"][0]

    every = run()
    some = run("--max-combinations", "2", "--seed", "1")
    assert every["n_combinations"] == every["n_combinations_total"] == 4
    assert some["n_combinations"] == 2 and some["n_combinations_total"] == 4
    combos = [tuple(c) for c in some["combinations"]]
    assert len(set(combos)) == 2 and set(combos) <= {tuple(c) for c in every["combinations"]}
    assert run("--max-combinations", "2", "--seed", "1")["combinations"] == some["combinations"]


def test_validate_json_on_a_folder_with_one_damaged_file(tmp_path):
    good, bad = tmp_path / "a-good.mcap", tmp_path / "b-bad.mcap"
    write_session(good, make_trials(n=3, frames=50))
    write_session(bad, make_trials(n=3, frames=50, seed=1))
    data = bad.read_bytes()
    bad.write_bytes(data[: len(data) * 2 // 3])  # cut short, like a crash mid-write
    res = _invoke("validate", tmp_path, "--json")
    assert res.exit_code == 1, res.output
    reports = {r["path"].rsplit("/", 1)[-1]: r for r in json.loads(res.stdout)}
    assert set(reports) == {"a-good.mcap", "b-bad.mcap"}
    assert reports["a-good.mcap"]["intact"] and reports["a-good.mcap"]["trials_ok"] == 3
    assert not reports["b-bad.mcap"]["intact"] and not reports["b-bad.mcap"]["finished"]
    assert reports["b-bad.mcap"]["trials_ok"] < 3 and reports["b-bad.mcap"]["problems"]
    # the intact file alone validates
    shutil.move(bad, tmp_path.parent / "moved-away.mcap")
    res = _invoke("validate", tmp_path, "--json")
    assert res.exit_code == 0 and [r["intact"] for r in json.loads(res.stdout)] == [True]


def test_version_prints_the_package_version():
    res = _invoke("--version")
    assert res.exit_code == 0
    assert res.output.strip() == f"tacticli, version {tacticli.__version__}"
