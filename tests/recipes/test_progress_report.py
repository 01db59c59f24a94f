"""What `tacticli run` shows while it works, and the report it leaves (issue 17 parts 4 and 8)."""

from __future__ import annotations

import contextlib
import re
from pathlib import Path

from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.recipes import load_recipe, run_recipe
from tacticli.recipes.runner import display_rows, markdown_table
from tests.recipes.helpers import SMALL, write

REPLAY = """\
  - replay:
      protocol: coopt
      input: encode
      task: texture
      policy: [bayes, random]
      seeds: 3
      iterations: 4
      output: coopt.json
"""


def small_with_replay(tmp_path: Path) -> tuple[Path, Path]:
    out = tmp_path / "out"
    return write(tmp_path, SMALL.format(out=out) + REPLAY), out


def test_each_step_gets_a_line_as_it_starts_and_ends(tmp_path: Path) -> None:
    p, _ = small_with_replay(tmp_path)
    res = CliRunner().invoke(cli, ["run", str(p)])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if ln and not ln.startswith(("  ", "\n"))]
    steps = ["acquire", "encode", "fit", "rank", "replay"]
    running = [ln.split()[0] for ln in lines if re.match(r"^\S+\s+running\s", ln)]
    done = [ln.split()[0] for ln in lines if re.match(r"^\S+\s+done\s+\d+\.\d\d s", ln)]
    assert running == steps and done == steps
    # each step's "running" line comes before its "done" line, and before the next step starts
    order = [(ln.split()[0], ln.split()[1]) for ln in lines if ln.split()[1] in ("running", "done")]
    assert order == [(s, state) for s in steps for state in ("running", "done")]
    assert "(not in the cache)" in res.output
    again = CliRunner().invoke(cli, ["run", str(p)])
    cached = [ln.split()[0] for ln in again.output.splitlines() if re.match(r"^\S+\s+cached\s", ln)]
    assert cached == steps and "running" not in again.output


def test_steps_with_a_bar_drive_the_callers_progress_bar(tmp_path: Path) -> None:
    p, _ = small_with_replay(tmp_path)
    bars: dict[str, list[int]] = {}

    @contextlib.contextmanager
    def progress(length, label):
        seen = bars.setdefault(label, [length or 0, 0])

        class Bar:
            def update(self, n: int) -> None:
                seen[1] += n

        yield Bar()

    run_recipe(load_recipe(p), echo=lambda _m: None, progress=progress)
    assert bars["simulating cyskin"] == [48, 48]  # 8 objects x 1 movement x 2 filters x 3
    assert bars["coopt texture"] == [6, 6]  # 2 policies x 3 seeds


def test_report_md_is_markdown_with_the_clis_column_names(tmp_path: Path) -> None:
    p, out = small_with_replay(tmp_path)
    run_recipe(load_recipe(p), echo=lambda _m: None)
    md = (out / "report.md").read_text()
    assert "```" not in md and "None" not in md and "nan" not in md.lower()
    tables = re.findall(r"((?:^\|.*\|\n)+)", md, flags=re.M)
    assert len(tables) >= 4  # steps, ranking, coopt summary, ratios
    for t in tables:
        rows = t.strip().splitlines()
        assert re.fullmatch(r"\|( ---:? \|)+", rows[1]), rows[1]
        assert all(r.count("|") == rows[0].count("|") for r in rows)
    assert "found best [95% CI]" in md and "final best [95% CI]" in md
    assert "value [95% CI]" in md
    assert "found_lo" not in md and "found_hi" not in md
    assert re.search(r"\| \d+(\.\d+)? \[\d+(\.\d+)?, \d+(\.\d+)?\] \|", md)
    assert max(len(line) for line in md.splitlines()) < 200


def test_markdown_cells_escape_and_never_print_none() -> None:
    rows = [{"a": None, "b": "x|y", "c": 1.5, "d": [1, 2], "e": True, "f": float("nan")}]
    assert markdown_table(rows) == [
        "| a | b | c | d | e | f |",
        "| ---: | --- | ---: | --- | --- | ---: |",
        "|  | x\\|y | 1.5 | 1, 2 | yes |  |",
    ]
    shown = display_rows([{"movements": 3.0, "movements_lo": 2.0, "movements_hi": 4.5}])
    assert shown == [{"movements [95% CI]": "3 [2, 4.5]"}]
