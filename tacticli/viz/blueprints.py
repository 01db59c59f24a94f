"""Blueprints: the views each kind of result opens in, composed per command (DESIGN §8).

Each ``*_view`` function returns one container for one kind of result; a :class:`~tacticli.viz.Sink`
collects them as the command logs and :func:`compose` turns them into the file's blueprint: one
tab per kind of result, the time panel on the command's timeline.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import rerun as rr
import rerun.blueprint as rrb


def entity(*parts: str) -> str:
    """An entity path from raw parts (pair ids such as ``a0@3mm`` are escaped)."""
    return "/" + "/".join(rr.escape_entity_path_part(str(p)) for p in parts)


def compose(
    views: Sequence[rrb.Container | rrb.View], *, timeline: str | None = "trial"
) -> rrb.Blueprint:
    """A file's blueprint: its views (as tabs when several), the time panel on ``timeline``
    (collapsed when None: a static result such as a ranking)."""
    root = views[0] if len(views) == 1 else rrb.Tabs(*views, active_tab=0)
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


# ---------------------------------------------------------------------- raw signals
def raw_view(streams: Mapping[str, Iterable[str]]) -> rrb.Container:
    """Raw signals: per stream a time series per channel; CySkin also its hex heatmap.

    ``streams`` maps a stream (``cyskin/0``) to its channels (``taxels``, ``pdc``...).
    """
    rows: list[rrb.Container | rrb.View] = []
    for stream, channels in streams.items():
        views: list[rrb.View] = []
        for ch in channels:
            path = entity("raw", *stream.split("/"), ch)
            if ch == "heatmap":
                views.append(rrb.Spatial2DView(origin=path, name=f"{stream} heatmap"))
            else:
                views.append(rrb.TimeSeriesView(origin=path, name=f"{stream} {ch}"))
        rows.append(
            rrb.Horizontal(*views, name=stream) if len(views) <= 3 else _grid(views, stream)
        )
    rows.append(rrb.TextLogView(origin=entity("raw", "trials"), name="trials"))
    return rrb.Vertical(*rows, row_shares=[3] * (len(rows) - 1) + [1], name="raw signals")


# ---------------------------------------------------------------------- encodings and beliefs
def pair_view(pair: str, *, name: str | None = None) -> rrb.Spatial2DView:
    """One pair's 2-D encoding with its belief ellipses (the papers' Fig. 5 and 6)."""
    return rrb.Spatial2DView(
        origin="/",
        contents=[f"{entity('encode', pair)}/**", f"{entity('beliefs', pair)}/**"],
        name=name or pair,
    )


def beliefs_view(pairs: Sequence[str], *, max_pairs: int = 9) -> rrb.Container:
    """A grid of pair views (the first ``max_pairs``, in the order given: best first for ranks)."""
    return _grid([pair_view(p) for p in pairs[:max_pairs]], "beliefs")


def explore_view(pairs: Sequence[str], *, max_pairs: int = 6) -> rrb.Container:
    """Benefit bar chart (best first), ranking table, confusion tensors of the best pairs."""
    confusion = [
        rrb.TensorView(
            origin=entity("explore", "confusion", p),
            name=f"confusion {p}",
            scalar_mapping=rrb.TensorScalarMapping(colormap="Viridis"),
            view_fit="FillKeepAspectRatio",
        )
        for p in pairs[:max_pairs]
    ]
    return rrb.Vertical(
        rrb.Horizontal(
            rrb.BarChartView(
                origin=entity("explore", "benefit"), name="biased benefit (bar i = rank i + 1)"
            ),
            rrb.TextDocumentView(origin=entity("explore", "ranking"), name="ranking"),
            column_shares=[2, 1],
        ),
        _grid(confusion, "confusion"),
        name="ranking",
    )


# ---------------------------------------------------------------------- replays
def replay_view(policies: Sequence[str], *, root: str = "replay") -> rrb.Container:
    """Accuracy per iteration per policy (Scimeca Fig. 7), chosen pairs, decision log."""
    base = entity(*root.split("/"))
    return rrb.Vertical(
        rrb.TimeSeriesView(
            origin=base,
            contents=[f"$origin/{entity(p)[1:]}/accuracy/**" for p in policies],
            name=f"{root}: best-so-far accuracy",
        ),
        rrb.Horizontal(
            rrb.TimeSeriesView(
                origin=base,
                contents=[f"$origin/{entity(p)[1:]}/chosen" for p in policies],
                name="chosen pair (index)",
            ),
            rrb.TextLogView(origin=base, name="decisions"),
        ),
        row_shares=[2, 1],
        name=root,
    )


def identify_view(presentations: Sequence[str], *, max_presentations: int = 6) -> rrb.Container:
    """Posterior per object per movement during identification, and the decision log."""
    views = [
        rrb.TimeSeriesView(origin=entity("identify", p, "posterior"), name=f"presentation {p}")
        for p in presentations[:max_presentations]
    ]
    return rrb.Vertical(
        _grid(views, "posteriors"),
        rrb.TextLogView(origin=entity("identify"), name="decisions"),
        row_shares=[3, 1],
        name="identification",
    )
