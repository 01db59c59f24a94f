"""Helpers shared by the command modules: output tables, --json, progress bars, ``-o`` files."""

from __future__ import annotations

import functools
import json
import math
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import click

# numpy and the table formatter are imported where used: `--help` of every command imports
# this module, and needs neither

MAX_INFO_SAMPLES = 10_000  # Monte Carlo draws per class: the standard error is ~0.005 nats there


class FiniteFloatRange(click.FloatRange):
    """click.FloatRange that also refuses nan and ±inf (nan passes every range comparison)."""

    def convert(self, value: Any, param: Any, ctx: Any) -> Any:
        rv = super().convert(value, param, ctx)
        if rv is not None and not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return rv


class OutputFile(click.Path):
    """An ``-o`` file checked before any work (:func:`tacticli.fileio.check_output`): a folder,
    or a file where a folder should be, is a one-line error, not a traceback after the work."""

    def __init__(self, *, suffixes: tuple[str, ...] = (), **kwargs: Any) -> None:
        super().__init__(dir_okay=False, **kwargs)
        self.suffixes = suffixes  # the names the writer understands (".json", ".npz"...)

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        from pathlib import Path

        from tacticli.errors import InputError
        from tacticli.fileio import check_output

        value = super().convert(value, param, ctx)
        try:
            check_output(value, create=False)
        except InputError as exc:
            self.fail(str(exc), param, ctx)
        p = Path(value)
        if self.suffixes and not p.name.lower().endswith(self.suffixes):
            self.fail(f"{p}: expected a {' or '.join(self.suffixes)} file name", param, ctx)
        parent = p.parent
        if not parent.is_dir():  # never make folders the user did not ask for
            self.fail(
                f"{p}: folder does not exist: {parent} (create it first: mkdir -p {parent})",
                param,
                ctx,
            )
        return value


DENSITY_HELP = (
    "Class density: gaussian (plug-in) or student (posterior predictive, for few trials). "
    "Under --covariance auto, auto chooses each pair's density (Student-t included): student "
    "keeps it to Student-t candidates, and gaussian is refused (give a fixed --covariance)."
)


def density_option(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--density gaussian|student`` beside ``--covariance``: an explicit ``--density gaussian``
    with ``--covariance auto`` is a one-line error (:func:`tacticli.choices.density_conflict`),
    not silently overruled by auto's choice."""
    from tacticli.choices import DENSITIES

    @functools.wraps(f)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from click.core import ParameterSource

        from tacticli.choices import density_conflict
        from tacticli.errors import InputError

        source = click.get_current_context().get_parameter_source("density")
        if source not in (ParameterSource.DEFAULT, None) and (
            why := density_conflict(kwargs["covariance"], kwargs["density"])
        ):
            raise InputError(why, field="--density")
        return f(*args, **kwargs)

    return click.option(
        "--density",
        type=click.Choice(DENSITIES),
        default="gaussian",
        show_default=True,
        help=DENSITY_HELP,
    )(wrapper)


def model_options(auto: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``--covariance`` (``auto``: how that command's auto chooses, the end of the help) and
    :func:`density_option` beside it, as fit, evaluate and replay share them."""
    from tacticli.choices import COVARIANCES, DEFAULT_COVARIANCE

    def decorate(f: Callable[..., Any]) -> Callable[..., Any]:
        return click.option(
            "--covariance",
            type=click.Choice(COVARIANCES),
            default=DEFAULT_COVARIANCE,
            show_default=True,
            help="Class covariance: full, diag, pooled (one for all classes), shrunk "
            "(Ledoit-Wolf), or auto" + auto,
        )(density_option(f))

    return decorate


json_option = click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")
# every command that opens a serial port (acquire serial, emulate, explore identify and coopt)
baud_option = click.option(
    "--baud",
    type=click.IntRange(min=1),
    default=921600,
    show_default=True,
    help="Baud rate (ignored by ptys).",
)


def _default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if hasattr(o, "__fspath__"):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


PRETTY_JSON_LIMIT = 1 << 20  # characters; beyond this indenting takes seconds and helps no reader


def to_json(obj: Any) -> str:
    """Indented JSON, or compact JSON when it would be large (Python's fast encoder only runs
    without indentation: ``rank --json`` on 1,000 pairs x 60 classes is 119 MB)."""
    text = json.dumps(obj, default=_default, allow_nan=False)
    if len(text) > PRETTY_JSON_LIMIT:
        return text
    return json.dumps(obj, indent=2, default=_default, allow_nan=False)


def echo_json(obj: Any) -> None:
    click.echo(to_json(obj))


def echo_table(rows: Sequence[Mapping[str, Any]], columns: Iterable[str] | None = None) -> None:
    from tacticli.tables import format_table

    click.echo(format_table(rows, columns))


def progress(iterable: Iterable[Any], *, length: int | None = None, label: str = ""):
    """click's progress bar, on stderr so tables and JSON on stdout stay clean."""
    return click.progressbar(iterable, length=length, label=label, file=sys.stderr)
