"""Shared data and viewers for the CLI option tests (issue 19 part 4).

``cyskin_dir`` / ``biotac_file`` are small simulated recordings (two sessions each), made once
per worker; ``viz`` runs a command with ``--rrd``, ``--connect`` and ``--spawn`` at once and
checks that both viewers received exactly the recording the ``.rrd`` holds.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

from tacticli.cli.main import cli


def invoke(*args: object, ok: bool = True, input: str | None = None) -> Result:
    """Run ``tacticli ARGS`` (``input`` on stdin); with ``ok`` assert it exits 0."""
    res = CliRunner().invoke(cli, [str(a) for a in args], input=input)
    if ok:
        assert res.exit_code == 0, res.output + repr(res.exception)
    return res


# --- small recordings ----------------------------------------------------------------------


@pytest.fixture(scope="session")
def cyskin_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of two CySkin sessions (day1, day2): 4 objects x (a0, a1) x (0mm, 3mm) x 3."""
    from tacticli.sim import SCIMECA2020_OBJECTS, simulate_cyskin, sinusoid_grid
    from tacticli.store import write_session

    root = tmp_path_factory.mktemp("cyskin")
    moves = sinusoid_grid(Ax=(0.0, 2.5), Ay=(0.0,))
    for k, day in enumerate(("day1", "day2")):
        trials = simulate_cyskin(
            SCIMECA2020_OBJECTS[:4], moves, ("0mm", "3mm"), repeats=3, seed=k, session=day
        )
        write_session(root / f"{day}.mcap", list(trials))
    return root


@pytest.fixture(scope="session")
def cyskin_table(cyskin_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``encode pca`` (2 components) of ``cyskin_dir``."""
    out = tmp_path_factory.mktemp("cyskin-table") / "c.parquet"
    invoke("encode", "pca", cyskin_dir, "-o", out)
    return out


@pytest.fixture(scope="session")
def cyskin_beliefs(cyskin_table: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``fit --task texture`` of ``cyskin_table`` (4 pairs)."""
    out = tmp_path_factory.mktemp("cyskin-beliefs") / "texture.beliefs.json"
    invoke("fit", cyskin_table, "--task", "texture", "-o", out)
    return out


@pytest.fixture(scope="session")
def biotac_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Xu's rig on copper, foam and wood: press and static, 2 trials, 2 sessions (24 trials)."""
    from tacticli.sim import XU2013_OBJECTS, simulate_biotac, xu_movements
    from tacticli.store import write_session

    objs = [o for o in XU2013_OBJECTS if o.name in ("copper", "foam", "wood")]
    trials = simulate_biotac(objs, xu_movements(["press", "static"]), trials=2, sessions=2)
    out = tmp_path_factory.mktemp("biotac") / "xu.mcap"
    write_session(out, list(trials))
    return out


# --- viewers: --connect and --spawn ---------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Receiver:
    """A headless Rerun server on loopback that saves every recording it is sent."""

    port: int
    saved: Path
    proc: subprocess.Popen

    @property
    def url(self) -> str:
        return f"rerun+http://127.0.0.1:{self.port}/proxy"


def _start_receiver(saved: Path) -> Receiver:
    from tacticli.viz import rerun_executable

    port = free_port()
    proc = subprocess.Popen(
        [*rerun_executable(), "--port", str(port), "--bind", "127.0.0.1", "--save", str(saved)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while True:  # a readiness wait: the port accepts connections
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                break
        assert proc.poll() is None, "the rerun server exited"
        assert time.monotonic() < deadline, f"rerun server not listening on {port}"
        time.sleep(0.05)
    return Receiver(port, saved, proc)


def rows_by_entity(path: Path, recording_id: str | None = None) -> dict[str, int] | None:
    """Temporal rows per entity path (0: static only) of one recording of an ``.rrd`` file (the
    first, or the one with ``recording_id``); None if the file holds no such recording yet.
    (A server merges static chunks, so their count is no measure.)"""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a stream still being saved has no footer yet
        try:
            reader = RrdReader(path)
            recs = [
                r
                for r in reader.recordings()
                if recording_id is None or r.recording_id == recording_id
            ]
            if not recs:
                return None
            out: dict[str, int] = {}
            for chunk in reader.stream(store=recs[0]).collect().stream():
                n = 0 if chunk.is_static else chunk.to_record_batch().num_rows
                out[chunk.entity_path] = out.get(chunk.entity_path, 0) + n
            return out
        except Exception:  # written up to a partial message
            return None


@pytest.fixture(scope="session")
def receivers(tmp_path_factory: pytest.TempPathFactory):
    """Two servers: one for ``--connect`` URLs, one standing in for the viewer ``--spawn``
    opens (a native window needs a display; the server receives the same stream)."""
    root = tmp_path_factory.mktemp("receivers")
    started = []
    try:
        for name in ("connect", "spawn"):
            started.append(_start_receiver(root / f"{name}.rrd"))
        yield tuple(started)
    finally:
        for r in started:
            r.proc.send_signal(signal.SIGINT)
            try:
                r.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                r.proc.kill()


class Viz:
    """Run a command with ``--rrd FILE --connect URL --spawn`` and read the file back."""

    def __init__(self, tmp: Path, connect: Receiver, spawn: Receiver) -> None:
        self.tmp, self.connect, self.spawn = tmp, connect, spawn

    def run(self, *args: object, name: str = "out.rrd", stream: bool = True, input=None):
        """The command's ``RrdContents``; with ``stream`` (the default) it also checks that
        both viewers received exactly the file's recording."""
        from tacticli.viz.readback import read_rrd

        rrd = self.tmp / name
        extra = ["--rrd", rrd]
        if stream:
            extra += ["--connect", self.connect.url, "--spawn"]
        res = invoke(*args, *extra, input=input)
        assert f"wrote {rrd}" in res.stderr
        contents = read_rrd(rrd)
        if stream:
            want = rows_by_entity(rrd)
            assert want, rrd
            for r in (self.connect, self.spawn):
                deadline = time.monotonic() + 60
                while rows_by_entity(r.saved, contents.recording_id) != want:
                    assert time.monotonic() < deadline, f"{r.saved} never got {want}"
                    time.sleep(0.1)
        contents.stdout = res.stdout  # type: ignore[attr-defined]
        contents.stderr = res.stderr  # type: ignore[attr-defined]
        return contents


@pytest.fixture
def viz(tmp_path: Path, receivers, monkeypatch: pytest.MonkeyPatch) -> Viz:
    """``--spawn`` goes through tacticli's own path (display check, ``rerun.spawn`` on the
    spawn port, a gRPC sink to it); only the viewer process is the headless spawn receiver."""
    import rerun

    from tacticli.viz import Sink

    connect, spawn = receivers
    calls = []

    def fake_spawn(*, port: int, connect: bool = True, **kw) -> None:
        assert port == spawn.port and connect is False  # tacticli streams to it itself
        calls.append(port)

    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(rerun, "spawn", fake_spawn)
    monkeypatch.setitem(Sink.__init__.__kwdefaults__, "spawn_port", spawn.port)
    return Viz(tmp_path, connect, spawn)
