"""``info``, ``validate`` and ``recover`` through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.records import Trial
from tacticli.store import SessionWriter, read_trials, validate


def test_info_counts_and_rates(session_file: Path, trials: list[Trial]) -> None:
    res = CliRunner().invoke(cli, ["info", str(session_file), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    assert info["trials"] == len(trials)
    assert info["objects"] == {"copper": 3, "foam": 3}
    rates = {s["name"]: s["rate_hz"] for s in info["streams"]}
    assert rates == {"biotac/F0": 100.0, "cyskin/0": 50.0, "robot/displacement": 100.0}
    table = CliRunner().invoke(cli, ["info", str(session_file)])
    assert "biotac/F0" in table.output and "pairs per session" in table.output


def test_info_rate_survives_frames_sharing_a_host_time(tmp_path: Path, trials: list[Trial]) -> None:
    """Serial reads deliver frames in bursts: the rate comes from device time."""
    path = tmp_path / "burst.mcap"
    t = trials[0]
    s = t.streams["cyskin/0"]
    with SessionWriter(path) as w:
        w.begin_trial(t)
        for i in range(len(s)):
            w.write_frame(
                "cyskin/0",
                int(s.t_ns[0]) + (i // 10) * 200_000_000,
                {"taxels": s["taxels"][i]},
                device_t_ns=int(s.t_ns[i]),
            )
        w.end_trial()
    res = CliRunner().invoke(cli, ["info", str(path), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["streams"][0]["rate_hz"] == 50.0


def test_discarded_trials_are_kept_but_skipped(tmp_path: Path, trials: list[Trial]) -> None:
    path = tmp_path / "redo.mcap"
    with SessionWriter(path) as w:
        w.write_trial(trials[0])
        w.begin_trial(trials[1])
        w.write_frame("cyskin/0", int(trials[1].start_ns), {"taxels": [1] * 7})
        w.end_trial(discarded=True)
        w.write_trial(trials[2])
    assert [t.trial_id for t in read_trials(path)] == [trials[0].trial_id, trials[2].trial_id]
    [rep] = validate(path)
    assert rep.intact and rep.trials_discarded == 1


def test_a_redo_discards_the_trial_that_just_ended(tmp_path: Path, trials: list[Trial]) -> None:
    """The operator answers 'r' after a trial ended: it stays on disk but no reader yields it."""
    path = tmp_path / "redo-after.mcap"
    with SessionWriter(path) as w:
        w.write_trial(trials[0])
        w.write_trial(trials[1])
        w.discard_trial(trials[1].trial_id, trials[1].end_ns + 1)
        w.write_trial(trials[2])
        w.write_trial(trials[3])
        w.discard_trial(trials[3].trial_id, trials[3].end_ns + 1)
    got = [t.trial_id for t in read_trials(path)]
    assert got == [trials[0].trial_id, trials[2].trial_id]
    [rep] = validate(path)
    assert rep.intact and rep.trials_discarded == 2 and rep.trials_ok == 2


def test_validate_and_recover_exit_codes(session_file: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    ok = runner.invoke(cli, ["validate", str(session_file)])
    assert ok.exit_code == 0 and "intact (6 trials" in ok.output
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(session_file.read_bytes()[: session_file.stat().st_size // 2])
    bad = runner.invoke(cli, ["validate", str(cut)])
    assert bad.exit_code == 1 and "DAMAGED" in bad.output and "Traceback" not in bad.output
    fixed = tmp_path / "fixed.mcap"
    rec = runner.invoke(cli, ["recover", str(cut), "-o", str(fixed), "--json"])
    assert rec.exit_code == 0, rec.output
    n = json.loads(rec.output)["trials_ok"]
    assert 0 < n < 6
    assert runner.invoke(cli, ["validate", str(fixed)]).exit_code == 0


def test_bad_input_is_one_line_without_traceback(tmp_path: Path) -> None:
    runner = CliRunner()
    missing = runner.invoke(cli, ["info", str(tmp_path / "nope.mcap")])
    assert missing.exit_code == 2
    assert missing.output.strip() == f"error: {tmp_path / 'nope.mcap'}: no such file or folder"
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    res = runner.invoke(cli, ["info", str(junk)])
    assert res.exit_code == 2
    assert res.output.strip() == f"error: {junk}: not an MCAP file (bad magic)"
    same = runner.invoke(cli, ["recover", str(junk), "-o", str(junk)])
    assert same.exit_code == 2 and "give another output path" in same.output
