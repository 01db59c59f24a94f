"""Rerun output for any command (``--rrd``, ``--spawn``, ``--connect``) and ``tacticli view``.

``viz_options`` adds the three options to a command and hands it one ``viz`` argument, a
:class:`VizTarget`; it is false when no option was given, so a command does nothing extra and
never imports rerun (which takes about a second)::

    @click.command()
    @viz_options
    def rank(..., viz: VizTarget) -> None:
        ranking = explore.rank(beliefs)
        viz.log("rank", "tacticli.viz.beliefs:log_ranking", ranking, beliefs=beliefs)

``viz.log`` does nothing without an option; otherwise it imports the function, opens a sink
for the command, calls ``fn(sink, *args, **kwargs)`` and closes the sink (which sends the
command's blueprint). ``with viz.sink("rank") as sink:`` does the same for several calls.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import importlib
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import click

from tacticli.cli._common import OutputFile


@dataclass(frozen=True)
class VizTarget:
    """Where a command's results go in Rerun: an ``.rrd`` file, a spawned viewer, a remote one."""

    rrd: str | None = None
    spawn: bool = False
    connect: str | None = None
    heatmap: str = "trial"  # raw CySkin heatmaps: one per trial, every frame, or off

    def __bool__(self) -> bool:
        return self.rrd is not None or self.spawn or self.connect is not None

    @contextlib.contextmanager
    def sink(self, command: str) -> Iterator[Any]:
        """A :class:`tacticli.viz.Sink` for ``command``; check ``if viz:`` first."""
        if not self:
            raise click.UsageError("no --rrd, --spawn or --connect given")
        from tacticli.viz import Sink

        with Sink(self.rrd, spawn=self.spawn, connect=self.connect, command=command) as s:
            yield s
        if self.rrd is not None:
            click.echo(f"wrote {self.rrd}", err=True)

    @contextlib.contextmanager
    def live(self, command: str) -> Iterator[Any]:
        """The live view of a session on the rig (:class:`tacticli.viz.live.LiveView`, an
        observer for ``acquire serial`` and ``explore``) in a sink for ``command``; None
        without an option."""
        if not self:
            yield None
            return
        from tacticli.viz.live import LiveView

        with self.sink(command) as s:
            view = LiveView(s, heatmap=self.heatmap)
            try:
                yield view
            finally:
                view.stop()

    def log(self, command: str, fn: str | Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """``fn(sink, *args, **kwargs)`` in a sink for ``command``; nothing without an option.

        ``fn`` is a callable or ``"module:attr"`` (imported only when needed).
        """
        if not self:
            return None
        if isinstance(fn, str):
            module, _, attr = fn.partition(":")
            fn = getattr(importlib.import_module(module), attr)
        with self.sink(command) as s:
            return fn(s, *args, **kwargs)

    def log_raw(self, command: str, path: Any) -> Any:
        """Log the raw signals of a session file or folder (``--heatmap`` as given)."""
        return self.log(command, "tacticli.viz.live:log_dataset", path, heatmap=self.heatmap)


def viz_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Add ``--rrd PATH``, ``--spawn`` and ``--connect URL``; the command receives ``viz``."""

    @functools.wraps(f)
    def wrapper(
        *args: Any, rrd: str | None, spawn: bool, connect: str | None, **kwargs: Any
    ) -> Any:
        return f(*args, viz=VizTarget(rrd, spawn, connect), **kwargs)

    wrapper = click.option(
        "--connect",
        metavar="URL",
        default=None,
        help="Stream results to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy.",
    )(wrapper)
    wrapper = click.option(
        "--spawn", is_flag=True, help="Open a local Rerun viewer and stream results to it."
    )(wrapper)
    wrapper = click.option(
        "--rrd",
        metavar="PATH",
        type=OutputFile(suffixes=(".rrd",)),
        default=None,
        help="Save results as a Rerun file (.rrd).",
    )(wrapper)
    return wrapper


def raw_viz_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """:func:`viz_options` plus ``--heatmap every|trial|off`` for commands that log raw signals."""

    @functools.wraps(f)
    def wrapper(*args: Any, viz: VizTarget, heatmap: str, **kwargs: Any) -> Any:
        return f(*args, viz=dataclasses.replace(viz, heatmap=heatmap), **kwargs)

    wrapper = click.option(
        "--heatmap",
        type=click.Choice(["trial", "every", "off"]),
        default="trial",
        show_default=True,
        help="CySkin heatmap images in the recording: one per trial (its peak frame), one per "
        "frame (about 45x the taxels' bytes), or none. The taxel series are always exact.",
    )(wrapper)
    return viz_options(wrapper)


@click.command()
@click.argument("paths", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False))
@click.option(
    "--web", is_flag=True, help="Open in Rerun's web viewer (served on 127.0.0.1) instead."
)
@click.option("--web-port", default=9090, show_default=True, help="HTTP port of the web viewer.")
@click.option("--grpc-port", default=9876, show_default=True, help="gRPC port serving the file.")
@click.option("--no-browser", is_flag=True, help="With --web: only serve, print the URL.")
def view(
    paths: tuple[str, ...], web: bool, web_port: int, grpc_port: int, no_browser: bool
) -> None:
    """Open saved Rerun files in the viewer (native, or the web viewer with --web).

    \b
    tacticli view results.rrd
    tacticli view results.rrd --web            # serves http://127.0.0.1:9090 until Ctrl-C
    """
    from tacticli import viz

    if not web:
        raise SystemExit(viz.view_file(paths))
    if len(paths) != 1:
        raise click.UsageError("--web serves one file")
    proc, url = viz.serve_web(paths[0], web_port=web_port, grpc_port=grpc_port)
    # a plain `kill` must stop the server too, not only Ctrl-C
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    click.echo(f"serving {paths[0]} at {url} (Ctrl-C stops)")
    if not no_browser:
        click.launch(url)
    try:
        proc.wait()
    finally:
        # SIGTERM, then SIGKILL: a busy server can outlast a grace period, and must never
        # outlive `tacticli view` (it would keep both ports)
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
