"""Each command's file opens laid out: the blueprint in the .rrd has the views its results need,
on the timeline their data live on, with named axes and legends out of the way."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tacticli.beliefs import PairBeliefs
from tacticli.explore import rank
from tacticli.replay import replay_coopt
from tacticli.viz import Sink
from tacticli.viz.beliefs import log_encoding, log_ranking
from tacticli.viz.raw import log_trials
from tacticli.viz.readback import active_timeline, blueprint_views, read_rrd, view_parts
from tacticli.viz.replay import log_coopt

from .test_beliefs import make_table
from .test_replay import coopt_table


def _kinds(views: list[tuple[str, str]]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for kind, name in views:
        out.setdefault(kind, []).append(name)
    return out


def test_raw_blueprint_opens_on_sample_time_one_trial_at_a_time(
    tmp_path: Path, cyskin, biotac
) -> None:
    out = tmp_path / "raw.rrd"
    with Sink(out, command="info") as sink:
        log_trials(sink, [*cyskin, *biotac])
    assert active_timeline(out) == "sample_time"
    kinds = _kinds(blueprint_views(out))
    assert "cyskin/0 taxels [counts] vs time in trial" in kinds["TimeSeries"]
    assert {
        f"biotac/F0 {ch} [counts] vs time in trial" for ch in ("electrodes", "pdc", "tac", "tdc")
    } <= set(kinds["TimeSeries"])
    assert kinds["2D"] == ["cyskin/0 heatmap (taxel numbers)"]
    assert kinds["TextLog"] == ["trials"]
    # each plot shows a window around the cursor as wide as the longest trial's slot
    parts = view_parts(out)
    (window,) = parts["cyskin/0 taxels [counts] vs time in trial"]["VisibleTimeRanges:ranges"]
    assert window["timeline"] == "sample_time"
    longest = max(
        int(s.t_ns.max() - t.start_ns) for t in [*cyskin, *biotac] for s in t.streams.values()
    )
    assert window["range"]["end"] >= longest and window["range"]["start"] == -window["range"]["end"]
    # trials lie end to end on sample_time: no two trials overlap
    rows = read_rrd(out)["/raw/cyskin/0/taxels"].sorted("trial", "sample_time")
    trial = np.asarray(rows.column("trial").to_pylist())
    st = rows.column("sample_time").cast("int64").to_numpy()
    firsts = np.array([st[trial == i].min() for i in np.unique(trial)])
    lasts = np.array([st[trial == i].max() for i in np.unique(trial)])
    assert np.all(firsts[1:] > lasts[:-1]) and np.all(firsts % 1_000_000_000 == 0)


def test_rank_blueprint_names_bars_and_confusion_axes(tmp_path: Path) -> None:
    table = make_table()
    b = PairBeliefs().fit(table.X, table.y_for("stiffness"), table.pair)
    ranking = rank(b)
    out = tmp_path / "rank.rrd"
    with Sink(out, command="rank") as sink:
        log_encoding(sink, table, "stiffness", classes=b.classes_)
        log_ranking(sink, ranking, classes=b.classes_, beliefs=b)
    assert active_timeline(out) is None  # static results: the time panel stays collapsed
    kinds = _kinds(blueprint_views(out))
    assert "biased benefit per pair, best first" in kinds["2D"]
    assert sorted(n for n in kinds["2D"] if n.startswith("confusion")) == sorted(
        f"confusion {r.pair} (Bhattacharyya)" for r in ranking[:2]
    )
    # one belief view per pair, its axes named (PCA-free table: f0, f1); the class legend
    pair_views = [n for n in kinds["2D"] if n.split()[0] in {r.pair for r in ranking}]
    assert len(pair_views) == len(ranking)
    assert "a0@0mm  (x: f0, y: f1 down)" in pair_views
    assert "classes" in kinds["2D"]
    assert kinds["TextDocument"] == ["ranking"]
    # the ranking tab comes first, the beliefs second
    parts = view_parts(out)
    assert parts["classes"]["ViewBlueprint:space_origin"] == ["/beliefs/legend"]


def test_replay_blueprint_opens_on_iteration_even_beside_raw_signals(
    tmp_path: Path, cyskin
) -> None:
    res = replay_coopt(
        coopt_table(), "texture", policies=("bayes", "systematic"), n_seeds=2, iterations=4
    )
    out = tmp_path / "study.rrd"
    with Sink(out, command="run") as sink:  # as a recipe: raw signals, then the replay
        log_trials(sink, cyskin)
        log_coopt(sink, res, show_beliefs=False)
    assert active_timeline(out) == "iteration"
    parts = view_parts(out)
    acc = parts["replay: best-so-far held-out accuracy vs iteration"]
    assert acc["PlotLegend:corner"] == [4]  # RightBottom: under the rising curves
    assert acc["ScalarAxis:range"] == [[0.0, 1.0]]
    c = read_rrd(out)
    chance = c["/replay/chance"].array("Scalars:scalars", "iteration")[:, 0]
    np.testing.assert_allclose(chance, 1.0 / len(res.data.classes))
    assert len(chance) == 4
