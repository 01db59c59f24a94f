"""Encodings, belief ellipses, confusion tensors and benefits in the .rrd."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tacticli.beliefs import PairBeliefs
from tacticli.explore import confusion_matrix, rank
from tacticli.features import FeatureTable
from tacticli.viz import Sink
from tacticli.viz.beliefs import (
    SIGMAS,
    ellipse,
    log_beliefs,
    log_encoding,
    log_ranking,
    ranking_markdown,
)
from tacticli.viz.blueprints import entity
from tacticli.viz.readback import read_rrd


def make_table(seed: int = 0, n: int = 8) -> FeatureTable:
    """Two 2-D pairs and one 1-D pair, three classes with different means and spreads."""
    rng = np.random.default_rng(seed)
    rows = []
    for pair, d in (("a0@0mm", 2), ("a1@3mm", 2), ("a2@5mm", 1)):
        for k, cls in enumerate(("hard", "medium", "soft")):
            X = rng.normal(loc=3.0 * k, scale=0.5 + k, size=(n, d))
            for x in X:
                rows.append((pair, cls, np.pad(x, (0, 2 - d), constant_values=np.nan)))
    pairs = [r[0] for r in rows]
    return FeatureTable(
        trial_id=[f"r{i}" for i in range(len(rows))],
        object=[f"{r[1]}-obj" for r in rows],
        movement=[p.split("@")[0] for p in pairs],
        morphology=[p.split("@")[1] for p in pairs],
        X=np.stack([r[2] for r in rows]),
        labels={"stiffness": [r[1] for r in rows]},
    )


@pytest.fixture(scope="module")
def table() -> FeatureTable:
    return make_table()


@pytest.fixture(scope="module")
def beliefs(table: FeatureTable) -> PairBeliefs:
    return PairBeliefs().fit(table.X, table.y_for("stiffness"), table.pair)


def _maha(points: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    diff = points - mean
    return np.einsum("ni,ij,nj->n", diff, np.linalg.inv(cov), diff)


@settings(max_examples=60, deadline=None)
@given(
    mx=st.floats(-50, 50),
    my=st.floats(-50, 50),
    a=st.floats(0.05, 20),
    b=st.floats(0.05, 20),
    angle=st.floats(0, np.pi),
    s=st.sampled_from([1.0, 2.0, 3.0]),
)
def test_ellipse_is_the_sigma_contour(mx, my, a, b, angle, s) -> None:
    R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    cov = R @ np.diag([a * a, b * b]) @ R.T
    pts = ellipse([mx, my], cov, s)
    assert np.allclose(pts[0], pts[-1])  # closed
    np.testing.assert_allclose(_maha(pts, np.array([mx, my]), cov), s * s, rtol=1e-6)
    np.testing.assert_allclose(
        pts[:-1].mean(axis=0), [mx, my], atol=1e-9 * (1 + abs(mx) + abs(my) + a + b)
    )
    # the area of the polygon approaches π s² √det Σ (shoelace formula)
    x, y = pts[:-1, 0], pts[:-1, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    np.testing.assert_allclose(area, np.pi * s * s * a * b, rtol=5e-3)


def test_ellipses_centres_and_shapes_are_the_beliefs(tmp_path: Path, beliefs: PairBeliefs) -> None:
    out = tmp_path / "b.rrd"
    with Sink(out, command="fit") as sink:
        log_beliefs(sink, beliefs)
    c = read_rrd(out)
    K = len(beliefs.classes_)
    for pair in ("a0@0mm", "a1@3mm"):
        mean, cov = beliefs.mean(pair), beliefs.covariance_of(pair)
        np.testing.assert_allclose(
            c[entity("beliefs", pair, "means")].static["Points2D:positions"], mean, rtol=1e-6
        )
        ell = c[entity("beliefs", pair, "ellipses")].static
        strips = [np.asarray(s) for s in ell["LineStrips2D:strips"]]
        ids = ell["LineStrips2D:class_ids"]
        assert len(strips) == 2 * K and ids == [k for k in range(K) for _ in SIGMAS]
        for j, (strip, k) in enumerate(zip(strips, ids, strict=True)):
            s = SIGMAS[j % 2]
            np.testing.assert_allclose(strip[:-1].mean(axis=0), mean[k], rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(_maha(strip, mean[k], cov[k]), s * s, rtol=1e-4)
    # 1-D pair: intervals mean ± sigma on the class's row
    pair = "a2@5mm"
    mean, cov = beliefs.mean(pair), beliefs.covariance_of(pair)
    strips = [
        np.asarray(s) for s in c[entity("beliefs", pair, "ellipses")].static["LineStrips2D:strips"]
    ]
    for j, strip in enumerate(strips):
        k, s = divmod(j, 2)
        sd = np.sqrt(cov[k, 0, 0])
        np.testing.assert_allclose(
            strip[:, 0], [mean[k, 0] - SIGMAS[s] * sd, mean[k, 0] + SIGMAS[s] * sd], rtol=1e-5
        )
    ctx = c["/beliefs"].static["AnnotationContext:context"][0]
    assert [e["class_description"]["info"]["label"] for e in ctx] == list(beliefs.classes_)
    assert [e["class_id"] for e in ctx] == [0, 1, 2]


def test_encoding_points_coloured_by_class(
    tmp_path: Path, table: FeatureTable, beliefs: PairBeliefs
) -> None:
    out = tmp_path / "e.rrd"
    with Sink(out, command="encode") as sink:
        counts = log_encoding(sink, table, "stiffness", classes=beliefs.classes_)
    c = read_rrd(out)
    classes = list(beliefs.classes_)
    for pair in ("a0@0mm", "a1@3mm"):
        ent = c[entity("encode", pair, "points")].static
        mask = table.rows(pair)
        np.testing.assert_allclose(ent["Points2D:positions"], table.X[mask][:, :2], rtol=1e-6)
        assert ent["Points2D:class_ids"] == [
            classes.index(v) for v in table.y_for("stiffness", pair)
        ]
        assert counts[pair] == mask.sum()


def test_ranking_bars_and_confusion_tensors(tmp_path: Path, beliefs: PairBeliefs) -> None:
    ranking = rank(beliefs)
    out = tmp_path / "r.rrd"
    with Sink(out, command="rank") as sink:
        log_ranking(sink, ranking, classes=beliefs.classes_, beliefs=beliefs)
    c = read_rrd(out)
    bars = c["/explore/benefit/bars"].static
    np.testing.assert_allclose(bars["value"], [r.b_biased for r in ranking])
    assert bars["value"] == sorted(bars["value"], reverse=True)
    # each bar is named by its pair and its value, in rank order
    names = c["/explore/benefit/names"].static["Points2D:labels"]
    assert bars["name"] == [r.pair for r in ranking]
    assert names == [f"{r.pair}  {r.b_biased:.4f}" for r in ranking]
    # bar lengths are proportional to the benefits
    strips = bars["LineStrips2D:strips"]
    lengths = np.array([s[1][0] - s[0][0] for s in strips])
    np.testing.assert_allclose(
        lengths / lengths.max(), np.array(bars["value"]) / max(bars["value"]), rtol=1e-6
    )
    classes = [str(k) for k in beliefs.classes_]
    assert entity("explore", "confusion", ranking[2].pair, "image") not in c  # the best two
    for r in ranking[:2]:
        m = c[entity("explore", "confusion", r.pair, "image")].static
        assert m["row"] == m["col"] == classes
        np.testing.assert_allclose(np.reshape(m["value"], (3, 3)), r.confusion)
        # and against the confusion computed straight from the belief's moments
        want = confusion_matrix(beliefs.mean(r.pair), beliefs.covariance_of(r.pair))
        np.testing.assert_allclose(np.reshape(m["value"], (3, 3)), want, rtol=1e-9)
        # the axes carry the class names
        rows = c[entity("explore", "confusion", r.pair, "rows")].static["Points2D:labels"]
        assert rows == classes
    doc = c["/explore/ranking"].static["TextDocument:text"][0]
    assert doc == ranking_markdown(ranking, list(beliefs.classes_))
    assert doc.splitlines()[2].startswith(f"| 1 | {ranking[0].pair} |")
    assert entity("beliefs", ranking[0].pair, "ellipses") in c


def test_iteration_timeline_and_highlight(tmp_path: Path, beliefs: PairBeliefs) -> None:
    out = tmp_path / "i.rrd"
    with Sink(out, command="replay") as sink:
        log_beliefs(sink, beliefs, iteration=0)
        log_beliefs(sink, beliefs, pairs=["a1@3mm"], iteration=1, highlight="a1@3mm")
    c = read_rrd(out)
    ent = c[entity("beliefs", "a1@3mm", "ellipses")]
    assert ent.rows.column("iteration").to_pylist() == [0, 1]
    radii = ent.values("LineStrips2D:radii", "iteration")
    assert abs(radii[1][0]) > abs(radii[0][0])  # thicker when chosen (ui points are negative)
    assert len(c[entity("beliefs", "a0@0mm", "ellipses")].rows) == 1


def test_fit_view_and_encoding_by_object(
    tmp_path: Path, table: FeatureTable, beliefs: PairBeliefs
) -> None:
    from tacticli.viz.beliefs import log_fit

    out = tmp_path / "fit.rrd"
    with Sink(out, command="fit") as sink:
        log_fit(sink, table, "stiffness", beliefs)
        log_encoding(sink, table, None, pairs=["a0@0mm"])  # no task: one colour per object
    c = read_rrd(out)
    ids = c[entity("encode", "a0@0mm", "points")].static["Points2D:class_ids"]
    objects = sorted(set(table.object[table.rows("a0@0mm")].tolist()))
    assert ids == [objects.index(o) for o in table.object[table.rows("a0@0mm")]]
    assert entity("beliefs", "a2@5mm", "ellipses") in c


def test_evaluate_logs_every_pairs_accuracy_best_first(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from tacticli.cli.main import cli
    from tacticli.encode import PairPCA
    from tacticli.evaluate import best_pair_accuracy
    from tacticli.features import write_table
    from tacticli.sim import simulate_cyskin, sinusoid_grid

    trials = list(
        simulate_cyskin(movements=sinusoid_grid(Ax=[2.5], Ay=[0.0]), morphologies=["0mm", "3mm"],
                        repeats=3, seed=2)
    )  # fmt: skip
    table = PairPCA().fit_transform(trials)
    src = tmp_path / "t.csv"
    write_table(table, src)
    out = tmp_path / "ev.rrd"
    res = CliRunner().invoke(cli, ["evaluate", str(src), "--task", "stiffness", "--rrd", str(out)])
    assert res.exit_code == 0, res.output
    expected = best_pair_accuracy(table, "stiffness")
    c = read_rrd(out)
    bars = c[entity("evaluate", "stiffness", "accuracy", "bars")].static
    np.testing.assert_allclose(bars["value"], [s.accuracy for s in expected.scores])
    assert bars["name"] == [s.pair for s in expected.scores]
    # the chance line sits at 1/K of the accuracy axis
    line = c[entity("evaluate", "stiffness", "accuracy", "reference")].static
    x = line["LineStrips2D:strips"][0][0][0]
    longest = max(s[1][0] for s in bars["LineStrips2D:strips"])
    np.testing.assert_allclose(x / longest, expected.chance / max(bars["value"]), rtol=1e-6)
    assert line["LineStrips2D:labels"] == [f"chance {expected.chance:.3f}"]
