"""Charts Rerun has no view for, drawn in a 2-D view: named bars, labelled matrices, legends.

Rerun's bar chart numbers its bars and its tensor view numbers rows and columns; a ranking
needs pair names on its bars, a confusion matrix class names on its axes, an accuracy chart a
chance line. These draw them from 2-D primitives under one entity (``<path>/bars``,
``<path>/names``, ``<path>/axis``...), in data coordinates that a 2-D view fits to the
screen (its y axis points down, so row 0 is the top row).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr

GREY = [150, 150, 150]
TEXT = [60, 60, 60]
BAR = [0, 114, 178]
CHANCE = [213, 94, 0]


def _ticks(hi: float) -> np.ndarray:
    """About five round tick values in [0, hi]."""
    if not np.isfinite(hi) or hi <= 0:
        return np.array([0.0])
    step = 10 ** np.floor(np.log10(hi / 5))
    for m in (1, 2, 2.5, 5, 10):
        if hi / (m * step) <= 5:
            step *= m
            break
    return np.arange(0.0, hi + step * 1e-9, step)


def hbars(
    rec: rr.RecordingStream,
    path: str,
    names: Sequence[str],
    values: Sequence[float],
    *,
    axis: str,
    hi: float | None = None,
    reference: tuple[float, str] | None = None,
    fmt: str = "{:.3f}",
    color: Any = BAR,
    static: bool = True,
) -> float:
    """Horizontal bars, row i (top down) for ``names[i]``, each labelled with its name and value.

    ``axis`` names the value axis (drawn under the bars with round ticks, up to ``hi``:
    default the largest value); ``reference`` = (value, label) draws a vertical line such as
    chance. Returns the x scale (data units per value unit): the longest bar spans 1.2 rows per
    bar so that the chart is about square.
    """
    v = np.asarray(values, dtype=float)
    n = len(v)
    top = float(np.nanmax(v)) if n and np.isfinite(v).any() else 1.0
    if reference is not None:
        top = max(top, reference[0])
    hi = float(hi if hi is not None else top) or 1.0
    width = max(4.0, 1.2 * n)
    scale = width / hi
    ok = np.where(np.isfinite(v), v, 0.0)
    rows = np.arange(n) + 0.5
    rec.log(  # a bar is a thick line: its radius is in scene units, so it fills 70 % of a row
        f"{path}/bars",
        rr.LineStrips2D(
            # (n, 2, 2) as one array: rerun converts a list of lists point by point (60 bars:
            # 30 ms instead of 0.5, inside the live loop)
            np.stack([np.zeros(n), rows, np.maximum(ok * scale, 1e-9), rows], axis=1).reshape(
                n, 2, 2
            ),
            colors=[color] * n,
            radii=[0.35] * n,
        ),
        rr.AnyValues(value=v, name=[str(x) for x in names]),  # the exact numbers, for readers
        static=static,
    )
    # one label per bar, "name  value", on the bar (a label is drawn centred just below its anchor
    # and sized in screen pixels, so no anchor left of the axis keeps a long name off the bar)
    texts = [
        f"{x}  {fmt.format(val) if np.isfinite(val) else 'n/a'}"
        for x, val in zip(names, v, strict=True)
    ]
    rec.log(
        f"{path}/names",
        rr.Points2D(
            np.stack([np.maximum(ok * scale, 0.25 * width) / 2, rows - 0.45], axis=1),
            radii=rr.Radius.ui_points(0.0),
            show_labels=True,
            labels=texts,
            colors=[TEXT] * n,
        ),
        static=static,
    )
    ticks = _ticks(hi)
    base = n + 0.3
    rec.log(
        f"{path}/axis",
        rr.LineStrips2D(
            [[[0.0, base], [hi * scale, base]]]
            + [[[t * scale, base], [t * scale, base + 0.25]] for t in ticks],
            colors=[GREY],
            radii=rr.Radius.ui_points(1.0),
        ),
        static=static,
    )
    rec.log(
        f"{path}/ticks",
        rr.Points2D(
            np.stack([ticks * scale, np.full(len(ticks), base + 0.7)], axis=1),
            radii=rr.Radius.ui_points(0.0),
            show_labels=True,
            labels=[f"{t:g}" for t in ticks],
            colors=[TEXT] * len(ticks),
        ),
        static=static,
    )
    rec.log(
        f"{path}/axis_title",
        rr.Points2D(
            [[hi * scale / 2, base + 1.5]],
            radii=rr.Radius.ui_points(0.0),
            show_labels=True,
            labels=[axis],
            colors=[TEXT],
        ),
        static=static,
    )
    if reference is not None:
        x = reference[0] * scale
        rec.log(
            f"{path}/reference",
            rr.LineStrips2D(
                [[[x, -0.3], [x, base]]],
                colors=[CHANCE],
                radii=rr.Radius.ui_points(1.5),
                labels=[reference[1]],
                show_labels=True,
            ),
            static=static,
        )
    return scale


def matrix(
    rec: rr.RecordingStream,
    path: str,
    values: np.ndarray,
    rows: Sequence[str],
    cols: Sequence[str],
    *,
    row_title: str,
    col_title: str,
    value_range: tuple[float, float] | None = None,
    fmt: str = "{:.2f}",
    max_cell_labels: int = 36,
    static: bool = True,
) -> None:
    """A (R, C) matrix as a colour-mapped image, row names left, column names on top, each
    cell's value printed on it while there are at most ``max_cell_labels`` cells (one pixel per
    cell: row r, column c covers [c, c+1] x [r, r+1])."""
    M = np.asarray(values, dtype=np.float32)
    R, C = M.shape
    lo, hi = value_range if value_range is not None else (float(M.min()), float(M.max()))
    rec.log(
        f"{path}/image",
        rr.DepthImage(M, meter=1.0, colormap="Viridis", depth_range=[lo, hi or 1.0]),
        rr.AnyValues(
            value=np.asarray(values, dtype=np.float64).reshape(-1),
            row=[str(r) for r in rows],
            col=[str(c) for c in cols],
        ),
        static=static,
    )
    rc = np.indices((R, C)).reshape(2, -1).T
    if max_cell_labels >= R * C:
        rec.log(
            f"{path}/cells",
            rr.Points2D(
                rc[:, ::-1] + 0.5,
                radii=rr.Radius.ui_points(0.0),
                show_labels=True,
                labels=[fmt.format(x) for x in M.reshape(-1)],
                colors=[[255, 255, 255]] * len(rc),
            ),
            static=static,
        )
    rec.log(
        f"{path}/rows",
        rr.Points2D(
            np.stack(
                [
                    np.full(R, -0.15 - 0.1 * max(map(len, map(str, rows)), default=1)),
                    np.arange(R) + 0.5,
                ],
                axis=1,
            ),
            radii=rr.Radius.ui_points(0.0),
            show_labels=True,
            labels=[str(r) for r in rows],
            colors=[TEXT] * R,
        ),
        static=static,
    )
    rec.log(
        f"{path}/cols",
        rr.Points2D(
            np.stack([np.arange(C) + 0.5, np.where(np.arange(C) % 2, -0.75, -0.35)], axis=1),
            radii=rr.Radius.ui_points(0.0),
            show_labels=True,
            labels=[str(c) for c in cols],
            colors=[TEXT] * C,
        ),
        static=static,
    )
    rec.log(
        f"{path}/titles",
        rr.Points2D(
            [[C / 2, R + 0.45], [-0.5, R + 0.45]],
            radii=rr.Radius.ui_points(0.0),
            show_labels=True,
            labels=[f"columns: {col_title}", f"rows: {row_title}"],
            colors=[TEXT, TEXT],
        ),
        static=static,
    )


def legend(rec: rr.RecordingStream, path: str, names: Sequence[str], colors: Sequence[Any]) -> None:
    """Coloured swatches with their names, one row each: a legend in a view of its own."""
    n = len(names)
    rec.log(
        path,
        rr.Points2D(
            np.stack([np.zeros(n), np.arange(n, dtype=float)], axis=1),
            radii=rr.Radius.ui_points(6.0),
            colors=list(colors),
            labels=[str(s) for s in names],
            show_labels=True,
        ),
        static=True,
    )
