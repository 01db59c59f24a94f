"""The recipe step cache serves a step only when its key, its entry and its outputs all match
(issues 16 part 6, 19 part 3): version, input content, deleted or changed outputs, copied
folders, flipped bits, concurrent runs."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import tacticli
from tacticli.beliefs import read_beliefs
from tacticli.cli.main import cli
from tacticli.errors import RecipeError
from tacticli.recipes import load_recipe, run_recipe
from tacticli.recipes.runner import folder_lock
from tests.recipes.helpers import SMALL, quiet, write


def cached(report: dict) -> list[bool]:
    return [s["cached"] for s in report["steps"]]


def run(p: Path, *sets: str, out: Path | None = None) -> dict:
    return run_recipe(load_recipe(p, sets, out), echo=quiet)


@pytest.fixture
def small(tmp_path: Path) -> tuple[Path, Path]:
    out = tmp_path / "out"
    text = SMALL.format(out=out).replace(
        "      task: texture\n", "      task: texture\n      output: texture.beliefs.json\n", 1
    )
    return write(tmp_path, text), out


def test_changed_parameter_then_back_does_not_serve_stale_files(small) -> None:
    """run -> run --set acquire.seed=7 -> run: the last run must rebuild the files that the
    seed-7 run overwrote, not report the seed-1 results beside seed-7 files (issue 16)."""
    p, out = small
    first = run(p)
    seed1 = (out / "sim.mcap").read_bytes(), read_beliefs(out / "texture.beliefs.json")[0]
    assert cached(run(p, "acquire.seed=7")) == [False] * 4
    assert (out / "sim.mcap").read_bytes() != seed1[0]
    third = run(p)
    assert cached(third)[:3] == [False, False, False]  # every file on disk changed under it
    assert (out / "sim.mcap").read_bytes() == seed1[0]
    assert read_beliefs(out / "texture.beliefs.json")[0].to_dict() == seed1[1].to_dict()
    assert third["steps"][3]["summary"] == first["steps"][3]["summary"]
    assert cached(run(p)) == [True] * 4


def test_version_change_reruns_everything(small, monkeypatch) -> None:
    p, _ = small
    run(p)
    assert cached(run(p)) == [True] * 4
    monkeypatch.setattr(tacticli, "__version__", tacticli.__version__ + ".post1")
    assert cached(run(p)) == [False] * 4


def test_input_file_edited_in_place_with_same_size_and_mtime(small, tmp_path) -> None:
    """A step reading a file is keyed on its content, not on size and mtime."""
    p, out = small
    run(p)
    table = tmp_path / "table.csv"
    shutil.copy(out / "sim.features.csv", table)
    text = f"steps:\n  - fit: {{input: {table}, task: texture}}\n  - rank: {{input: fit}}\n"
    q = write(tmp_path, f"output: {tmp_path / 'out2'}\n" + text, "q.yaml")
    run(q)
    assert cached(run(q)) == [True, True]
    st = table.stat()
    data = bytearray(table.read_bytes())
    # swap two different digits in the last row: same size, and the same mtime after utime
    j = max(
        k
        for k in range(len(data) - 1)
        if chr(data[k]).isdigit() and chr(data[k + 1]).isdigit() and data[k] != data[k + 1]
    )
    data[j], data[j + 1] = data[j + 1], data[j]
    table.write_bytes(bytes(data))
    os.utime(table, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert table.stat().st_size == st.st_size and table.stat().st_mtime_ns == st.st_mtime_ns
    assert cached(run(q)) == [False, False]


def test_deleted_output_reruns_its_step_only(small) -> None:
    p, out = small
    run(p)
    (out / "texture.beliefs.json").unlink()
    assert cached(run(p)) == [True, True, False, True]
    assert (out / "texture.beliefs.json").exists()


def test_copied_folder_is_served_with_paths_relative_to_it(small, tmp_path) -> None:
    """A copy of an output folder serves from its own files; a copy with a file deleted
    rebuilds it there, not in (or pointing at) the original folder."""
    p, out = small
    run(p)
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    shutil.rmtree(out)
    again = run(p, out=copy)
    assert cached(again) == [True] * 4
    assert again["steps"][0]["files"] == ["sim.mcap"]
    assert again["steps"][0]["summary"]["file"] == "sim.mcap"
    assert not out.exists()
    (copy / "sim.mcap").unlink()
    assert cached(run(p, out=copy)) == [False, True, True, True]
    assert (copy / "sim.mcap").exists() and not out.exists()
    entry = json.loads((copy / "report.json").read_text())
    assert str(out) not in json.dumps(entry["steps"])


@pytest.mark.parametrize("suffix", [".npz", ".sha256"])
def test_bit_flip_in_a_cache_entry_is_not_served(small, suffix) -> None:
    p, out = small
    first = run(p)
    [entry] = sorted((out / ".cache").glob(f"rank-*{suffix}"))
    data = bytearray(entry.read_bytes())
    data[len(data) // 2] ^= 0x04
    entry.write_bytes(bytes(data))
    again = run(p)
    assert cached(again) == [True, True, True, False]
    assert again["steps"][3]["summary"] == first["steps"][3]["summary"]


def test_bit_flip_in_a_recorded_output_reruns_the_step(small) -> None:
    p, out = small
    run(p)
    f = out / "sim.features.csv"
    data = bytearray(f.read_bytes())
    k = data.index(b"0.", len(data) // 2)
    data[k + 2] = ord("9") if data[k + 2] != ord("9") else ord("1")
    f.write_bytes(bytes(data))
    assert cached(run(p))[:2] == [True, False]


def test_cached_results_equal_the_computed_ones(small) -> None:
    """What a later step receives from the cache is what the step computed."""
    p, out = small
    recipe = load_recipe(p)
    first = run_recipe(recipe, echo=quiet)
    from tacticli.recipes.cache import load
    from tacticli.recipes.spec import RunContext

    ctx = RunContext(recipe=recipe)
    from tacticli.recipes.cache import step_key

    keys = {}
    for s in recipe.steps:
        keys[s.id] = ctx.keys[s.id] = step_key(ctx, s)
    hit, why = load(out, out / ".cache", recipe.steps[1], keys["encode"])
    assert why == "" and hit is not None
    from tacticli.features import read_table

    disk = read_table(out / "sim.features.csv")
    np.testing.assert_allclose(hit.result.table.X, disk.X, rtol=1e-12, equal_nan=True)
    assert list(hit.result.table.trial_id) == list(disk.trial_id)
    assert hit.result.table.encoder == disk.encoder
    hit, why = load(out, out / ".cache", recipe.steps[0], keys["acquire"])
    assert why == "" and len(hit.result.trials) == first["steps"][0]["summary"]["trials"]
    t = hit.result.trials[0]
    assert (
        t.movement.id
        and t.streams
        and all(isinstance(s.t_ns, np.ndarray) for s in t.streams.values())
    )


def test_a_second_run_on_the_same_folder_fails_clearly(small) -> None:
    """Fails before it touches anything there, the recording included."""
    p, out = small
    p.write_text(p.read_text().replace("steps:\n", "rrd: small.rrd\nsteps:\n", 1))
    out.mkdir()
    (out / "small.rrd").write_bytes(b"the first run's recording")
    with folder_lock(out):
        with pytest.raises(RecipeError, match="another `tacticli run` is using this output folder"):
            run(p)
        res = CliRunner().invoke(cli, ["run", str(p)])
        assert res.exit_code == 2 and "Traceback" not in res.output
        assert f"pid {os.getpid()}" in res.output
        assert sorted(f.name for f in out.iterdir()) == [".lock", "small.rrd"]
        assert (out / "small.rrd").read_bytes() == b"the first run's recording"
    assert cached(run(p)) == [False] * 4  # the lock went with its holder


def test_lock_is_the_kernels_and_released_on_close(tmp_path) -> None:
    with folder_lock(tmp_path):
        fd = os.open(tmp_path / ".lock", os.O_RDWR)
        try:
            with pytest.raises(BlockingIOError):
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        finally:
            os.close(fd)
    with folder_lock(tmp_path):
        pass


def test_dry_run_marks_which_steps_the_cache_serves(small) -> None:
    p, out = small
    run(p)
    res = CliRunner().invoke(
        cli, ["run", str(p), "--dry-run", "--set", "fit.covariance=diag", "--json"]
    )
    assert res.exit_code == 0, res.output
    would = [r["would"] for r in json.loads(res.output)["plan"]]
    assert would[:2] == ["use cache", "use cache"]
    assert would[2].startswith("run (") and would[3].startswith("run (")
    (out / "sim.mcap").unlink()
    res = CliRunner().invoke(cli, ["run", str(p), "--dry-run"])
    assert "run (sim.mcap is missing)" in res.output
    assert cached(run(p)) == [False, True, True, True]
