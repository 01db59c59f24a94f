"""BioTac SP over the wire (issue 15): an SP recording with absent channels, emulated into a pty
as type-0x04 frames and acquired from it, reads back equal to its source, encodes and replays;
its Rerun recording shows 24 electrodes and only the channels present."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from mcap.reader import make_reader

from tacticli.cli.main import cli
from tacticli.records import Movement, Stream, Trial
from tacticli.rig import emulate as em
from tacticli.rig import serial as acq
from tacticli.rig import tsf
from tacticli.store import read_trials, write_session
from tacticli.viz.readback import read_rrd
from tests.rig.test_serial import run_session

OBJECTS = ("mug", "cup", "box")
PRESENT = {"electrodes", "pdc", "pac"}  # no TAC, no TDC: a bridge that reads only these


def sp_trials(per_object: int = 4, n: int = 100, seed: int = 0) -> list[Trial]:
    """24 electrodes, PDC and 2 PAC samples a frame at 100 Hz, plus a displacement stream: PDC
    steps up at frame 20 (the contact onset), the probe and the electrodes ramp over 0.2 s and
    hold, by a depth that tells the objects apart. The hold outlasts the encoder's 0.5 s
    read-out window, so the features do not hang on receive times (which bunch the frames that
    came in one read, more so on a loaded machine)."""
    rng = np.random.default_rng(seed)
    out = []
    k0 = 1_700_000_000 * 10**9
    press = np.clip((np.arange(n) - 20) / 20, 0, 1)[:, None]
    for rep in range(per_object):
        for k, obj in enumerate(OBJECTS):
            rest = rng.integers(1500, 2500, 24)
            depth = (40 + 30 * k) * np.linspace(0.2, 1.0, 24)
            e = rest + press * depth + rng.normal(0, 2, (n, 24))
            t = k0 + np.arange(n, dtype=np.int64) * 10_000_000
            k0 = int(t[-1]) + 10**9
            on = np.arange(n) >= 20
            pdc = 2000 + on * rng.normal(100 + 50 * k, 10) + rng.normal(0, 3, n)
            bio = {
                "electrodes": np.clip(np.round(e), 0, 4095).astype(np.uint16),
                "pdc": np.round(pdc).astype(np.uint16),
                "pac": rng.integers(1900, 2100, (n, 2)).astype(np.uint16),
            }
            disp = (press * 2.0 + rng.normal(0, 0.01, (n, 1))).astype(np.float32)
            streams = {
                "biotac/F0": Stream(t, bio),
                "robot/displacement": Stream(t.copy(), {"disp_mm": disp.astype(np.float64)}),
            }
            out.append(
                Trial(
                    f"{obj}-{rep}",
                    "biotac-sp",
                    obj,
                    Movement("press"),
                    streams=streams,
                    start_ns=int(t[0]),
                    session="day1",
                )
            )
    return out


def _emulate(*args: str, speed: str = "max", idle: str = "0") -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tacticli", "emulate", *args, "--speed", speed, "--idle", idle,
         "--gap", "0.05"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip


def _acquire(emu: subprocess.Popen, *args: str) -> dict:
    assert emu.stdout is not None
    path = emu.stdout.readline().split()[-1]
    r = CliRunner().invoke(
        cli, ["acquire", "serial", path, "--sensor", "biotac-sp", "--trigger", "event",
              "--no-status", "--no-prompt", "--idle-timeout", "20", "--json", *args],
    )  # fmt: skip
    try:
        _, err = emu.communicate(timeout=30)
    except subprocess.TimeoutExpired:  # the reader failed before it opened the pty
        emu.kill()
        _, err = emu.communicate()
    assert r.exit_code == 0, r.output + err
    assert "Traceback" not in err, err
    return json.loads(r.stdout[r.stdout.index("{") :])


@pytest.fixture(scope="module")
def acquired(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Trial], Path]:
    folder = tmp_path_factory.mktemp("sp")
    src = folder / "src.mcap"
    trials = sp_trials()
    write_session(src, trials)
    plan = folder / "plan.yaml"
    plan.write_text(
        "trials:\n" + "".join(f"  - {{object: {t.object}, movement: press}}\n" for t in trials)
    )
    got = folder / "got.mcap"
    res = _acquire(
        # at the real rate, after rest frames (outside the trials) that take the first burst:
        # features are timed by receive time, which a faster stream bunches up
        _emulate("--from", str(src), speed="1", idle="0.3"),
        "-o",
        str(got),
        "--plan",
        str(plan),
        "--session",
        "day1",
    )
    assert res["trials"] == len(trials) and res["stopped"] == "done"
    assert res["malformed"] == res["lost"] == res["mismatched"] == 0
    return read_trials(src), got


def test_an_emulated_sp_recording_is_acquired_equal_to_its_source(acquired):
    src, got_path = acquired
    got = read_trials(got_path)
    assert len(got) == len(src)
    for g, s in zip(got, src, strict=True):
        assert (g.sensor, g.object, g.movement.id) == ("biotac-sp", s.object, "press")
        assert set(g.streams) == set(s.streams)
        bio = g.streams["biotac/F0"]
        assert set(bio.fields) == PRESENT  # absent channels stay absent, not zeros
        assert bio["electrodes"].shape == (100, 24) and bio["pac"].shape == (100, 2)
        for name, stream in s.streams.items():
            for k, v in stream.fields.items():
                np.testing.assert_array_equal(g.streams[name][k], v, err_msg=f"{name}.{k}")
            # device times arrive to the microsecond, on the trial's own clock
            dev = np.asarray(g.streams[name].device_t_ns)
            np.testing.assert_array_equal(np.diff(dev), np.diff(stream.t_ns))
    # the trial end records list the channels present, as the store does for partial streams
    with open(got_path, "rb") as fh:
        msgs = make_reader(fh).iter_messages(topics=["/tacticli/trial"])
        ends = [r for _, _, m in msgs if (r := json.loads(m.data))["event"] == "end"]
    assert ends and all(e["channels"] == {"biotac/F0": ["electrodes", "pdc", "pac"]} for e in ends)


def test_the_acquired_sp_recording_encodes_and_replays(acquired, tmp_path):
    _, got = acquired
    table = tmp_path / "sp.features.parquet"
    r = CliRunner().invoke(
        cli, ["encode", "biotac", str(got), "--features", "rich", "-o", str(table)]
    )
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(
        cli, ["replay", "identify", str(table), "--folds", "4", "--policy", "bayes", "--runs", "1",
              "--json"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    (row,) = json.loads(r.stdout)["summary"]
    assert row["accuracy"] > 0.9


def test_info_rrd_of_an_sp_recording_logs_24_electrodes_and_only_the_channels_present(
    acquired, tmp_path
):
    _, got = acquired
    out = tmp_path / "sp.rrd"
    r = CliRunner().invoke(cli, ["info", str(got), "--rrd", str(out)])
    assert r.exit_code == 0, r.output
    check_sp_rrd(out, got, PRESENT, pac=2)


def check_sp_rrd(out: Path, got: Path, present: set[str], pac: int) -> None:
    """The recording logs 24 electrodes and only the channels ``present``, values as stored."""
    c = read_rrd(out)
    assert set(c.paths("/raw/biotac/F0")) == {f"/raw/biotac/F0/{ch}" for ch in present}
    stored = read_trials(got)
    el = c["/raw/biotac/F0/electrodes"]
    assert el.static["SeriesLines:names"] == [f"E{i}" for i in range(1, 25)]
    trial = np.asarray(el.values("trial"))
    values = el.array("Scalars:scalars")
    assert len(values) == sum(len(t.streams["biotac/F0"]) for t in stored)
    for i, t in enumerate(stored):
        # frames that came in one read share their receive time: compare each trial's rows
        # as a multiset, not in an order the timeline cannot give
        got, want = values[trial == i], t.streams["biotac/F0"]["electrodes"]
        np.testing.assert_array_equal(got[np.lexsort(got.T)], want[np.lexsort(want.T)])
    rows = c["/raw/biotac/F0/pac"].rows
    if "BarChart:values" in rows.column_names:  # a file's recording: one bar chart per trial
        bars = [cell[0] for cell in rows.column("BarChart:values").to_pylist()]
        assert len(bars) == len(stored)
        for bar, t in zip(bars, stored, strict=True):
            want = t.streams["biotac/F0"]["pac"]
            assert want.shape[1] == pac
            np.testing.assert_array_equal(bar["buffer"], want.reshape(-1))
    else:  # the live view: each PAC sample of a frame its own row
        samples = c["/raw/biotac/F0/pac"].array("Scalars:scalars")
        assert samples.shape == (pac * len(values), 1)


def test_emulate_the_simulated_sp_rig(tmp_path):
    got = tmp_path / "sim.mcap"
    res = _acquire(
        _emulate("biotac", "--model", "sp", "--trials", "1"),
        "--rrd", str(tmp_path / "live.rrd"), "-o", str(got), "--object", "x", "--movement", "y",
    )  # fmt: skip
    assert res["trials"] == 1 and res["frames_written"] > 0
    (want,) = em.simulated_trials("biotac", 1, model="sp")
    (trial,) = read_trials(got)
    assert trial.sensor == "biotac-sp"
    for k, v in want.streams["biotac/F0"].fields.items():
        np.testing.assert_array_equal(trial.streams["biotac/F0"][k], v, err_msg=k)
    assert trial.streams["biotac/F0"]["electrodes"].shape[1] == 24
    # the live view, drawn while it recorded
    check_sp_rrd(tmp_path / "live.rrd", got, {"electrodes", "pdc", "tac", "tdc", "pac"}, pac=22)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["biotac", "--model", "sp", "--raw-spi"], "send it without --raw-spi"),
        (["biotac", "--model", "sp", "--format", "csv"], "with --format tsf"),
        (["cyskin", "--model", "sp"], "has no model 'sp'"),
    ],
)
def test_what_the_wire_cannot_carry_is_a_one_line_error(args, message):
    r = CliRunner().invoke(cli, ["emulate", *args, "--trials", "1", "--no-wait", "--speed", "max"])
    assert r.exit_code == 2, r.output
    errors = [ln for ln in r.output.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and message in errors[0], r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)


def _electrodes_only(trial: Trial) -> Trial:
    from dataclasses import replace

    s = trial.streams["biotac/F0"]
    return replace(trial, streams={"biotac/F0": replace(s, fields={"electrodes": s["electrodes"]})})


def test_contact_trigger_without_pdc_fires_on_the_electrodes(tmp_path):
    src = _electrodes_only(sp_trials(per_object=1)[2])  # the deepest press, from frame 40
    frames = list(em.session_frames([src], events=False))
    trig = acq.Trigger(mode="contact", duration_s=0.3, pre_s=0.1, baseline_frames=20)
    spec = acq.TrialSpec("box", Movement("press"))
    result, _ = run_session(
        frames, [spec], sensor="biotac-sp", trigger=trig, output=tmp_path / "c.mcap"
    )
    assert result.trials == ["s-001"], result
    (got,) = read_trials(tmp_path / "c.mcap")
    e = got.streams["biotac/F0"]["electrodes"]
    # the onset, computed here by the trigger's definition: the first frame after the 20
    # baseline ones whose summed distance from the first frame exceeds mean + 5 sigma
    src_e = src.streams["biotac/F0"]["electrodes"].astype(float)
    dist = np.abs(src_e - src_e[0]).sum(axis=1)
    threshold = dist[:20].mean() + 5 * max(dist[:20].std(ddof=1), 1.0)
    onset = 20 + int(np.argmax(dist[20:] > threshold))
    assert 20 < onset < 30  # during the ramp
    # 0.1 s (10 frames) before the onset, then 0.3 s from it
    np.testing.assert_array_equal(
        e, src.streams["biotac/F0"]["electrodes"][onset - 10 : onset + 30]
    )
    assert set(got.streams["biotac/F0"].fields) == {"electrodes"}


def test_a_frame_with_another_channel_layout_is_counted_not_stored(tmp_path):
    src = sp_trials(per_object=1)[0]
    frames = list(em.session_frames([src]))
    k = 50  # between two frames of the trial, one with 19 electrodes only
    odd = tsf.encode_biotac_sp({"electrodes": list(range(19))})
    dev = frames[k].device_us
    wf = em.WireFrame(
        10_000, tsf.BIOTAC_SP, 0, 0, dev, tsf.encode_frame(tsf.BIOTAC_SP, 0, 9, dev, odd)
    )
    spec = acq.TrialSpec("mug", Movement("press"))
    result, _ = run_session(
        [*frames[:k], wf, *frames[k:]], [spec], sensor="biotac-sp",
        trigger=acq.Trigger(mode="event"), output=tmp_path / "m.mcap",
    )  # fmt: skip
    assert result.mismatched == 1 and result.parser["malformed"] == 0
    (got,) = read_trials(tmp_path / "m.mcap")
    for name, s in src.streams.items():
        for f, v in s.fields.items():
            np.testing.assert_array_equal(got.streams[name][f], v)
