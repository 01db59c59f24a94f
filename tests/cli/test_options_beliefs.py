"""Options of ``fit`` and ``rank`` that no other test passed (issue 19 part 4), each checked for
its effect against numpy on a small simulated table."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.beliefs import read_beliefs
from tacticli.cli.main import cli
from tacticli.features import FeatureTable, write_table


def _run(*args):
    res = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return res


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """One 3-D pair, two classes of 16 trials with unequal feature scales; the raw X per class."""
    rng = np.random.default_rng(0)
    rows = []
    for obj, cls in (("foam", "soft"), ("sponge", "soft"), ("steel", "hard"), ("wood", "hard")):
        for t in range(8):
            x = rng.normal(size=3) * [1.0, 2.0, 3.0] + (2.0 if cls == "hard" else 0.0)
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
    path = tmp_path_factory.mktemp("opts") / "t.csv"
    write_table(ft, path)
    y = np.asarray([r[2] for r in rows])
    return path, {c: ft.X[y == c] for c in ("hard", "soft")}


def _pooled_variances(by_class):
    m2 = sum((len(x) - 1) * np.cov(x, rowvar=False) for x in by_class.values())
    return np.diag(m2 / sum(len(x) - 1 for x in by_class.values()))


def test_fit_reg_adds_a_ridge_in_each_features_pooled_units(data, tmp_path):
    path, by_class = data
    out = tmp_path / "b.json"
    _run(
        "fit",
        path,
        "--task",
        "stiffness",
        "-o",
        out,
        "--covariance",
        "full",
        "--reg",
        "0.5",
        "--calibration",
        "none",
    )
    beliefs, _ = read_beliefs(out)
    var = _pooled_variances(by_class)
    for k, c in enumerate(beliefs.classes_):
        want = np.cov(by_class[c], rowvar=False) + 0.5 * np.diag(var)
        np.testing.assert_allclose(beliefs.covariance_of("press@none")[k], want, rtol=1e-9)


def test_fit_shrinkage_one_gives_the_scaled_identity_target(data, tmp_path):
    path, by_class = data
    out = tmp_path / "b.json"
    _run(
        "fit",
        path,
        "--task",
        "stiffness",
        "-o",
        out,
        "--covariance",
        "shrunk",
        "--shrinkage",
        "1",
        "--reg",
        "0",
        "--calibration",
        "none",
    )
    beliefs, _ = read_beliefs(out)
    var = _pooled_variances(by_class)
    for k, c in enumerate(beliefs.classes_):
        cov = np.cov(by_class[c], rowvar=False)
        mu = np.trace(cov / np.sqrt(np.outer(var, var))) / 3  # mean standardised variance
        np.testing.assert_allclose(
            beliefs.covariance_of("press@none")[k], mu * np.diag(var), rtol=1e-9, atol=1e-12
        )
    # and a fixed shrinkage of 0 leaves the sample covariance
    _run(
        "fit",
        path,
        "--task",
        "stiffness",
        "-o",
        out,
        "--covariance",
        "shrunk",
        "--shrinkage",
        "0",
        "--reg",
        "0",
        "--calibration",
        "none",
    )
    beliefs, _ = read_beliefs(out)
    for k, c in enumerate(beliefs.classes_):
        np.testing.assert_allclose(
            beliefs.covariance_of("press@none")[k], np.cov(by_class[c], rowvar=False), rtol=1e-9
        )


def test_fit_density_student_gives_heavier_tails_than_gaussian(data, tmp_path):
    path, _ = data
    g, s = tmp_path / "g.json", tmp_path / "s.json"
    common = ["--task", "stiffness", "--covariance", "diag", "--calibration", "none", "--json"]
    rg = json.loads(_run("fit", path, "-o", g, *common).output)
    rs = json.loads(_run("fit", path, "-o", s, *common, "--density", "student").output)
    assert rg["pairs"][0]["density"] == "diag"
    assert rs["pairs"][0]["density"] == "student-diag"
    bg, _ = read_beliefs(g)
    bs, _ = read_beliefs(s)
    far = np.full((1, 3), 40.0)  # far from both classes: a Student-t density decays polynomially
    assert (bs.log_likelihood(far, ["press@none"]) > bg.log_likelihood(far, ["press@none"])).all()


@pytest.fixture(scope="module")
def many_pairs(tmp_path_factory):
    """Beliefs over 4 one-dimensional pairs of decreasing separation."""
    rng = np.random.default_rng(1)
    rows = []
    for i, sep in enumerate((4.0, 2.0, 1.0, 0.2)):
        for cls in ("a", "b"):
            for t in range(10):
                rows.append(
                    (
                        f"p{i}-{cls}-{t}",
                        f"{cls}{t % 2}",
                        f"m{i}",
                        cls,
                        rng.normal() + (sep if cls == "b" else 0.0),
                    )
                )
    ft = FeatureTable(
        trial_id=[r[0] for r in rows],
        object=[r[1] for r in rows],
        movement=[r[2] for r in rows],
        morphology=["none"] * len(rows),
        X=np.asarray([[r[4]] for r in rows]),
        labels={"c": np.asarray([r[3] for r in rows])},
        session=["0"] * len(rows),
        duration_s=np.full(len(rows), 1.0),
    )
    tmp = tmp_path_factory.mktemp("rank")
    write_table(ft, tmp / "t.csv")
    _run("fit", tmp / "t.csv", "--task", "c", "-o", tmp / "b.json", "--covariance", "full")
    return tmp / "b.json"


def test_rank_top_keeps_the_best_n_in_order(many_pairs):
    full = json.loads(_run("rank", many_pairs, "--json").output)["ranking"]
    top = json.loads(_run("rank", many_pairs, "--top", "2", "--json").output)["ranking"]
    assert [r["pair"] for r in full][:2] == ["m0@none", "m1@none"]
    assert top == full[:2]
    table = _run("rank", many_pairs, "--top", "1").output
    assert "m0@none" in table and "m1@none" not in table


def test_rank_seed_sets_the_monte_carlo_draws(data, tmp_path):
    """3-D Gaussians: the information gain is a Monte Carlo estimate (quadrature is for <= 2-D)."""
    path, _ = data
    b = tmp_path / "b.json"
    _run("fit", path, "--task", "stiffness", "-o", b, "--covariance", "full")

    def gain(seed):
        out = _run("rank", b, "--info-samples", "50", "--seed", seed, "--json").output
        return json.loads(out)["ranking"][0]["info_gain"]

    assert gain(3) == gain(3)
    assert gain(3) != gain(4)
    assert abs(gain(3) - gain(4)) < 0.2  # two estimates of one quantity (at most ln 2 nats)
