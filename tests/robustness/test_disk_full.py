"""A full disk for every other command that writes (issue 16 part 4): one line naming the file,
a non-zero exit, no traceback, nothing half-written left, the previous output as it was.

The same 2 MB tmpfs as tests/robustness/test_store_io_failures.py (needs root and mount), here
filled to the last byte once the previous output is on it, so even a small JSON cannot land.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tests.importers.test_csv import write_csv
from tests.recipes.helpers import SMALL, write
from tests.robustness.test_store_io_failures import beliefs, src, table  # noqa: F401

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")


@pytest.fixture()
def full(tmp_path: Path):
    """A 2 MB tmpfs holding ``previous`` outputs (made by the test's ``prepare``), then filled."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"mounting a tmpfs is not permitted here: {r.stderr.decode().strip()}")

    def fill(keep_free: int = 0) -> None:
        reserve = mnt / "reserve"
        reserve.write_bytes(b"\0" * keep_free)
        for name, block in (("filler", 65536), ("filler2", 1)):  # then the last partial block
            fd = os.open(mnt / name, os.O_WRONLY | os.O_CREAT)
            try:
                while True:
                    os.write(fd, b"\0" * block)
            except OSError:
                pass
            finally:
                os.close(fd)
        reserve.unlink()

    try:
        yield mnt, fill
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory, src: Path) -> dict[str, Path]:  # noqa: F811
    """A CSV folder, a ROS 2 bag of ``src`` and a recipe: small inputs for the importers and run."""
    folder = tmp_path_factory.mktemp("inputs")
    rng = np.random.default_rng(0)
    for obj in ("mug", "cup"):
        for trial in (1, 2):
            cols = {f"ff_e{i}": rng.integers(1500, 2500, 50) for i in range(1, 25)}
            write_csv(folder / "csv" / f"{obj}{trial}.csv", cols)
    res = CliRunner().invoke(cli, ["export", "ros2", str(src), "-o", str(folder / "bag")])
    assert res.exit_code == 0, res.output
    recipe = write(folder, SMALL.format(out=folder / "unused"))
    return {"csv": folder / "csv", "bag": folder / "bag", "recipe": recipe}


def _cases(inputs: dict[str, Path], src: Path, table: Path, full: Path) -> dict[str, list[str]]:  # noqa: F811
    csv_glob = str(inputs["csv"] / "*.csv")
    return {
        "import csv": ["import", "csv", csv_glob, "--sensor", "biotac-sp", "--rate-hz", "100",
                       "--labels", "{object}{trial:d}.csv", "-o", str(full / "o.mcap")],
        "import rosbag": ["import", "rosbag", str(inputs["bag"]), "-o", str(full / "o.mcap")],
        "recover": ["recover", str(src), "-o", str(full / "o.mcap")],
        "fit": ["fit", str(table), "--task", "texture", "-o", str(full / "o.json")],
        "evaluate --rrd": ["evaluate", str(table), "--task", "texture", "--rrd",
                           str(full / "o.rrd")],
        "replay identify -o": ["replay", "identify", str(table), "--folds", "3", "--runs", "1",
                               "-o", str(full / "o.json")],
        "replay identify --rrd": ["replay", "identify", str(table), "--folds", "3", "--runs", "1",
                                  "--rrd", str(full / "o.rrd")],
        "replay coopt -o": ["replay", "coopt", str(table), "--task", "texture", "--runs", "2",
                            "-o", str(full / "o.json")],
        "replay coopt --rrd": ["replay", "coopt", str(table), "--task", "texture", "--runs", "2",
                               "--rrd", str(full / "o.rrd")],
        "export ros2": ["export", "ros2", str(src), "-o", str(full / "bag")],
        "run": ["run", str(inputs["recipe"]), "-o", str(full / "run")],
        "run (a step's output)": ["run", str(inputs["recipe"]), "-o", str(full / "run")],
    }  # fmt: skip


@pytest.mark.parametrize(
    "name",
    [
        "import csv",
        "import rosbag",
        "recover",
        "fit",
        "evaluate --rrd",
        "replay identify -o",
        "replay identify --rrd",
        "replay coopt -o",
        "export ros2",
        "run",
        "run (a step's output)",
    ],
)
def test_a_full_disk_is_one_line_naming_the_file_and_leaves_the_previous_output(
    name: str,
    inputs: dict[str, Path],
    src: Path,  # noqa: F811
    table: Path,  # noqa: F811
    full,
) -> None:
    mnt, fill = full
    argv = _cases(inputs, src, table, mnt)[name]
    if name.startswith(("export ros2", "run")):
        before = {}  # a folder output: it must not exist yet, so there is no previous one
    else:
        target = Path(argv[argv.index("-o" if "-o" in argv else "--rrd") + 1])
        target.write_bytes(b"previous")
        before = {target.name: b"previous"}
    # 150 kB free lets a recipe lock its folder and start, then its first recording fills it
    fill(150_000 if name == "run (a step's output)" else 0)
    if "--rrd" in argv:  # in a child: a Rerun writer stuck on a full disk must not hang us
        res = subprocess.run(
            [sys.executable, "-m", "tacticli", *argv],
            capture_output=True,
            text=True,
            timeout=300,
            env={**os.environ, "PYTHONWARNINGS": "ignore"},
        )
        code, err = res.returncode, res.stderr
    else:
        r = CliRunner().invoke(cli, argv)
        assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
        code, err = r.exit_code, r.stderr
    assert code != 0, err
    assert "Traceback" not in err, err
    errors = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, err
    # the file that did not fit, by name, inside the full disk
    assert errors[0].startswith(f"error: {mnt}/"), errors
    # one wording for every command (fit and export ros2 had their own)
    assert errors[0].endswith(": no space left on device"), errors
    assert ": cannot write" in errors[0] and errors[0].count(":") == 3, errors
    left = {p.name: p.read_bytes() for p in mnt.iterdir() if p.is_file()}
    left.pop("filler")
    left.pop("filler2")
    assert left == before  # the previous output as it was, nothing else
    folders = [p for p in mnt.iterdir() if p.is_dir()]
    # no half bag; a run that made its output folder and recorded nothing in it (the lock, or
    # the first recording, did not fit) takes the folder, its recipe copy and lock away again
    assert folders == [], [str(f) for d in folders for f in d.rglob("*")]
