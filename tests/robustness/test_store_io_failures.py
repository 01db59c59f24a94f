"""Kills and full disks (issue 16): the previous output stays as it was or the new one is
complete, never anything else; a full disk is a one-line error naming the file, nothing left.

Kills wait on a condition (the child has used a drawn share of the CPU time a clean run
took, or a file appears or changes in its output folder), never a fixed sleep. Disk-full
cases run on a 2 MB tmpfs (needs root and mount).
"""

from __future__ import annotations

import json
import os
import random
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from tacticli.beliefs import read_beliefs
from tacticli.cli.main import cli
from tacticli.features import read_table
from tacticli.store import validate

SRC_TRIALS = 30


@pytest.fixture(scope="module")
def src(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small simulated session the commands below read."""
    path = tmp_path_factory.mktemp("src") / "src.mcap"
    res = CliRunner().invoke(
        cli, ["acquire", "sim", "cyskin", "-o", str(path), "--repeats", "1",
              "--morphologies", "0mm", "--Ax=-2.5,0,2.5", "--Ay", "0", "--objects", "scimeca2020"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    return path


@pytest.fixture(scope="module")
def table(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small simulated feature table with 3 trials per object and pair (for fit, replay)."""
    folder = tmp_path_factory.mktemp("table")
    session, path = folder / "s.mcap", folder / "t.csv"
    for argv in (
        ["acquire", "sim", "cyskin", "-o", str(session), "--repeats", "3",
         "--morphologies", "0mm", "--Ax=-2.5,0,2.5", "--Ay", "0", "--objects", "scimeca2020"],
        ["encode", "pca", str(session), "-o", str(path)],
    ):  # fmt: skip
        res = CliRunner().invoke(cli, argv)
        assert res.exit_code == 0, res.output
    return path


def _commands(
    src: Path, datasets: Path, out: Path, table: Path | None = None
) -> dict[str, tuple[list[str], str]]:
    """name -> (argv, what the output is)."""
    return {
        "acquire sim": (
            [
                "acquire",
                "sim",
                "cyskin",
                "-o",
                str(out / "o.mcap"),
                "--repeats",
                "4",
                "--seed",
                "3",
            ],
            "mcap",
        ),
        "import phac": (
            ["import", "phac", str(datasets / "phac2-hold"), "-o", str(out / "o.mcap")],
            "mcap",
        ),
        "recover": (["recover", str(src), "-o", str(out / "o.mcap")], "mcap"),
        "encode": (["encode", "pca", str(src), "-o", str(out / "o.csv")], "csv"),
        "fit": (["fit", str(table), "--task", "texture", "-o", str(out / "o.json")], "beliefs"),
        "replay coopt": (
            [
                "replay",
                "coopt",
                str(table),
                "--task",
                "texture",
                "--runs",
                "3",
                "-o",
                str(out / "o.json"),
            ],
            "replay",
        ),
    }


def _outputs(target: Path, kind: str) -> list[Path]:
    """The files a command writes, the one written last first (a replay's JSON names its table)."""
    if kind == "replay":
        return [target, target.with_name(f"{target.stem}.iterations.parquet")]
    return [target]


def _target(argv: list[str]) -> Path:
    return Path(argv[argv.index("-o") + 1])


def _complete(path: Path, kind: str) -> bool:
    if kind == "mcap":
        [rep] = validate(path)
        return rep.intact and rep.trials_ok > 0
    if kind == "beliefs":
        return len(read_beliefs(path)[0].pairs_) > 0
    if kind == "replay":
        if path.suffix == ".json":
            try:
                return bool(json.loads(path.read_text())["table"])
            except (ValueError, KeyError):
                return False
        return pq.read_table(path).num_rows > 0
    return len(read_table(path).trial_id) > 0


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _unchanged(folder: Path, seen: dict[str, int]) -> bool:
    try:
        return {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == seen
    except FileNotFoundError:  # a temporary file renamed while we looked: a change
        return False


def _run(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tacticli", *argv],  # the entry point users run
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to time kills")
@pytest.mark.parametrize(
    "name", ["acquire sim", "import phac", "recover", "encode", "fit", "replay coopt"]
)
def test_a_kill_at_any_moment_leaves_the_previous_output_or_the_new_one(
    name: str, src: Path, datasets: Path, table: Path, tmp_path: Path
) -> None:
    argv, kind = _commands(src, datasets, tmp_path, table)[name]
    target = _target(argv)
    files = _outputs(target, kind)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    first = _run(argv)
    assert first.wait(120) == 0, first.stderr.read()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    clean_cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    previous = [f.read_bytes() for f in files]
    rng = random.Random(f"{name}-kills")
    kills = [(signal.SIGINT, "cpu"), (signal.SIGKILL, "cpu")] * 2
    kills += [(signal.SIGKILL, "file"), (signal.SIGINT, "file")]
    for attempt, (sig, when) in enumerate(kills):
        share = rng.uniform(0.2, 1.0)
        seen = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
        # a replay on another seed: its new results differ from the previous ones, so a
        # results file of one run beside the table of another would show
        child = _run([*argv, "--seed", str(attempt + 1)] if kind == "replay" else argv)
        deadline = time.monotonic() + 120
        # "cpu": once the child has used a drawn share of a clean run's CPU time; "file": as
        # soon as it starts writing (a file appears or changes in the output folder)
        while child.poll() is None and (
            _cpu_s(child.pid) < share * clean_cpu if when == "cpu" else _unchanged(tmp_path, seen)
        ):
            assert time.monotonic() < deadline, "child made no progress"
            time.sleep(0.001)  # polling interval of the condition, not a wait for the child
        if child.poll() is None:
            child.send_signal(sig)
        code = child.wait(60)
        err = child.stderr.read()
        assert "Traceback" not in err, err
        now = [f.read_bytes() for f in files]
        # the previous file, byte for byte, or a complete new one: never a part
        for f, old, new in zip(files, previous, now, strict=True):
            assert new == old or _complete(f, kind), (f.name, sig, share, code)
        # the file written last is new only if the others are new too
        if now[0] != previous[0]:
            assert all(n != o for n, o in zip(now, previous, strict=True)), (sig, share, code)
        left = [p.name for p in tmp_path.iterdir() if p.name.endswith((".tmp", ".partial"))]
        if sig == signal.SIGINT or code == 0:
            assert not left, left  # Ctrl-C cleans up after itself
        for p in left:
            (tmp_path / p).unlink()
        previous = now


# ----------------------------------------------------------------------------- disk full
@pytest.fixture()
def full_disk(tmp_path: Path):
    """A 2 MB tmpfs filled to ~150 kB free; a previous output file already on it."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("disk-full tests mount a tmpfs: they need root")
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"mounting a tmpfs is not permitted here: {r.stderr.decode().strip()}")
    try:
        (mnt / "filler").write_bytes(b"\0" * (2 * 1024 * 1024 - 150 * 1024))
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


@pytest.mark.parametrize("name", ["acquire sim", "import phac", "encode"])
def test_a_full_disk_is_one_line_naming_the_file_and_leaves_no_half_file(
    name: str, src: Path, datasets: Path, full_disk: Path
) -> None:
    argv, _kind = _commands(src, datasets, full_disk)[name]
    if name == "acquire sim":
        argv = [*argv, "--repeats", "40"]  # more than fits
    target = _target(argv)
    target.write_bytes(b"previous")
    res = CliRunner().invoke(cli, argv)
    assert res.exit_code != 0
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    lines = [ln for ln in res.output.splitlines() if ln.startswith("error:")]
    # the file that did not fit: the output, or the sidecar written with a CSV table
    assert len(lines) == 1, res.output
    assert lines[0].startswith(f"error: {target.parent / target.stem}.")
    assert lines[0].endswith(": cannot write: no space left on device"), res.output
    assert "Traceback" not in res.output
    assert target.read_bytes() == b"previous"
    assert sorted(p.name for p in full_disk.iterdir()) == ["filler", target.name]


@pytest.fixture(scope="module")
def beliefs(src: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Beliefs fitted on ``src`` (for ``rank``)."""
    folder = tmp_path_factory.mktemp("beliefs")
    table, path = folder / "t.csv", folder / "b.json"
    for argv in (
        ["encode", "pca", str(src), "-o", str(table)],
        ["fit", str(table), "--task", "texture", "-o", str(path)],
    ):
        res = CliRunner().invoke(cli, argv)
        assert res.exit_code == 0, res.output
    return path


@pytest.mark.parametrize("name", ["rank", "info"])
def test_an_rrd_onto_a_full_disk_fails_fast_with_one_line_and_leaves_no_file(
    name: str, src: Path, beliefs: Path, full_disk: Path
) -> None:
    # each recording is ~200 kB, more than the ~150 kB left; rerun's own file writer used to
    # hang here (4 of 7 tries, Ctrl-C ignored) or rename a cut file into place with exit 0
    target = full_disk / "x.rrd"
    argv = {"rank": ["rank", str(beliefs)], "info": ["info", str(src)]}[name]
    for _ in range(3):
        child = subprocess.Popen(
            [sys.executable, "-m", "tacticli.cli.main", *argv, "--rrd", str(target)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            # click's deprecation notices (shown for __main__) are not the command's output
            env={**os.environ, "PYTHONWARNINGS": "ignore::DeprecationWarning"},
        )
        try:
            code = child.wait(60)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
            pytest.fail(f"{name} --rrd onto a full disk hung")
        err = child.stderr.read()
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert code == 5, err
        assert lines == [f"error: {target}: cannot write: no space left on device"], err
        assert sorted(p.name for p in full_disk.iterdir()) == ["filler"]


def test_recover_that_recovers_nothing_leaves_the_output_alone(tmp_path: Path) -> None:
    junk = tmp_path / "cut.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 100)
    keep = tmp_path / "keep.mcap"
    keep.write_bytes(b"previous")
    res = CliRunner().invoke(cli, ["recover", str(junk), "-o", str(keep)])
    assert res.exit_code != 0 and "nothing could be recovered" in res.output
    assert keep.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap", "keep.mcap"]


@pytest.mark.parametrize(
    "argv",
    [
        ["acquire", "sim", "cyskin", "-o", "{dir}"],
        ["import", "phac", "{phac}", "-o", "{dir}"],
        ["recover", "{src}", "-o", "{dir}"],
        ["encode", "pca", "{src}", "-o", "{dir}"],
    ],
)
def test_an_output_that_is_a_folder_is_a_one_line_error(
    argv: list[str], src: Path, datasets: Path, tmp_path: Path
) -> None:
    values = {"dir": str(tmp_path), "src": str(src), "phac": str(datasets / "phac2-hold")}
    res = CliRunner().invoke(cli, [a.format(**values) for a in argv])
    assert res.exit_code == 2 and "is a directory" in res.output, res.output
    assert "Traceback" not in res.output
    assert list(tmp_path.iterdir()) == []


def test_an_output_in_proc_is_a_one_line_error(src: Path) -> None:
    res = CliRunner().invoke(cli, ["recover", str(src), "-o", "/proc/x.mcap"])
    assert res.exit_code == 5, res.output
    assert res.output.strip() == "error: /proc/x.mcap: cannot write: No such file or directory"
