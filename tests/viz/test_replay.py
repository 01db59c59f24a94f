"""Replay curves, chosen pairs, rebuilt beliefs and identification posteriors in the .rrd."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tacticli.beliefs import PairBeliefs
from tacticli.features import FeatureTable
from tacticli.replay import replay_coopt
from tacticli.viz import Sink
from tacticli.viz.blueprints import entity
from tacticli.viz.readback import blueprint_views, read_rrd
from tacticli.viz.replay import accuracy_matrix, log_coopt, log_presentation


def coopt_table(seed: int = 0, per: int = 6) -> FeatureTable:
    """3 pairs x 4 objects (2 rough, 2 smooth) x ``per`` trials; pair a2 separates best."""
    rng = np.random.default_rng(seed)
    rows = []
    for p, sep in (("a0", 0.3), ("a1", 1.0), ("a2", 3.0)):
        for o, cls in (("r1", "rough"), ("r2", "rough"), ("s1", "smooth"), ("s2", "smooth")):
            mu = sep if cls == "rough" else -sep
            for _ in range(per):
                rows.append((p, o, cls, rng.normal([mu, 0.0], 1.0)))
    return FeatureTable(
        trial_id=[f"t{i}" for i in range(len(rows))],
        object=[r[1] for r in rows],
        movement=[r[0] for r in rows],
        morphology=["3mm"] * len(rows),
        X=np.stack([r[3] for r in rows]),
        labels={"texture": [r[2] for r in rows]},
    )


@pytest.fixture(scope="module")
def result():
    return replay_coopt(
        coopt_table(),
        "texture",
        policies=("bayes", "systematic"),
        n_seeds=3,
        iterations=8,
        covariance="full",  # the rebuilt beliefs are checked against a plain full-covariance fit
    )


@pytest.fixture(scope="module")
def contents(tmp_path_factory: pytest.TempPathFactory, result):
    out = tmp_path_factory.mktemp("replay") / "coopt.rrd"
    with Sink(out, command="coopt") as sink:
        curves = log_coopt(sink, result)
    return read_rrd(out), curves, out


def test_accuracy_curves_are_the_mean_over_seeds(result, contents) -> None:
    c, curves, path = contents
    for policy in result.policies:
        runs = result.runs_of(policy)
        # independent: a plain loop over the runs' best-so-far accuracies
        want = [np.mean([r.best_so_far[t] for r in runs]) for t in range(8)]
        ent = c[entity("replay", policy, "accuracy")]
        np.testing.assert_allclose(ent.array("Scalars:scalars", "iteration")[:, 0], want)
        assert ent.rows.column("iteration").to_pylist() == list(range(1, 9))
        np.testing.assert_allclose(curves[policy], want)
        lo = c[entity("replay", policy, "accuracy", "p10")].array("Scalars:scalars", "iteration")[
            :, 0
        ]
        hi = c[entity("replay", policy, "accuracy", "p90")].array("Scalars:scalars", "iteration")[
            :, 0
        ]
        assert np.all(lo <= np.asarray(want) + 1e-12) and np.all(np.asarray(want) <= hi + 1e-12)
    views = blueprint_views(path)
    assert ("TimeSeries", "replay: best-so-far held-out accuracy vs iteration") in views
    assert ("TextLog", "decisions") in views
    pair_views = [n for k, n in views if k == "2D" and n.split()[0] in result.data.pairs]
    assert len(pair_views) == len(result.data.pairs)  # beliefs per pair
    assert ("2D", "classes") in views  # and their legend


def test_chosen_pairs_and_decision_log(result, contents) -> None:
    c, _, _ = contents
    pairs = list(result.data.pairs)
    for policy in result.policies:
        run = next(r for r in result.runs_of(policy) if r.seed == 0)
        got = c[entity("replay", policy, "chosen")].array("Scalars:scalars", "iteration")[:, 0]
        np.testing.assert_array_equal(got, [pairs.index(p) for p in run.chosen])
        text = [
            t[0] for t in c[entity("replay", policy, "log")].values("TextLog:text", "iteration")
        ]
        assert len(text) == run.iterations
        assert all(f"chose {p}" in line for p, line in zip(run.chosen, text, strict=True))


def test_rebuilt_beliefs_match_a_fresh_fit_on_the_gathered_trials(result, contents) -> None:
    c, _, _ = contents
    run = next(r for r in result.runs_of("bayes") if r.seed == 0)
    d = result.data
    last = run.chosen[-1]
    p = d.pairs.index(last)
    gathered = np.concatenate(
        [
            run.initial_rows[p],
            *[rows for q, rows in zip(run.chosen, run.drawn, strict=True) if q == last],
        ]
    )
    fresh = PairBeliefs(classes=list(d.classes)).fit(
        d.X[gathered], d.y[gathered], [last] * len(gathered)
    )
    means = c[entity("beliefs", last, "means")]
    final = np.asarray(means.values("Points2D:positions", "iteration")[-1])
    np.testing.assert_allclose(final, fresh.mean(last), rtol=1e-5, atol=1e-6)
    pts = c[entity("encode", last, "points")]
    assert len(pts.values("Points2D:positions", "iteration")[-1]) == len(gathered)
    # iteration 0 holds every pair's initial belief
    for q in d.pairs:
        assert c[entity("beliefs", q, "ellipses")].rows.column("iteration").to_pylist()[0] == 0
    # the chosen pair of the last iteration is drawn thicker than at iteration 0
    radii = c[entity("beliefs", last, "ellipses")].values("LineStrips2D:radii", "iteration")
    assert abs(radii[-1][0]) > abs(radii[0][0])


def test_accuracy_matrix_pads_short_runs(result) -> None:
    runs = list(result.runs_of("bayes"))
    A = accuracy_matrix(runs)
    assert A.shape == (3, 8) and np.isfinite(A).all()
    # a run that stopped early (every pair exhausted) is padded with NaN, never with zeros
    short = replace(
        runs[1],
        chosen=runs[1].chosen[:5],
        accuracy=runs[1].accuracy[:5],
        best_so_far=runs[1].best_so_far[:5],
    )
    B = accuracy_matrix([runs[0], short, runs[2]])
    assert B.shape == (3, 8)
    np.testing.assert_array_equal(B[1, :5], runs[1].best_so_far[:5])
    assert np.isnan(B[1, 5:]).all() and np.isfinite(np.delete(B, 1, axis=0)).all()
    np.testing.assert_array_equal(B[[0, 2]], A[[0, 2]])


def test_identification_posteriors(tmp_path: Path) -> None:
    classes = ["cork", "foam", "steel"]
    post = np.array([[1 / 3] * 3, [0.2, 0.5, 0.3], [0.05, 0.9, 0.05], [0.01, 0.985, 0.005]])
    out = tmp_path / "id.rrd"
    with Sink(out, command="identify") as sink:
        log_presentation(
            sink,
            "0",
            post,
            classes,
            movements=["press", "slide", "hold"],
            truth="foam",
            claim="foam",
        )
    c = read_rrd(out)
    for k, obj in enumerate(classes):
        ent = c[entity("identify", "0", "posterior", obj)]
        np.testing.assert_allclose(ent.array("Scalars:scalars", "movement")[:, 0], post[:, k])
        assert ent.rows.column("movement").to_pylist() == [0, 1, 2, 3]
    log = [t[0] for t in c["/identify/log"].values("TextLog:text", "movement")]
    assert len(log) == 3 and log[-1].endswith("claims foam, truth foam")


def test_several_tasks_get_their_own_roots(tmp_path: Path, result) -> None:
    from tacticli.viz.replay import log_coopt_results

    other = replay_coopt(
        coopt_table(seed=1), "texture", policies=("random",), n_seeds=2, iterations=4
    )
    out = tmp_path / "two.rrd"
    with Sink(out, command="coopt") as sink:
        log_coopt_results(sink, [result, other])
    c = read_rrd(out)
    assert entity("replay", "texture", "bayes", "accuracy") in c
    assert entity("replay", "texture", "random", "accuracy") in c
    assert entity("replay", "bayes", "accuracy") not in c


def test_replayed_identification_logs_each_presentations_posterior_trajectory(
    tmp_path: Path,
) -> None:
    """The worked-out table of tests/test_replay.py: each movement at log LR 1 moves the
    posterior to e^s / (1 + e^s); the replay records it and the viewer file holds it."""
    from tacticli.replay import replay_identify
    from tacticli.viz.replay import log_identify

    from ..test_replay import xu_like

    res = replay_identify(
        xu_like(), policies=["fixed"], n_seeds=1, train_session="1", test_session="3",
        n_train=2, test_presentations=1, compare_uncorrected=False,
    )  # fmt: skip
    run = res.runs[0]
    p = next(p for p in run.presentations if p.object == "A" and p.phase == "test")
    post = np.asarray(p.posteriors)
    assert post.shape == (len(p.movements) + 1, 2)
    np.testing.assert_allclose(post.sum(axis=1), 1.0)
    np.testing.assert_allclose(post[0], 0.5)
    assert post[-1].max() == pytest.approx(p.max_posterior)
    out = tmp_path / "identify.rrd"
    with Sink(out, command="identify") as sink:
        names = log_identify(sink, res)
    c = read_rrd(out)
    name = names[[q for q in run.presentations].index(p)]
    for k, obj in enumerate(res.data.classes):
        ent = c[entity("identify", name, "posterior", str(obj))]
        np.testing.assert_allclose(ent.array("Scalars:scalars", "movement")[:, 0], post[:, k])


def test_replay_identify_rrd_has_the_reliability_diagram_of_its_presentations(
    tmp_path: Path,
) -> None:
    """`replay identify --rrd`: one reliability diagram per policy and arm beside the accuracy;
    its bins equal scikit-learn's calibration_curve of the validation presentations the same
    command wrote (final max posterior against claim right), and its summary carries the
    command's wrong-claim rate, ECE and Brier score."""
    import csv
    import json

    from click.testing import CliRunner
    from sklearn.calibration import calibration_curve

    from tacticli.cli.main import cli
    from tacticli.features import write_table

    from ..test_replay import table

    rng = np.random.default_rng(4)
    centres = {"o1": (0.0, 0.0), "o2": (1.2, 0.4), "o3": (0.6, 1.5)}
    rows = [
        (o, m, s, rng.normal(c[j], 1.0))
        for o, c in centres.items()
        for s, n in (("1", 6), ("2", 12))
        for j, m in enumerate(("m1", "m2"))
        for _ in range(n)
    ]
    src = write_table(table(rows, durations={"m1": 2.0, "m2": 3.0}), tmp_path / "t.parquet")
    rrd, out = tmp_path / "identify.rrd", tmp_path / "identify.json"
    res = CliRunner().invoke(
        cli,
        [str(a) for a in ("replay", "identify", src, "--train-session", 1, "--test-session", 2,
         "--policy", "bayes", "--policy", "random", "--seeds", 2, "--n-train", 4,
         "--test-presentations", 6, "--budget", 2, "--threshold", 0.8, "--table-format", "csv",
         "-o", out, "--rrd", rrd)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    summary = json.loads(out.read_text())["summary"]
    with open(tmp_path / "identify.presentations.csv", newline="") as fh:
        pres = [r for r in csv.DictReader(fh) if r["phase"] == "test"]
    c = read_rrd(rrd)
    assert len(summary) == 2  # one arm (no correction session) per policy
    for s in summary:
        mine = [r for r in pres if r["policy"] == s["policy"] and r["arm"] == s["arm"]]
        conf = np.array([float(r["max_posterior"]) for r in mine])
        right = np.array([r["correct"] == "True" for r in mine])
        acc, mean_conf = calibration_curve(right, conf, n_bins=10, strategy="uniform")
        counts = np.bincount(np.searchsorted(np.linspace(0, 1, 11)[1:-1], conf), minlength=10)
        root = entity("identify", "calibration", s["policy"], s["arm"])
        pts = np.asarray(c[f"{root}/bins"].static["Points2D:positions"], dtype=float)
        # positions are float32 in the file
        np.testing.assert_allclose(pts[:, 0], mean_conf, rtol=1e-6)
        np.testing.assert_allclose(pts[:, 1], acc, rtol=1e-6)
        labels = c[f"{root}/bins"].static["Points2D:labels"]
        assert labels == [f"{n} trials" for n in counts[counts > 0]]
        threshold = c[f"{root}/threshold"].static["LineStrips2D:strips"]
        np.testing.assert_allclose(np.asarray(threshold, dtype=float)[0][:, 0], 0.8, rtol=1e-7)
        text = c[f"{root}/summary"].static["TextDocument:text"][0]
        assert f"ECE {s['ece']:.4f}" in text and f"Brier {s['brier']:.4f}" in text
        assert s["confident"] > 0 and f"of {s['confident']}" in text
    views = {name for _, name in blueprint_views(rrd)}
    assert {f"{s['policy']} {s['arm']}: accuracy vs confidence" for s in summary} <= views
