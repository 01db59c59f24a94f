"""Options of ``emulate`` and ``acquire serial`` checked for their effect (issue 19 part 4).

Without a reader (``emulate --no-wait``): ``--drop-rate 1`` drops every data frame but spares
the trial events unless ``--fault-events``; ``--no-events`` sends two frames fewer per trial;
``--flip-rate``; ``--junk-max`` bounds each junk burst; ``--movement/--morphology`` filter
``--from``. Over a pty (the emulator a subprocess, ``acquire serial`` through CliRunner):
raw-SPI frames with sequence numbers and the device clock wrapping arrive bit-exactly with the
session, labels and morphology asked for, junk counted byte for byte; CSV lines with the contact
trigger keep exactly ``--pre`` before and ``--duration`` after the onset found with
``--k-sigma/--baseline-frames/--trigger-sensor``, and ``--idle-timeout`` ends a plan the rig
cannot finish."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tacticli.store import read_trials, write_session
from tests.rig.test_serial import biotac_trials, cyskin_contact_trials

from .conftest import invoke


def _stats(*args):
    res = invoke("emulate", *args, "--no-wait", "--speed", "max", "--json")
    return json.loads(res.stdout[res.stdout.index("{") :])


def test_emulate_fault_options_without_a_reader():
    base = ("biotac", "--trials", "2", "--seed", "3")
    clean = _stats(*base)
    events = 2 * 2  # a start and an end event per trial
    assert clean["sent"] == clean["frames"] and clean["dropped"] == 0
    assert _stats(*base, "--no-events")["frames"] == clean["frames"] - events
    spared = _stats(*base, "--drop-rate", "1")
    assert spared["sent"] == events and spared["dropped"] == clean["frames"] - events
    assert _stats(*base, "--drop-rate", "1", "--fault-events")["sent"] == 0
    flipped = _stats(*base, "--flip-rate", "1")
    assert flipped["flipped"] == clean["frames"] - events
    junk = _stats(*base, "--junk-rate", "0.3", "--junk-max", "3")
    assert junk["junk"] > 50 and junk["junk"] <= junk["junk_bytes"] <= 3 * junk["junk"]
    wide = _stats(*base, "--junk-rate", "0.3")  # the default burst is up to 32 bytes
    assert wide["junk_bytes"] > 3 * wide["junk"]


def test_emulate_from_a_file_filters_movement_and_morphology(cyskin_dir):
    src = cyskin_dir / "day1.mcap"
    every = _stats("--from", src)
    a1 = _stats("--from", src, "--movement", "a1")["frames"]
    one_pair = _stats("--from", src, "--movement", "a1", "--morphology", "3mm")["frames"]
    # 4 pairs of 12 trials each (the rest frames before a trial vary by a frame or two)
    assert a1 == pytest.approx(2 * one_pair, rel=0.01)
    assert every["frames"] == pytest.approx(4 * one_pair, rel=0.01)


def _emulate(*args):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "tacticli", "emulate", *map(str, args), "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)
    return proc, proc.stdout.readline().split()[-1]


def _finish(proc):
    out = proc.communicate(timeout=60)[0]
    return json.loads(out[out.index("{") :])


# stdin and stderr are read without click.get_text_stream (deprecated in click 8.5)
@pytest.mark.filterwarnings("error::DeprecationWarning")
def test_raw_spi_wrapping_clock_and_sequence_with_junk_prompts_and_rrd(viz, tmp_path):
    src = tmp_path / "src.mcap"
    sent = biotac_trials(n=2, frames=120, seed=4)
    write_session(src, sent)
    emu, port = _emulate(
        "--from", src, "--port", "pty", "--baud", "115200", "--speed", "20", "--raw-spi",
        "--seq-start", "65500", "--device-start-us", str(2**32 - 500_000), "--junk-rate", "0.05",
        "--junk-max", "4", "--linger", "5", "--seed", "3", "--format", "tsf",
        # 2 s of silence (40 s at 20x) between trials: the stream runs free, and a start event
        # that arrives before the prompt is answered is dropped with the idle frames, as it must
        # be; without the gap a loaded machine's late prompt lost trial 2 (CI dry run)
        "--gap", "40",
    )  # fmt: skip
    out = tmp_path / "a.mcap"
    try:
        res = viz.run(
            "acquire", "serial", port, "--baud", "115200", "--sensor", "biotac", "-o", out,
            "--session", "lab", "--object", "copper", "--movement", "static", "--morphology",
            "none", "--label", "material=metal", "--trials", "2", "--trigger", "event",
            "--format", "tsf", "--prompt", "--no-status", "--disp-unit", "mm", "--json",
            input="\n\n",
        )  # fmt: skip
        stats = _finish(emu)
    finally:
        emu.kill()
    doc = json.loads(res.stdout)
    assert res.stderr.count("Enter: start") == 2  # --prompt: asked before each trial
    assert doc["trials"] == 2 and doc["stopped"] == "done"
    assert doc["skipped_bytes"] == stats["junk_bytes"] > 0 and doc["lost"] == 0
    assert doc["seq_resets"] == 0 and doc["malformed"] == 0
    got = read_trials(out)
    for trial, src_trial in zip(got, sent, strict=True):
        assert (trial.session, trial.object, trial.labels) == (
            "lab",
            "copper",
            {"material": "metal"},
        )
        for finger in ("F0", "F1"):
            s, want = trial.streams[f"biotac/{finger}"], src_trial.streams[f"biotac/{finger}"]
            for k in ("electrodes", "pdc", "tac", "tdc", "pac"):
                np.testing.assert_array_equal(s[k], want[k])
            # the device clock wrapped at 2**32 us and still counts up by the sent steps
            np.testing.assert_array_equal(np.diff(s.device_t_ns), np.diff(want.t_ns) // 1000 * 1000)
        disp = trial.streams["robot/displacement"]["disp_mm"]
        np.testing.assert_allclose(disp, src_trial.streams["robot/displacement"]["disp_mm"])
    # the live view in the .rrd (and both viewers): every PDC value as recorded
    pdc = np.concatenate([t.streams["biotac/F0"]["pdc"] for t in got])
    np.testing.assert_array_equal(
        res["/raw/biotac/F0/pdc"].array("Scalars:scalars", "time")[:, 0], pdc
    )


def test_csv_lines_contact_trigger_and_idle_timeout(tmp_path):
    src = tmp_path / "c.mcap"
    sent = cyskin_contact_trials(n=3)
    write_session(src, sent)
    emu, port = _emulate("--from", src, "--port", "pty", "--speed", "max", "--format", "csv",
                         "--gap", "0.2", "--object", "sponge")  # fmt: skip
    out = tmp_path / "b.mcap"
    try:
        res = invoke(
            "acquire", "serial", port, "--sensor", "cyskin", "-o", out, "--format", "csv",
            "--object", "sponge", "--movement", "press", "--morphology", "3mm", "--session",
            "lab", "--trials", "4", "--trigger", "contact", "--duration", "0.5", "--k-sigma",
            "5", "--baseline-frames", "30", "--pre", "0.1", "--trigger-sensor", "0",
            "--idle-timeout", "1.5", "--no-status", "--json", ok=False,
        )  # fmt: skip
        _finish(emu)
    finally:
        emu.kill()
    # the rig sent 3 trials: the idle timeout ends the plan of 4, keeping what was recorded
    assert res.exit_code == 1 and "after 3 of 4 trials" in res.stderr
    doc = json.loads(res.stdout)
    assert doc["stopped"] == "idle" and doc["trials"] == 3
    got = read_trials(out)
    for trial, src_trial in zip(got, sent, strict=True):
        assert (trial.session, trial.morphology.id) == ("lab", "3mm")
        # onset at frame 50 (the +200 step): [onset - 0.1 s, onset + 0.5 s) at 50 Hz
        want = src_trial.streams["cyskin/0"]["taxels"][45:75]
        np.testing.assert_array_equal(trial.streams["cyskin/0"]["taxels"], want)
