"""--rrd / --spawn / --connect on commands, and ``tacticli view``."""

from __future__ import annotations

import signal
import subprocess
import time
import warnings
from pathlib import Path

import click
import numpy as np
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.cli.viz import VizTarget, viz_options
from tacticli.store import read_trials
from tacticli.viz import rerun_executable
from tacticli.viz.readback import read_rrd

from .browser import free_port


@click.command()
@click.argument("n", type=int)
@viz_options
def toy(n: int, viz: VizTarget) -> None:
    """A results-producing command: logs n scalars."""

    def log(sink, n: int) -> None:
        import rerun as rr

        sink.rec.send_columns(
            "/toy",
            indexes=[rr.TimeColumn("trial", sequence=np.arange(n))],
            columns=rr.Scalars.columns(scalars=np.arange(n) * 2.0),
        )

    click.echo(f"bool={bool(viz)}")
    viz.log("toy", log, n)


def test_viz_options_hand_the_command_one_target(tmp_path: Path) -> None:
    r = CliRunner().invoke(toy, ["3"])
    assert r.exit_code == 0 and "bool=False" in r.output
    out = tmp_path / "toy.rrd"
    r = CliRunner().invoke(toy, ["4", "--rrd", str(out)])
    assert r.exit_code == 0, r.output
    np.testing.assert_array_equal(
        read_rrd(out)["/toy"].array("Scalars:scalars", "trial")[:, 0], [0, 2, 4, 6]
    )
    help_text = CliRunner().invoke(toy, ["--help"]).output
    for opt in ("--rrd PATH", "--spawn", "--connect URL"):
        assert opt in help_text


def test_bad_connect_url_is_a_one_line_error(cyskin_file: Path) -> None:
    r = CliRunner().invoke(cli, ["info", str(cyskin_file), "--connect", "localhost:9876"])
    assert r.exit_code == 2
    assert "--connect" in r.output and "Traceback" not in r.output


def test_rrd_in_missing_folder_is_an_error(tmp_path: Path, cyskin_file: Path) -> None:
    r = CliRunner().invoke(cli, ["info", str(cyskin_file), "--rrd", str(tmp_path / "no" / "x.rrd")])
    assert r.exit_code == 2 and "folder does not exist" in r.output


def test_connect_streams_to_a_running_viewer_server(tmp_path: Path, cyskin_file: Path) -> None:
    """A real Rerun server on loopback records what ``--connect`` sends; --rrd tees the same."""
    port = free_port()
    received = tmp_path / "received.rrd"
    proc = subprocess.Popen(
        [*rerun_executable(), "--port", str(port), "--bind", "127.0.0.1", "--save", str(received)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    stored = np.concatenate([t.streams["cyskin/0"]["taxels"] for t in read_trials(cyskin_file)])

    def received_all() -> bool:
        try:
            c = read_rrd(received)
            got = c["/raw/cyskin/0/taxels"].array("Scalars:scalars", "trial", "sample_time")
        except Exception:  # not written yet, or written up to a partial message
            return False
        return got.shape == stored.shape

    try:
        _wait_until(lambda: _listening(port) != [], what=f"the viewer server on port {port}")
        local = tmp_path / "local.rrd"
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        r = CliRunner().invoke(
            cli, ["info", str(cyskin_file), "--connect", url, "--rrd", str(local)]
        )
        assert r.exit_code == 0, r.output
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a stream being saved has no footer yet
            _wait_until(received_all, what=f"every frame in {received}")
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a saved stream has no footer
        for path in (received, local):
            c = read_rrd(path)
            np.testing.assert_array_equal(
                c["/raw/cyskin/0/taxels"].array("Scalars:scalars", "trial", "sample_time"), stored
            )


def test_view_needs_an_existing_file(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["view", str(tmp_path / "missing.rrd")])
    assert r.exit_code == 2 and "does not exist" in r.output


def _wait_until(condition, *, what: str, timeout: float = 60.0) -> None:
    """Poll ``condition`` until it holds (a readiness wait, never a fixed sleep)."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def _listening(port: int) -> list[str]:
    """Addresses listening on ``port`` (from /proc/net/tcp and tcp6; state 0A = LISTEN)."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hexport = local.split(":")
            if state == "0A" and int(hexport, 16) == port:
                out.append(
                    ".".join(str(b) for b in reversed(bytes.fromhex(addr)))
                    if len(addr) == 8
                    else addr
                )
    return out


def test_serve_web_listens_on_loopback_only(tmp_path: Path, cyskin_file: Path) -> None:
    import urllib.request

    from tacticli.viz import serve_web

    out = tmp_path / "w.rrd"
    assert CliRunner().invoke(cli, ["info", str(cyskin_file), "--rrd", str(out)]).exit_code == 0
    web, grpc = free_port(), free_port()
    proc, url = serve_web(out, web_port=web, grpc_port=grpc)
    try:
        assert url.startswith(
            f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
        )
        page = urllib.request.urlopen(url, timeout=10).read().decode()
        assert "<title>Rerun Viewer</title>" in page and "re_viewer.js" in page
        for port in (web, grpc):
            assert _listening(port) == ["127.0.0.1"]
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_view_web_serves_until_stopped(tmp_path: Path, cyskin_file: Path) -> None:
    import os
    import sys
    import urllib.request

    out = tmp_path / "v.rrd"
    assert CliRunner().invoke(cli, ["info", str(cyskin_file), "--rrd", str(out)]).exit_code == 0
    web, grpc = free_port(), free_port()
    cmd = [sys.executable, "-m", "tacticli", "view", str(out), "--web", "--no-browser"]
    cmd += ["--web-port", str(web), "--grpc-port", str(grpc)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env={**os.environ})
    try:
        line = proc.stdout.readline()
        assert line.startswith(f"serving {out} at http://127.0.0.1:{web}/")
        assert (
            "Rerun Viewer"
            in urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10).read().decode()
        )
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    # the server goes with it (the kernel may take a moment to close the sockets)
    _wait_until(lambda: _listening(web) == [] and _listening(grpc) == [], what="ports closed")


def test_view_without_a_display_points_at_web(
    tmp_path: Path, cyskin_file: Path, monkeypatch
) -> None:
    rrd = tmp_path / "raw.rrd"
    assert CliRunner().invoke(cli, ["info", str(cyskin_file), "--rrd", str(rrd)]).exit_code == 0
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    r = CliRunner().invoke(cli, ["view", str(rrd)])
    assert r.exit_code != 0 and "Traceback" not in r.output
    (line,) = r.output.strip().splitlines()
    assert "no display" in line and "tacticli view raw.rrd --web" in line
    r = CliRunner().invoke(cli, ["info", str(cyskin_file), "--spawn"])
    assert r.exit_code != 0 and "no display" in r.output and "--web" in r.output
