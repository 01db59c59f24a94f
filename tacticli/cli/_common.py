"""Helpers shared by the command modules: output tables, --json, progress bars."""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import click
import numpy as np

json_option = click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if hasattr(o, "__fspath__"):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def to_json(obj: Any) -> str:
    return json.dumps(obj, indent=2, default=_default, allow_nan=False)


def echo_json(obj: Any) -> None:
    click.echo(to_json(obj))


def _fmt(v: Any) -> str:
    if isinstance(v, float | np.floating):
        return f"{v:.4g}"
    return str(v)


def format_table(rows: Sequence[Mapping[str, Any]], columns: Iterable[str] | None = None) -> str:
    """Rows of dicts as an aligned plain-text table (numbers right-aligned)."""
    if not rows:
        return "(no rows)"
    cols = list(columns) if columns is not None else list(rows[0])
    cells = [[_fmt(r.get(c, "")) for c in cols] for r in rows]
    numeric = [
        all(isinstance(r.get(c), int | float | np.number) for r in rows if r.get(c) is not None)
        for c in cols
    ]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]

    def line(values: Sequence[str]) -> str:
        return "  ".join(
            v.rjust(w) if num else v.ljust(w)
            for v, w, num in zip(values, widths, numeric, strict=True)
        ).rstrip()

    out = [line(cols), line(["-" * w for w in widths])]
    out += [line(row) for row in cells]
    return "\n".join(out)


def echo_table(rows: Sequence[Mapping[str, Any]], columns: Iterable[str] | None = None) -> None:
    click.echo(format_table(rows, columns))


def progress(iterable: Iterable[Any], *, length: int | None = None, label: str = ""):
    """click's progress bar, on stderr so tables and JSON on stdout stay clean."""
    return click.progressbar(
        iterable, length=length, label=label, file=click.get_text_stream("stderr")
    )
