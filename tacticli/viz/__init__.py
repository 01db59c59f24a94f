"""Results in Rerun (DESIGN §8): the only package that imports ``rerun``.

A :class:`Sink` owns one ``rerun.RecordingStream`` (no global recording) and sends it to any mix
of an ``.rrd`` file, a spawned native viewer and a remote viewer. The ``log_*`` functions of
:mod:`tacticli.viz.raw`, :mod:`tacticli.viz.beliefs` and :mod:`tacticli.viz.replay` take a sink,
log with ``send_columns`` wherever data come in bulk, and register the views they need; on close
the sink sends one blueprint made of those views, so the file opens laid out::

    with Sink(rrd="raw.rrd", command="info") as sink:
        log_trials(sink, trials)

Timelines: ``trial`` (sequence: index of the trial in the dataset), ``sample_time`` (duration
since the trial's start), ``time`` (timestamp: host receive time, so a session plays as one
recording), ``iteration`` (replays) and ``movement`` (identifications).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rerun as rr
import rerun.blueprint as rrb

from tacticli import __version__
from tacticli.errors import InputError
from tacticli.fileio import atomic_output
from tacticli.viz import _pandas

APPLICATION_ID = "tacticli"
TIMELINES = ("trial", "sample_time", "time", "iteration", "movement")
_URL_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")

__all__ = [
    "APPLICATION_ID",
    "TIMELINES",
    "Sink",
    "rerun_executable",
    "serve_web",
    "spawn_viewer",
]


class Sink:
    """One recording, streamed to an ``.rrd`` file (``rrd``), a spawned viewer (``spawn``) and/or
    a viewer or proxy at ``connect`` (``rerun+http://127.0.0.1:9876/proxy``).

    ``command`` names the producing command (the recording's name). ``views`` collects the
    file's tabs by key (``add_view``, each with the timeline its data live on); ``close`` sends
    them as the blueprint (:func:`tacticli.viz.blueprints.compose`: the most important tab
    first, the time panel on its timeline), then flushes and finalises the file.
    """

    def __init__(
        self,
        rrd: str | os.PathLike[str] | None = None,
        *,
        spawn: bool = False,
        connect: str | None = None,
        command: str = "tacticli",
        application_id: str = APPLICATION_ID,
        recording_id: str | None = None,
        spawn_port: int = 9876,
    ):
        if rrd is None and not spawn and connect is None:
            raise InputError(
                "give at least one of --rrd PATH, --spawn, --connect URL", field="--rrd"
            )
        if connect is not None and not connect.startswith(_URL_SCHEMES):
            raise InputError(
                f"expected a rerun+http://HOST:PORT/proxy URL, got {connect!r}", field="--connect"
            )
        self.path = None if rrd is None else Path(rrd)
        if self.path is not None and self.path.parent and not self.path.parent.is_dir():
            raise InputError("folder does not exist", path=self.path.parent, field="--rrd")
        self.command = command
        self.views: dict[str, Any] = {}
        self.memo: dict[str, Any] = {}  # what the log functions already sent (static context)
        self.closed = False
        self.rec = rr.RecordingStream(
            application_id, recording_id=recording_id or uuid.uuid4().hex, send_properties=True
        )
        sinks: list[Any] = []
        # the .rrd is recorded into rerun's in-memory stream and written by tacticli's own
        # atomic writer on close: rerun's FileSink thread could hang (and hold Ctrl-C) on a full
        # disk. The viewers (--spawn, --connect) are streamed to as the data come.
        self._stream: Any = None
        if self.path is not None:
            self._stream = self.rec.binary_stream()
            sinks.append(self._stream)
        if spawn:
            spawn_viewer(port=spawn_port)
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{spawn_port}/proxy"))
        if connect is not None:
            sinks.append(rr.GrpcSink(connect))
        if len(sinks) > 1 or self._stream is None:
            self.rec.set_sinks(*sinks)
        _pandas.deferred()  # rerun's arrays would import pandas (0.4 s) for nothing
        self.rec.send_recording_name(f"tacticli {command}")
        self.rec.send_property(
            "tacticli", rr.AnyValues(version=_text(__version__), command=_text(command))
        )

    # ------------------------------------------------------------------ blueprint
    def add_view(
        self, key: str, view: Any, *, timeline: str | None = None, priority: int | None = None
    ) -> None:
        """Register a tab (a view or container) whose data live on ``timeline`` (None: static);
        a later view with the same key replaces it. ``priority`` orders the tabs (default by
        the key's kind, ``replay:...`` -> ``replay``: see ``blueprints.PRIORITY``)."""
        from tacticli.viz.blueprints import PRIORITY, Panel

        if priority is None:
            priority = PRIORITY.get(key.split(":")[0], 0)
        self.views[key] = Panel(view, timeline, priority)

    def blueprint(self) -> rrb.Blueprint:
        from tacticli.viz.blueprints import compose

        return compose(list(self.views.values()))

    def send_blueprint(self) -> None:
        """Send the views so far as the blueprint (a live session lays its viewer out at the
        start and again as new streams appear; ``close`` sends the final one)."""
        if self.views:
            self.rec.send_blueprint(self.blueprint(), make_active=True, make_default=True)

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        failed: BaseException | None = None
        try:
            self.send_blueprint()
            self.rec.flush()
        except RuntimeError as exc:  # a viewer that cannot be reached: the file is still written
            failed = exc
        except BaseException:
            self._end()
            raise
        stream = self._end()
        if stream is not None and self.path is not None:
            data = stream.read(flush=False) or b""
            del stream  # rerun's buffer is drained: one copy of the recording at a time
            with atomic_output(self.path, binary=True) as fh:
                fh.write(data)
        if failed is not None:
            raise failed

    def _end(self) -> Any:
        """Disconnect (this ends the recording: the file's footer); return the file's stream."""
        with contextlib.suppress(Exception):
            self.rec.disconnect()
        stream, self._stream = self._stream, None
        return stream

    def __enter__(self) -> Sink:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
            return
        # the command failed: end the recording and write no file
        self.closed = True
        self._end()


def _text(value: str) -> Any:
    """A one-string Arrow array: typed, so pyarrow infers nothing (its inference imports
    pandas)."""
    import pyarrow as pa

    return pa.array([value], pa.string())


# ---------------------------------------------------------------------- viewers
def rerun_executable() -> list[str]:
    """The Rerun CLI binary shipped with rerun-sdk (the ``rerun_cli`` package), run directly.

    Not the ``rerun`` on PATH: that may be a wrapper script (pyenv shim, ``python -m``) whose
    child would outlive ``terminate()``.
    """
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return [override]
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / (
            "rerun.exe" if sys.platform == "win32" else "rerun"
        )
        if exe.is_file():
            return [str(exe)]
    except ImportError:
        pass
    found = shutil.which("rerun")
    if not found:
        raise InputError("the rerun viewer binary was not found (pip install rerun-sdk)")
    return [found]


def has_display() -> bool:
    """Whether a native window can open: always on macOS and Windows, on Linux only under X11
    or Wayland (the viewer otherwise dies with a winit ``EventLoopError``)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def require_display(what: str, hint: str) -> None:
    if not has_display():
        raise InputError(f"no display (DISPLAY is not set) for {what}: {hint}")


def spawn_viewer(port: int = 9876) -> None:
    """Start a native viewer listening on ``port`` (rerun's own spawn, without a recording)."""
    require_display("--spawn", "save with --rrd PATH, then `tacticli view PATH --web`")
    rr.spawn(port=port, connect=False)


def serve_web(
    rrd: str | os.PathLike[str] | None,
    *,
    web_port: int = 9090,
    grpc_port: int = 9876,
    bind: str = "127.0.0.1",
    open_browser: bool = False,
    timeout_s: float = 30.0,
) -> tuple[subprocess.Popen[bytes], str]:
    """Serve ``rrd`` with Rerun's web viewer on ``bind`` (loopback by default); ``rrd`` None:
    an empty viewer whose gRPC server (``rerun+http://BIND:GRPC_PORT/proxy``) recordings are
    streamed to as they are made (``--connect``), e.g. a live session.

    Returns the server process and the URL that opens the recording. The caller stops the
    process (``terminate``). Waits until both ports accept connections.
    """
    import socket

    path = None if rrd is None else Path(rrd)
    if path is not None and not path.is_file():
        raise InputError("no such .rrd file", path=path)
    cmd = [
        *rerun_executable(),
        "--serve-web" if not open_browser else "--web-viewer",
        "--bind",
        bind,
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(web_port),
        *([] if path is None else [str(path)]),
    ]
    log = tempfile.TemporaryFile()  # noqa: SIM115 - a pipe would fill up and block the server
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + timeout_s
    pending = [grpc_port, web_port]
    while pending:
        if proc.poll() is not None:
            log.seek(0)
            err = log.read().decode(errors="replace")
            raise InputError(f"rerun web viewer exited: {err.strip()[-500:]}", path=path)
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex((bind, pending[0])) == 0:
                pending.pop(0)
                continue
        if time.monotonic() > deadline:
            proc.terminate()
            raise InputError(f"rerun web viewer did not listen on {bind}:{pending[0]}", path=path)
        time.sleep(0.1)
    grpc = f"rerun+http://{bind}:{grpc_port}/proxy"
    from urllib.parse import quote

    return proc, f"http://{bind}:{web_port}/?url={quote(grpc, safe='')}"


def view_file(paths: Sequence[str | os.PathLike[str]]) -> int:
    """Open saved recordings in the native viewer; returns its exit code."""
    for p in paths:
        if not Path(p).is_file():
            raise InputError("no such .rrd file", path=p)
    require_display("the native viewer", f"use `tacticli view {Path(paths[0]).name} --web`")
    return subprocess.call([*rerun_executable(), *map(str, paths)])
