"""The live view (``--rrd/--connect`` on ``explore identify`` and ``acquire serial``): a session
over a real pty drawn as it went, read back from the .rrd and from a viewer it streamed to."""

from __future__ import annotations

import signal
import subprocess
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.live.identify import DECISION_TOPIC
from tacticli.records import Movement, Stream, Trial
from tacticli.rig import emulate as em
from tacticli.store import ReadReport, iter_file, read_trials
from tacticli.viz import rerun_executable
from tacticli.viz.readback import active_timeline, blueprint_views, read_rrd

from ..live.helpers import BridgeThread, xu_session
from .browser import free_port
from .test_cli import _listening, _wait_until


@pytest.fixture(scope="module")
def xu(tmp_path_factory):
    return xu_session(tmp_path_factory.mktemp("xu"))


class Viewer:
    """A Rerun server on loopback that saves what it is sent (the viewer ``--connect`` reaches)."""

    def __init__(self, tmp: Path) -> None:
        self.port = free_port()
        self.saved = tmp / "received.rrd"
        self.url = f"rerun+http://127.0.0.1:{self.port}/proxy"
        self.proc = subprocess.Popen(
            [*rerun_executable(), "--port", str(self.port), "--bind", "127.0.0.1",
             "--save", str(self.saved)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        _wait_until(lambda: _listening(self.port) != [], what=f"the viewer on port {self.port}")

    def received(self, path: str, rows: int):
        """The saved stream once entity ``path`` holds ``rows`` rows."""

        def done() -> bool:
            try:
                return self.read()[path].rows.num_rows >= rows
            except Exception:  # not written yet, or cut inside a message
                return False

        _wait_until(done, what=f"{rows} rows of {path} in {self.saved}")
        return self.read()

    def read(self):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a stream being saved has no footer
            return read_rrd(self.saved)

    def close(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=20)


def _time_order(ent, component: str) -> list:
    return ent.values(component, "time")


def test_explore_identify_rrd_is_the_session_as_it_went(xu, tmp_path):
    recorded, _, beliefs = xu
    pools = em.replay_draws(recorded, seed=1, per_object=1, session="day2")
    out, rrd = tmp_path / "live.mcap", tmp_path / "live.rrd"
    viewer = Viewer(tmp_path)
    try:
        with BridgeThread(pools) as b:
            r = CliRunner().invoke(
                cli,
                ["explore", "identify", b.path, "--sensor", "biotac", "--beliefs", str(beliefs),
                 "-o", str(out), "--session", "day2", "--budget", "3", "--threshold", "0.9999",
                 "--rrd", str(rrd), "--connect", viewer.url],
            )  # fmt: skip
        assert r.exit_code == 0, r.output
        rep = ReadReport()
        trials = list(iter_file(out, report=rep))
        decisions = [d for topic, _, d in rep.records if topic == DECISION_TOPIC]
        pdc = np.concatenate([t.streams["biotac/F0"]["pdc"] for t in trials])
        got = viewer.received("/raw/biotac/F0/pdc", len(pdc))
    finally:
        viewer.close()
    c = read_rrd(rrd)
    assert len(decisions) >= 6 and len(trials) >= 6
    classes = sorted(decisions[0]["posterior_after"])
    # the posterior of each presentation, per decision, on `time` and on `movement`
    for p in {d["presentation"] for d in decisions}:
        ds = [d for d in decisions if d["presentation"] == p]
        want = [[ds[0]["posterior_before"][k] for k in classes]]
        want += [[d["posterior_after"][k] for k in classes] for d in ds]
        ent = c[f"/identify/{p}/posterior"]
        assert ent.static["SeriesLines:names"] == classes
        assert ent.values("Scalars:scalars", "movement") == want  # exactly the decisions'
        assert _time_order(ent, "Scalars:scalars") == want
        assert c.timelines(f"/identify/{p}/posterior") >= {"time", "movement"}
    # the bars show each decision's posterior and ranking, in the order they were made
    bars = c["/live/posterior/bars"]
    assert _time_order(bars, "value") == [[d["posterior_after"][k] for k in classes]
                                          for d in decisions]  # fmt: skip
    assert _time_order(bars, "name")[0] == classes
    ranked = _time_order(c["/live/ranking/bars"], "name")
    assert ranked == [[e["pair"] for e in d["ranking"]] for d in decisions]
    claims = [x[0] for x in _time_order(c["/live/claim"], "TextDocument:text")]
    last_claim = [d for d in decisions if d["claim"]][-1]
    assert any(f"claims {last_claim['claim']}" in x for x in claims)
    log = [x[0] for x in _time_order(c["/live/log"], "TextLog:text")]
    # every line on the timeline (a static line would hide the others in the viewer)
    assert "TextLog:text" not in c["/live/log"].static
    assert log[0].startswith("identify session day2 on biotac -> ")
    assert len(log) == len(decisions) + 2 and log[-1].startswith("session ended: ")
    assert "stopped=refused" in log[-1]
    refused = [i for i, d in enumerate(decisions) if d["outcome"] == "refused"]
    assert refused and all("refused" in log[i + 1] for i in refused)
    # the raw signals exactly as the session file holds them, on the session's own clock
    for contents in (c, got):
        ent = contents["/raw/biotac/F0/pdc"]
        np.testing.assert_array_equal(
            ent.array("Scalars:scalars", "trial", "sample_time")[:, 0], pdc
        )
        assert contents.timelines("/raw/biotac/F0/pdc") == {"time", "trial", "sample_time"}
    t_raw = np.asarray(c["/raw/biotac/F0/pdc"].sorted("time").column("time").to_numpy(), "i8")
    t_dec = np.asarray(bars.sorted("time").column("time").to_numpy(), "i8")
    # each decision comes after its trial's frames: the timeline plays as the session went
    done = [i for i, d in enumerate(decisions) if d["outcome"] == "done"]
    ends = np.cumsum([len(t.streams["biotac/F0"]) for t in trials]) - 1
    assert (t_dec[done] > t_raw[ends]).all()
    assert active_timeline(rrd) == "time"
    views = {name for _, name in blueprint_views(rrd)}
    assert {"posterior after the latest movement", "ranking of the next movement",
            "biotac/F0 pdc [counts] vs time", "decision log"} <= views  # fmt: skip
    # the live view redrawn from the session file alone (a kill loses the .rrd, not the MCAP)
    again = tmp_path / "again.rrd"
    r = CliRunner().invoke(cli, ["info", str(out), "--rrd", str(again)])
    assert r.exit_code == 0, r.output
    c2 = read_rrd(again)
    assert _time_order(c2["/live/posterior/bars"], "value") == _time_order(bars, "value")
    assert _time_order(c2["/live/ranking/bars"], "name") == ranked
    np.testing.assert_array_equal(
        c2["/raw/biotac/F0/pdc"].array("Scalars:scalars", "trial", "sample_time")[:, 0], pdc
    )


def cyskin_touches(n: int = 2, seed: int = 1) -> list[Trial]:
    """CySkin at 50 Hz: 30 rest frames, 30 in contact (+200), 30 released."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        tax = 1000 + np.rint(rng.normal(0, 2, (90, 7))).astype(np.int64)
        tax[30:60] += 200 + 50 * i
        t = np.arange(90, dtype=np.int64) * 20_000_000
        out.append(Trial(f"src-{i}", "cyskin", "sponge", Movement("press"),
                         streams={"cyskin/0": Stream(t, {"taxels": tax})}))  # fmt: skip
    return out


def test_acquire_serial_rrd_and_connect_show_the_frames_as_recorded(tmp_path):
    frames = list(em.session_frames(cyskin_touches()))
    pty = em.PtyPort()

    def stream() -> None:
        pty.wait_for_reader(timeout=30)
        em.Emulator(frames, pty.write, speed=np.inf).run()
        pty.wait_closed(timeout=30)

    th = threading.Thread(target=stream, daemon=True)
    out, rrd = tmp_path / "s.mcap", tmp_path / "s.rrd"
    viewer = Viewer(tmp_path)
    try:
        th.start()
        r = CliRunner().invoke(
            cli,
            ["acquire", "serial", pty.path, "--sensor", "cyskin", "-o", str(out),
             "--object", "sponge", "--movement", "press", "--trials", "2", "--trigger", "event",
             "--no-status", "--rrd", str(rrd), "--connect", viewer.url],
        )  # fmt: skip
        assert r.exit_code == 0, r.output
        th.join(30)
        stored = read_trials(out)
        taxels = np.concatenate([t.streams["cyskin/0"]["taxels"] for t in stored])
        got = viewer.received("/raw/cyskin/0/taxels", len(taxels))
    finally:
        viewer.close()
        pty.close()
    assert len(stored) == 2
    c = read_rrd(rrd)
    for contents in (c, got):
        ent = contents["/raw/cyskin/0/taxels"]
        np.testing.assert_array_equal(ent.array("Scalars:scalars", "trial", "sample_time"), taxels)
        assert sorted(set(ent.rows.column("trial").to_pylist())) == [0, 1]
    # one heatmap per trial: its peak frame (the contact), on the trial's time
    heat = c["/raw/cyskin/0/heatmap"].sorted("time")
    assert heat.num_rows == 2
    peak_t = heat.column("time").to_numpy().astype("i8")
    for t_ns, trial in zip(peak_t, stored, strict=True):
        s = trial.streams["cyskin/0"]
        k = int(np.argmax(np.abs(s["taxels"] - s["taxels"][:1]).sum(axis=1)))
        assert 30 <= k < 60 and t_ns == s.t_ns[k]
    texts = [x[0] for x in c["/raw/trials"].values("TextLog:text", "time")]
    assert [x.split(":")[0] for x in texts] == [t.trial_id for t in stored]
    assert active_timeline(rrd) == "time"
    log = [x[0] for x in c["/live/log"].values("TextLog:text", "time")]
    assert log[-1].startswith("session ended:") and "stopped=done" in log[-1]


def test_ctrl_c_mid_trial_still_writes_the_rrd_with_what_came(tmp_path):
    from tacticli.rig import serial as acq
    from tacticli.viz import Sink
    from tacticli.viz.live import LiveView

    class Interrupted(LiveView):
        """Ctrl-C arrives during the 100th frame (as SIGINT does: in the loop's thread)."""

        n = 0

        def on_frame(self, *args) -> None:
            self.n += 1
            if self.n == 100:
                raise KeyboardInterrupt
            super().on_frame(*args)

    frames = list(em.session_frames(cyskin_touches()))
    rrd = tmp_path / "s.rrd"
    with em.PtyPort() as pty:
        port = acq.open_port(pty.path)
        emu = em.Emulator(frames, pty.write, speed=np.inf)
        th = threading.Thread(target=emu.run, daemon=True)
        th.start()
        with Sink(rrd, command="acquire serial") as sink:
            spec = acq.TrialSpec("sponge", Movement("press"))
            res = acq.acquire_serial(port, tmp_path / "s.mcap", [spec] * 2, sensor="cyskin",
                                     session="s", trigger=acq.Trigger("event"),
                                     observer=Interrupted(sink))  # fmt: skip
        port.close()
        th.join(10)
    assert res.stopped == "interrupted"
    kept = read_trials(tmp_path / "s.mcap", partial=True)
    assert [t.complete for t in kept] == [True, False]  # cut 10 frames into the second trial
    taxels = np.concatenate([t.streams["cyskin/0"]["taxels"] for t in kept])
    c = read_rrd(rrd)
    got = c["/raw/cyskin/0/taxels"].array("Scalars:scalars", "trial", "sample_time")
    # every frame the view was told of (the 100th was written, then Ctrl-C came)
    assert len(taxels) == 100
    np.testing.assert_array_equal(got, taxels[:99])
    assert "stopped=interrupted" in c["/live/log"].values("TextLog:text", "time")[-1][0]
