"""Acquisition over a real pty pair: emulator -> pty -> reader -> MCAP, checked frame by frame."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.cli.serial import serial as serial_cmd
from tacticli.errors import InputError
from tacticli.records import Movement, Stream, Trial
from tacticli.rig import emulate as em
from tacticli.rig import serial as acq
from tacticli.rig import tsf
from tacticli.store import iter_file, read_trials, validate, write_session


def biotac_trials(
    n: int = 3, frames: int = 300, seed: int = 0, twelve_bit: bool = True
) -> list[Trial]:
    """Random BioTac trials: two fingers at 100 Hz and a displacement stream (f32 values)."""
    rng = np.random.default_rng(seed)
    top = 4096 if twelve_bit else 65536
    out = []
    for i in range(n):
        t = np.arange(frames, dtype=np.int64) * 10_000_000
        streams = {}
        for finger, shift in (("F0", 0), ("F1", 2_000_000)):
            streams[f"biotac/{finger}"] = Stream(
                t + shift,
                {
                    "electrodes": rng.integers(0, top, (frames, 19)),
                    "pdc": rng.integers(0, top, frames),
                    "tac": rng.integers(0, top, frames),
                    "tdc": rng.integers(0, top, frames),
                    "pac": rng.integers(0, top, (frames, 22)),
                },
            )
        disp = rng.normal(0, 5, (frames // 2, 3)).astype(np.float32).astype(np.float64)
        streams["robot/displacement"] = Stream(t[::2] + 5_000_000, {"disp_mm": disp})
        out.append(Trial(f"src-{i}", "biotac", "copper", Movement("static"), streams=streams))
    return out


def cyskin_contact_trials(n: int = 3, seed: int = 1) -> list[Trial]:
    """CySkin at 50 Hz: 50 rest frames (noise 2 counts), 50 in contact (+200), 50 released."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        tax = 1000 + np.rint(rng.normal(0, 2, (150, 7))).astype(np.int64)
        tax[50:100] += 200
        t = np.arange(150, dtype=np.int64) * 20_000_000
        out.append(
            Trial(
                f"src-{i}",
                "cyskin",
                "sponge",
                Movement("press"),
                streams={"cyskin/0": Stream(t, {"taxels": tax})},
            )
        )
    return out


def run_session(frames, specs, *, sensor, faults=None, speed=np.inf, line_mode=False, **kw):
    """Emulator thread -> pty -> acquire_serial into an MCAP; returns (result, emulator stats)."""
    path = kw.pop("output")
    with em.PtyPort() as pty:
        port = acq.open_port(pty.path)  # open before streaming: pyserial flushes on open
        emu = em.Emulator(frames, pty.write, speed=speed, faults=faults, line_mode=line_mode)
        th = threading.Thread(target=emu.run, daemon=True)
        th.start()
        result = acq.acquire_serial(port, path, specs, sensor=sensor, session="s", **kw)
        port.close()
        th.join(10)
        assert not th.is_alive()
    return result, emu.stats


def by_stream(frames: list[em.WireFrame]) -> dict[str, list[em.WireFrame]]:
    out: dict[str, list[em.WireFrame]] = {}
    for f in frames:
        if f.type != tsf.EVENT:
            out.setdefault(acq.stream_name(f.type, f.sensor), []).append(f)
    return out


def stored_rows(stream: Stream, name: str) -> list[tuple]:
    if name.startswith("biotac"):
        words = np.column_stack(
            [stream["electrodes"], stream["pdc"], stream["tac"], stream["tdc"], stream["pac"]]
        )
        return [tuple(r) for r in words.tolist()]
    if name.startswith("cyskin"):
        return [tuple(r) for r in stream["taxels"].tolist()]
    return [tuple(r) for r in stream["disp_mm"].tolist()]


def test_every_intact_frame_arrives_bit_exactly_and_faults_are_counted_exactly(tmp_path):
    trials = biotac_trials()
    # Sequence numbers wrap after 136 frames, device time 1.5 s into the first trial.
    frames = list(
        em.session_frames(trials, raw_spi=True, seq_start=65400, device_start_us=2**32 - 1_500_000)
    )
    faults = em.Faults(junk_rate=0.03, flip_rate=0.03, drop_rate=0.03, seed=11)
    out = tmp_path / "s.mcap"
    specs = [acq.TrialSpec("copper", Movement("static"))] * 3
    result, st = run_session(
        frames, specs, sensor="biotac", faults=faults, output=out, trigger=acq.Trigger(mode="event")
    )
    assert result.stopped == "done" and result.trials == ["s-001", "s-002", "s-003"]
    assert st.dropped > 10 and st.flipped > 10 and st.junk > 10
    # Faults are counted exactly: a lost frame is a sequence gap, a junk or broken byte skipped.
    p = result.parser
    assert p["lost"] == em.expected_lost(frames, st.faulted)
    assert p["skipped_bytes"] == st.junk_bytes + st.flipped_bytes
    assert p["malformed"] == 0 and p["seq_resets"] == 0
    assert p["frames"] == len(em.expected_frames(frames, st.faulted))
    # ... and nothing else is lost: the file holds exactly the intact frames, bit for bit.
    got = read_trials(out)
    assert [t.trial_id for t in got] == result.trials
    for trial, src in zip(got, trials, strict=True):
        want = by_stream(
            [f for f in em.expected_frames(frames, st.faulted) if f.trial_id == src.trial_id]
        )
        assert set(trial.streams) == set(want) == {"biotac/F0", "biotac/F1", "robot/displacement"}
        for name, wfs in want.items():
            s = trial.streams[name]
            assert stored_rows(s, name) == [f.value for f in wfs], name
            # Device time survives the u32 wrap: stored differences equal the sent ones exactly.
            sent_us = np.array([f.device_us for f in wfs], np.int64)
            assert np.array_equal(np.diff(s.device_t_ns), np.diff(sent_us) * 1000)
            assert (np.diff(s.device_t_ns) > 0).all()
    assert any(f.device_us >= 2**32 for f in frames) and any(f.device_us < 2**32 for f in frames)
    assert max(f.seq for f in frames) > 65536  # sent numbers wrapped on the wire


def test_contact_trigger_cuts_pre_roll_and_duration_from_onset(tmp_path):
    trials = cyskin_contact_trials()
    frames = list(em.session_frames(trials, gap_s=0.2))
    out = tmp_path / "c.mcap"
    specs = [acq.TrialSpec("sponge", Movement("press"), labels={"stiffness": "soft"})] * 3
    trig = acq.Trigger(mode="contact", duration_s=0.5, k_sigma=5, baseline_frames=30, pre_s=0.1)
    result, _ = run_session(frames, specs, sensor="cyskin", output=out, trigger=trig)
    assert result.stopped == "done" and len(result.trials) == 3
    got = read_trials(out)
    data = [f for f in frames if f.type == tsf.CYSKIN]
    for k, trial in enumerate(got):
        # Onset is frame 50 of source trial k (the +200 step); keep [onset - 0.1 s, onset + 0.5 s).
        onset = [f for f in data if f.trial_id == f"src-{k}"][50].device_us
        want = [f.value for f in data if onset - 100_000 <= f.device_us < onset + 500_000]
        assert len(want) == 30  # frames 45..74 at 50 Hz
        assert stored_rows(trial.streams["cyskin/0"], "cyskin/0") == want
        assert trial.labels == {"stiffness": "soft"} and trial.object == "sponge"


def test_biotac_contact_on_pdc_and_fixed_duration_trials(tmp_path):
    rng = np.random.default_rng(3)
    t = np.arange(400, dtype=np.int64) * 10_000_000
    words = {
        "electrodes": rng.integers(1000, 3000, (400, 19)),
        "pdc": 2000 + np.rint(rng.normal(0, 3, 400)).astype(np.int64),
        "tac": rng.integers(0, 4096, 400),
        "tdc": rng.integers(0, 4096, 400),
        "pac": rng.integers(0, 4096, (400, 22)),
    }
    words["pdc"][200:] += 300  # contact at frame 200 (2.00 s)
    trial = Trial(
        "src", "biotac", "foam", Movement("press"), streams={"biotac/F0": Stream(t, words)}
    )
    frames = list(em.session_frames([trial], events=False))
    spec = [acq.TrialSpec("foam", Movement("press"))]
    trig = acq.Trigger(mode="contact", duration_s=0.5, baseline_frames=100, pre_s=0.0)
    result, _ = run_session(frames, spec, sensor="biotac", output=tmp_path / "b.mcap", trigger=trig)
    (got,) = read_trials(tmp_path / "b.mcap")
    assert np.array_equal(got.streams["biotac/F0"]["pdc"], words["pdc"][200:250])
    # Fixed duration from the first frame: 0.73 s -> frames 0..72 of every stream.
    dur = acq.Trigger(mode="duration", duration_s=0.73)
    result, _ = run_session(
        frames, spec * 2, sensor="biotac", output=tmp_path / "d.mcap", trigger=dur
    )
    a, b = read_trials(tmp_path / "d.mcap")
    assert np.array_equal(a.streams["biotac/F0"]["pdc"], words["pdc"][:73])
    assert np.array_equal(b.streams["biotac/F0"]["pdc"], words["pdc"][73:146])  # back to back
    assert result.frames_idle == 0


def test_line_mode_counts_junk_lines_and_keeps_every_intact_line(tmp_path):
    trials = cyskin_contact_trials(n=2)
    frames = list(em.csv_lines(trials))
    faults = em.Faults(junk_rate=0.05, drop_rate=0.02, seed=2)
    spec = [acq.TrialSpec("sponge", Movement("press"))]
    trig = acq.Trigger(mode="duration", duration_s=100.0)
    result, st = run_session(
        frames,
        spec,
        sensor="cyskin",
        faults=faults,
        line_mode=True,
        output=tmp_path / "l.mcap",
        trigger=trig,
        fmt="csv",
        idle_timeout=0.5,
    )
    assert st.junk > 5 and st.dropped > 2
    assert result.parser["bad_lines"] == st.junk
    # the stream ended before the trial's 100 s: kept, flagged as cut short
    assert read_trials(tmp_path / "l.mcap") == []
    (got,) = read_trials(tmp_path / "l.mcap", partial=True)
    assert not got.complete
    want = [f.value for f in em.expected_frames(frames, st.faulted)]
    assert stored_rows(got.streams["cyskin/0"], "cyskin/0") == want


PLAN = """
session: day2
sensor: biotac
movements:
  hold: {kind: static, params: {force_n: 1.0}, duration_s: 0.3}
trials:
  - {object: copper, movement: hold, labels: {material: metal}, duration_s: 0.3}
  - {object: foam, movement: hold, morphology: bare, repeats: 2, duration_s: 0.3}
"""


def test_plan_with_operator_prompts_redo_and_quit(tmp_path):
    plan = tmp_path / "plan.yaml"
    plan.write_text(PLAN)
    trials = biotac_trials(n=4, frames=300)
    frames = list(em.session_frames(trials, events=False, gap_s=0.0))
    out = tmp_path / "p.mcap"
    with em.PtyPort() as pty:
        emu = em.Emulator(frames, pty.write, speed=5.0)
        th = threading.Thread(target=emu.run, daemon=True)

        def start_when_open() -> None:
            pty.wait_for_reader(timeout=10, settle_s=0.3)
            th.start()

        starter = threading.Thread(target=start_when_open, daemon=True)
        starter.start()
        # Enter, redo, Enter (copper again), Enter (foam), q
        r = CliRunner().invoke(
            serial_cmd,
            [pty.path, "--plan", str(plan), "-o", str(out), "--json", "--no-status"],
            input="\nr\n\n\nq\n",
        )
        starter.join(10)
        th.join(10)
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    assert res["stopped"] == "quit" and res["discarded"] == ["day2-001"]
    assert r.stderr.count("Enter: start") == 5 and "[1/3] copper / hold / none" in r.stderr
    got = read_trials(out)
    # the redone trial stays on disk, flagged; readers skip it
    assert [t.trial_id for t in got] == ["day2-002", "day2-003"]
    assert [t.object for t in got] == ["copper", "foam"]
    assert got[0].labels == {"material": "metal"} and got[0].movement.duration_s == 0.3
    assert got[1].morphology.id == "bare" and got[1].session == "day2"
    [rep] = validate(out)
    assert rep.intact and rep.trials_discarded == 1
    sent = by_stream(frames)
    for t in got:
        for name, s in t.streams.items():
            # Each trial is a contiguous run of sent frames, bit-exact, lasting just under 0.3 s.
            rows = stored_rows(s, name)
            first = [f.value for f in sent[name]].index(rows[0])
            assert rows == [f.value for f in sent[name][first : first + len(rows)]]
            span = s.device_t_ns[-1] - s.device_t_ns[0]
            assert 0.25e9 <= span < 0.3e9


def test_plan_errors_name_the_file_and_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("trials:\n  - {object: copper}\n")
    with pytest.raises(InputError, match=r"bad.yaml: trials\[0\].movement"):
        acq.load_plan(bad)
    bad.write_text("trials:\n  - {object: copper, movement: m, repeats: 0}\n")
    with pytest.raises(InputError, match=r"trials\[0\].repeats"):
        acq.load_plan(bad)
    r = CliRunner().invoke(
        serial_cmd, ["/dev/null", "-o", str(tmp_path / "x.mcap"), "--sensor", "biotac"]
    )
    assert isinstance(r.exception, InputError) and "--object" in str(r.exception)


def test_emulate_cli_errors():
    r = CliRunner().invoke(cli, ["emulate", "--port", "pty"])
    assert r.exit_code == 2 and "SENSOR" in r.output
    r = CliRunner().invoke(cli, ["emulate", "biotac", "--speed", "fast"])
    assert r.exit_code == 2 and "--speed" in r.output


def test_emulate_no_wait_without_a_reader_finishes():
    # no one ever opens the pty: a rig streams into the void, and the emulator ends
    r = CliRunner().invoke(
        cli, ["emulate", "biotac", "--no-wait", "--trials", "1", "--speed", "max", "--json"]
    )
    assert r.exit_code == 0, r.output
    stats = json.loads(r.output[r.output.index("{") :])
    assert stats["stopped"] == "done" and stats["sent"] == stats["frames"] > 0


def _wait_for(pred, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.1)


def _recording(out):
    """The file a live acquisition into ``out`` is writing (renamed onto ``out`` when done)."""
    found = sorted(out.parent.glob(out.name + ".*.partial"))
    return found[0] if found else None


def test_killed_acquisition_leaves_a_file_that_recover_restores(tmp_path):
    trials = biotac_trials(n=3, frames=400, seed=5)
    src = tmp_path / "src.mcap"
    write_session(src, trials)
    out = tmp_path / "live.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    emu = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tacticli.cli.main",
            "emulate",
            "--from",
            str(src),
            "--speed",
            "3",
            "--idle",
            "0",
            "--gap",
            "0.5",
        ],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        path = emu.stdout.readline().split()[-1]
        code = "from tacticli.cli.serial import serial; serial()"
        reader = subprocess.Popen(
            [
                sys.executable,
                "-c",
                code,
                path,
                "--sensor",
                "biotac",
                "-o",
                str(out),
                "--object",
                "copper",
                "--movement",
                "static",
                "--trials",
                "3",
                "--trigger",
                "event",
                "--no-status",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )

        def seen():
            rec = _recording(out)
            if rec is None or rec.stat().st_size < 100:
                return []
            return list(iter_file(rec, partial=True))

        # Kill once the flushed part of the file shows trial 1 done and trial 2 under way.
        _wait_for(lambda: len(seen()) >= 2)
        before = seen()
        reader.send_signal(signal.SIGKILL)
        reader.wait(10)
    finally:
        emu.terminate()
        emu.wait(10)
    # the killed recording is the partial file beside the target; the target was never touched
    partial = _recording(out)
    assert partial is not None and not out.exists()
    r = CliRunner().invoke(cli, ["recover", str(partial), "-o", str(tmp_path / "fixed.mcap")])
    assert r.exit_code == 0, r.output
    fixed = read_trials(tmp_path / "fixed.mcap", partial=True)
    assert len(fixed) == len(before) >= 2
    assert fixed[0].complete and not fixed[-1].complete
    # Everything the killed reader had flushed is back, bit-exactly, in the order it was sent.
    assert sum(len(s) for s in fixed[-1].streams.values()) >= sum(
        len(s) for s in before[1].streams.values()
    )
    for rec, srct in zip(fixed, trials, strict=False):
        for name, s in rec.streams.items():
            want = srct.streams[name]
            n = len(s)
            assert n == len(want) or not rec.complete
            if name.startswith("biotac"):
                for k in ("electrodes", "pdc", "tac", "tdc", "pac"):
                    assert np.array_equal(s[k], np.asarray(want[k])[:n])
            else:
                assert np.array_equal(s["disp_mm"], want["disp_mm"][:n])


def test_emulator_writes_whole_frames_and_stops_when_the_reader_leaves():
    frames = list(em.session_frames(biotac_trials(n=1, frames=50)))
    with em.PtyPort() as pty:
        port = acq.open_port(pty.path)
        emu = em.Emulator(frames * 200, pty.write, speed=np.inf)
        th = threading.Thread(target=emu.run, daemon=True)
        th.start()
        parser = tsf.FrameParser()
        got: list[tsf.Frame] = []
        while len(got) < 500:
            got += parser.feed(port.read(4096), 0)
        port.close()
        th.join(10)
    assert emu.stats.stopped == "reader closed" and emu.stats.sent < len(frames) * 200
    assert [f.value for f in got[: len(frames)]] == [f.value for f in frames]


def test_results_are_written_with_the_session_metadata(tmp_path: Path):
    frames = list(em.session_frames(cyskin_contact_trials(n=1)))
    spec = [acq.TrialSpec("sponge", Movement("press"))]
    run_session(
        frames, spec, sensor="cyskin", output=tmp_path / "m.mcap", trigger=acq.Trigger("event")
    )
    reports: list = []
    from tacticli.store import iter_trials

    (t,) = list(iter_trials(tmp_path / "m.mcap", reports=reports))
    assert reports[0].intact and t.source.startswith("serial:")
    assert (
        reports[0].sessions[0]["sensor"] == "cyskin"
        and reports[0].sessions[0]["trigger"] == "event"
    )


class CountingPort:
    """A pyserial port that counts the bytes read through it."""

    def __init__(self, port) -> None:
        self.p, self.n, self.port = port, 0, port.port

    def read(self, k: int = 1) -> bytes:
        data = self.p.read(k)
        self.n += len(data)
        return data

    @property
    def in_waiting(self) -> int:
        return self.p.in_waiting

    def cancel_read(self) -> None:
        self.p.cancel_read()

    def close(self) -> None:
        self.p.close()


def test_closed_port_mid_trial_ends_the_trial_and_finishes_the_file(tmp_path):
    trials = biotac_trials(n=1, frames=300)
    frames = list(em.session_frames(trials))
    out = tmp_path / "closed.mcap"
    pty = em.PtyPort()
    port = CountingPort(acq.open_port(pty.path))

    def half_then_close() -> None:
        st = em.Emulator(frames[: len(frames) // 2], pty.write, speed=np.inf).run()
        _wait_for(lambda: port.n == st.bytes)  # the reader has every byte: pull the plug
        pty.close()

    th = threading.Thread(target=half_then_close, daemon=True)
    th.start()
    spec = [acq.TrialSpec("copper", Movement("static"))]
    result = acq.acquire_serial(
        port, out, spec, sensor="biotac", session="s", trigger=acq.Trigger("event")
    )
    th.join(10)
    assert result.stopped == "closed" and result.trials == ["s-001"]
    from tacticli.store import validate

    (rep,) = validate(out)
    # the file is whole; the trial the closing port cut is kept but flagged incomplete
    assert rep.finished and rep.trials_ok == 0 and rep.trials_partial == 1
    assert read_trials(out) == []
    (got,) = read_trials(out, partial=True)
    assert not got.complete
    sent = by_stream(frames[: len(frames) // 2])
    for name, s in got.streams.items():
        assert stored_rows(s, name) == [f.value for f in sent[name]]


def test_ctrl_c_finishes_the_file(tmp_path):
    src = tmp_path / "src.mcap"
    write_session(src, biotac_trials(n=2, frames=400, seed=8))
    out = tmp_path / "int.mcap"
    emu = subprocess.Popen(
        [sys.executable, "-m", "tacticli.cli.main", "emulate", "--from", str(src), "--speed", "2"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        path = emu.stdout.readline().split()[-1]
        reader = subprocess.Popen(
            [sys.executable, "-c", "from tacticli.cli.serial import serial; serial()", path,
             "--sensor", "biotac", "-o", str(out), "--object", "copper", "--movement", "static",
             "--trials", "2", "--trigger", "event", "--no-status", "--json"],
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        _wait_for(lambda: (rec := _recording(out)) is not None and rec.stat().st_size > 20_000)
        reader.send_signal(signal.SIGINT)
        stdout, _ = reader.communicate(timeout=20)
    finally:
        emu.terminate()
        emu.wait(10)
    assert json.loads(stdout)["stopped"] == "interrupted"
    assert reader.returncode == 130  # interrupted: not a success, whatever was saved
    from tacticli.store import validate

    (rep,) = validate(out)
    # the trial under way when Ctrl-C came is kept, flagged incomplete
    assert rep.finished and not rep.chunks_damaged and rep.trials_ok + rep.trials_partial >= 1
    assert rep.trials_partial == 1


def test_simulated_sources_filter_and_name_what_is_wrong():
    (t,) = em.simulated_trials("biotac", 1, "copper", "static", seed=0)
    assert t.object == "copper" and t.movement.id == "static" and "biotac/F0" in t.streams
    with pytest.raises(InputError, match="unknown simulated object 'gold'"):
        em.simulated_trials("biotac", 1, "gold")
    with pytest.raises(InputError, match="--movement"):
        em.simulated_trials("biotac", 1, None, "wiggle")
