"""Blueprints: the views each kind of result opens in, composed per command (DESIGN §8).

Each ``*_view`` function returns one container for one kind of result; a :class:`~tacticli.viz.Sink`
collects them as the command logs and :func:`compose` turns them into the file's blueprint: one
tab per kind of result, the time panel on the command's timeline.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import rerun as rr
import rerun.blueprint as rrb


def entity(*parts: str) -> str:
    """An entity path from raw parts (pair ids such as ``a0@3mm`` are escaped)."""
    return "/" + "/".join(rr.escape_entity_path_part(str(p)) for p in parts)


# The tab a file opens on: the study's result first (replays), then what a command computes
# (classification, evaluation, ranking), then beliefs, then raw signals.
PRIORITY = {"live": 50, "replay": 40, "identify": 40, "classify": 30, "evaluate": 30, "explore": 20}
PRIORITY |= {"beliefs": 10, "raw": 0}


@dataclass(frozen=True)
class Panel:
    """One tab of a file: its container, the timeline its data live on (None: static) and its
    place among the tabs (higher first)."""

    view: rrb.Container | rrb.View
    timeline: str | None = None
    priority: int = 0


def compose(panels: Sequence[Panel | rrb.Container | rrb.View], **_: object) -> rrb.Blueprint:
    """A file's blueprint: its tabs, highest priority first and active, and the time panel on
    the timeline of that first tab's data (the first timed tab's when it is static, collapsed
    when none is timed): a replay opens on ``iteration``, raw signals on ``sample_time``."""
    ps = [p if isinstance(p, Panel) else Panel(p) for p in panels]
    ps = sorted(ps, key=lambda p: -p.priority)  # stable: equal priorities keep their order
    views = [p.view for p in ps]
    root = views[0] if len(views) == 1 else rrb.Tabs(*views, active_tab=0)
    timeline = next((p.timeline for p in ps if p.timeline is not None), None)
    panel = (
        rrb.TimePanel(state="collapsed")
        if timeline is None
        else rrb.TimePanel(timeline=timeline, state="expanded")
    )
    return rrb.Blueprint(
        root,
        panel,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False,
    )


def _grid(views: list[rrb.View], name: str) -> rrb.Container:
    cols = 1 if len(views) == 1 else 2 if len(views) <= 4 else 3
    return rrb.Grid(*views, grid_columns=cols, name=name)


def _legend_view(origin: str, name: str = "legend", rows: int = 8) -> rrb.Spatial2DView:
    """A narrow view for :func:`tacticli.viz.charts.legend` (rows at y = 0, 1, ...)."""
    return rrb.Spatial2DView(
        origin=origin,
        name=name,
        visual_bounds=rrb.VisualBounds2D(x_range=[-0.5, 3.0], y_range=[-0.7, max(rows, 6) - 0.3]),
    )


# ---------------------------------------------------------------------- raw signals
UNITS = {"disp_mm": "mm", "effort": "N"}  # anything else: the sensor's raw counts


def raw_views(
    streams: Mapping[str, Iterable[str]],
    *,
    window_s: float = 3.0,
    timeline: str = "sample_time",
    bar_charts: Iterable[str] = (),
) -> dict[str, list[rrb.View]]:
    """Per stream, a time series per channel (CySkin also its heatmap) showing ``window_s``
    either side of the time cursor on ``timeline``; the entity paths in ``bar_charts`` (a
    trial's PAC samples) as a bar chart of the trial at the cursor."""
    bars = set(bar_charts)
    window = rrb.VisibleTimeRange(
        timeline,
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-window_s),
        end=rrb.TimeRangeBoundary.cursor_relative(seconds=window_s),
    )
    against = "time in trial" if timeline == "sample_time" else timeline
    out: dict[str, list[rrb.View]] = {}
    for stream, channels in streams.items():
        views = out.setdefault(stream, [])
        for ch in channels:
            path = entity("raw", *stream.split("/"), ch)
            if ch == "heatmap":
                views.append(
                    rrb.Spatial2DView(origin=path, name=f"{stream} heatmap (taxel numbers)")
                )
            elif path in bars:
                views.append(
                    rrb.BarChartView(
                        origin=path, name=f"{stream} {ch} [counts], the trial's samples in order"
                    )
                )
            else:
                unit = UNITS.get(ch, "counts")
                views.append(
                    rrb.TimeSeriesView(
                        origin=path,
                        name=f"{stream} {ch} [{unit}] vs {against}",
                        time_ranges=window,
                        plot_legend=rrb.PlotLegend(visible=False),  # names on hover
                    )
                )
    return out


def raw_view(
    streams: Mapping[str, Iterable[str]], *, window_s: float = 3.0, bar_charts: Iterable[str] = ()
) -> rrb.Container:
    """Raw signals: per stream a time series per channel on ``sample_time`` (trials end to end),
    showing ``window_s`` either side of the time cursor (a trial or two); CySkin also its heatmap.

    ``streams`` maps a stream (``cyskin/0``) to its channels (``taxels``, ``pdc``...).
    """
    rows: list[rrb.Container | rrb.View] = []
    for stream, views in raw_views(streams, window_s=window_s, bar_charts=bar_charts).items():
        rows.append(
            rrb.Horizontal(*views, name=stream) if len(views) <= 3 else _grid(views, stream)
        )
    rows.append(rrb.TextLogView(origin=entity("raw", "trials"), name="trials"))
    return rrb.Vertical(*rows, row_shares=[3] * (len(rows) - 1) + [1], name="raw signals")


# ---------------------------------------------------------------------- encodings and beliefs
def pair_view(pair: str, *, axes: Sequence[str] = (), name: str | None = None) -> rrb.Spatial2DView:
    """One pair's 2-D encoding with its belief ellipses (the papers' Fig. 5 and 6); ``axes``
    name its x and y features (the view's y axis points down)."""
    label = name or pair
    if axes:
        label += f"  (x: {axes[0]}" + (f", y: {axes[1]} down)" if len(axes) > 1 else ")")
    return rrb.Spatial2DView(
        origin="/",
        contents=[f"{entity('encode', pair)}/**", f"{entity('beliefs', pair)}/**"],
        name=label,
    )


def beliefs_view(
    pairs: Sequence[str],
    *,
    axes: Mapping[str, Sequence[str]] | None = None,
    classes: int = 8,
    max_pairs: int = 9,
) -> rrb.Container:
    """A grid of pair views (the first ``max_pairs``, in the order given: best first for ranks)
    beside the class legend (``beliefs/legend``: points and ellipses share its colours)."""
    axes = axes or {}
    grid = _grid([pair_view(p, axes=axes.get(p, ())) for p in pairs[:max_pairs]], "pairs")
    return rrb.Horizontal(
        grid,
        _legend_view(entity("beliefs", "legend"), "classes", classes),
        column_shares=[7, 1],
        name="beliefs",
    )


def explore_view(pairs: Sequence[str], *, max_pairs: int = 2) -> rrb.Container:
    """Benefit bars named by pair (best first), ranking table, confusion of the best pairs with
    class names on both axes."""
    confusion = [
        rrb.Spatial2DView(
            origin=entity("explore", "confusion", p), name=f"confusion {p} (Bhattacharyya)"
        )
        for p in pairs[:max_pairs]
    ]
    return rrb.Vertical(
        rrb.Horizontal(
            rrb.Spatial2DView(
                origin=entity("explore", "benefit"), name="biased benefit per pair, best first"
            ),
            rrb.TextDocumentView(origin=entity("explore", "ranking"), name="ranking"),
            column_shares=[2, 1],
        ),
        rrb.Horizontal(*confusion, name="confusion"),
        name="ranking",
    )


def evaluate_view(
    tasks: Sequence[str], *, calibration: Mapping[str, rrb.Container] | None = None
) -> rrb.Container:
    """Per task: each pair's held-out accuracy as named bars, the chance line, and the table;
    then the best pair's reliability diagram when ``calibration`` has one for the task."""
    rows: list[rrb.Container] = []
    for t in tasks:
        rows.append(
            rrb.Horizontal(
                rrb.Spatial2DView(
                    origin=entity("evaluate", t, "accuracy"),
                    name=f"{t}: best-pair accuracy per pair (line: chance)",
                ),
                rrb.TextDocumentView(origin=entity("evaluate", t, "table"), name="pairs"),
                column_shares=[2, 1],
            )
        )
        if calibration and t in calibration:
            rows.append(calibration[t])
    return rrb.Vertical(*rows, name="evaluate")


# ---------------------------------------------------------------------- replays
def replay_view(policies: Sequence[str], *, root: str = "replay") -> rrb.Container:
    """Accuracy per iteration per policy (Scimeca Fig. 7) with the chance line, chosen pairs,
    decision log; the legend sits bottom right, under the rising curves."""
    base = entity(*root.split("/"))
    return rrb.Vertical(
        rrb.TimeSeriesView(
            origin=base,
            contents=[f"$origin/{entity(p)[1:]}/accuracy/**" for p in policies]
            + ["$origin/chance"],
            name=f"{root}: best-so-far held-out accuracy vs iteration",
            plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightBottom),
            axis_y=rrb.ScalarAxis(range=[0.0, 1.0]),
        ),
        rrb.Horizontal(
            rrb.TimeSeriesView(
                origin=base,
                contents=[f"$origin/{entity(p)[1:]}/chosen" for p in policies],
                name="pair chosen (index in pair order) vs iteration",
                plot_legend=rrb.PlotLegend(visible=False),
            ),
            rrb.TextLogView(origin=base, name="decisions"),
        ),
        row_shares=[2, 1],
        name=root,
    )


def identify_view(
    presentations: Sequence[str],
    *,
    classes: int = 8,
    max_presentations: int = 6,
    calibration: Sequence[rrb.Container] = (),
) -> rrb.Container:
    """The summary (accuracy within m movements, per policy and arm, with chance) and beside it
    the reliability diagrams (``calibration``, one per policy and arm), posterior per object per
    movement of a few presentations, the object legend and the decision log."""
    views = [
        rrb.TimeSeriesView(
            origin=entity("identify", p, "posterior"),
            name=f"{p}: posterior vs movement",
            plot_legend=rrb.PlotLegend(visible=False),  # colours: the objects' legend
            axis_y=rrb.ScalarAxis(range=[0.0, 1.0]),
        )
        for p in presentations[:max_presentations]
    ]
    summary = rrb.TimeSeriesView(
        origin=entity("identify", "summary"),
        name="validation: fraction identified correctly within m movements",
        plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightBottom),
        axis_y=rrb.ScalarAxis(range=[0.0, 1.0]),
    )
    rows: list[rrb.Container | rrb.View] = [
        rrb.Horizontal(
            summary,
            rrb.TextDocumentView(origin=entity("identify", "table"), name="summary"),
            column_shares=[2, 1],
        )
    ]
    if calibration:
        rows.append(rrb.Horizontal(*calibration, name="calibration"))
    rows += [
        rrb.Horizontal(
            _grid(views, "posteriors") if views else rrb.Vertical(name="posteriors"),
            _legend_view(entity("identify", "legend"), "objects", classes),
            column_shares=[7, 1],
        ),
        rrb.TextLogView(origin=entity("identify", "log"), name="decisions"),
    ]
    shares = [2, 2, 3, 1] if calibration else [2, 3, 1]
    return rrb.Vertical(*rows, row_shares=shares, name="identification")


def live_view(
    streams: Mapping[str, Iterable[str]],
    *,
    bars: Sequence[tuple[str, str]] = (),
    window_s: float = 5.0,
) -> rrb.Container:
    """A live session on ``time``, as it went: the raw signals around the time cursor (the
    viewer follows the newest data), the bars of the latest decision (``bars``: (entity under
    ``live``, title), the posterior and the ranking first), the posterior of every presentation
    against time, the claim and the decision log."""
    charts: list[rrb.View] = [
        rrb.Spatial2DView(origin=entity("live", key), name=title) for key, title in bars
    ]
    charts.append(
        rrb.TimeSeriesView(
            origin=entity("identify"),
            name="posterior per object vs time (one run of lines per presentation)",
            plot_legend=rrb.PlotLegend(visible=False),  # colours: the objects' legend
            axis_y=rrb.ScalarAxis(range=[0.0, 1.0]),
        )
    )
    rows: list[rrb.Container | rrb.View] = []
    raw = [v for vs in raw_views(streams, window_s=window_s, timeline="time").values() for v in vs]
    if raw:
        rows.append(rrb.Grid(*raw, grid_columns=min(len(raw), 3), name="raw signals"))
    rows.append(rrb.Horizontal(*charts, name="decisions"))
    rows.append(
        rrb.Horizontal(
            rrb.TextDocumentView(origin=entity("live", "claim"), name="claim"),
            rrb.TextLogView(origin=entity("live", "log"), name="decision log"),
            column_shares=[1, 2],
        )
    )
    shares = ([3] if raw else []) + [3, 2]
    return rrb.Vertical(*rows, row_shares=shares, name="live")
