"""Each command's file opens laid out: the blueprint in the .rrd has the views its results need."""

from __future__ import annotations

from pathlib import Path

from tacticli.beliefs import PairBeliefs
from tacticli.explore import rank
from tacticli.viz import Sink
from tacticli.viz.beliefs import log_encoding, log_ranking
from tacticli.viz.raw import log_trials
from tacticli.viz.readback import blueprint_views

from .test_beliefs import make_table


def _kinds(views: list[tuple[str, str]]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for kind, name in views:
        out.setdefault(kind, []).append(name)
    return out


def test_raw_blueprint(tmp_path: Path, cyskin, biotac) -> None:
    out = tmp_path / "raw.rrd"
    with Sink(out, command="info") as sink:
        log_trials(sink, [*cyskin, *biotac])
    kinds = _kinds(blueprint_views(out))
    assert "cyskin/0 taxels" in kinds["TimeSeries"]
    assert {f"biotac/F0 {ch}" for ch in ("electrodes", "pdc", "tac", "tdc", "pac")} <= set(
        kinds["TimeSeries"]
    )
    assert kinds["2D"] == ["cyskin/0 heatmap"]
    assert kinds["TextLog"] == ["trials"]


def test_rank_blueprint(tmp_path: Path) -> None:
    table = make_table()
    b = PairBeliefs().fit(table.X, table.y_for("stiffness"), table.pair)
    ranking = rank(b)
    out = tmp_path / "rank.rrd"
    with Sink(out, command="rank") as sink:
        log_encoding(sink, table, "stiffness", classes=b.classes_)
        log_ranking(sink, ranking, classes=b.classes_, beliefs=b)
    kinds = _kinds(blueprint_views(out))
    assert sorted(kinds["2D"]) == sorted(r.pair for r in ranking)  # one belief view per pair
    assert len(kinds["BarChart"]) == 1
    assert sorted(kinds["Tensor"]) == sorted(f"confusion {r.pair}" for r in ranking)
    assert kinds["TextDocument"] == ["ranking"]
