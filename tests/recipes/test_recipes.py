"""Recipes: validation with file:line:column, overrides, caching, reports (issue 7)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from tacticli import __version__
from tacticli.cli.main import cli
from tacticli.errors import RecipeError
from tacticli.recipes import load_recipe, run_recipe
from tests.recipes.helpers import SMALL, write


def problems(tmp_path: Path, text: str, *overrides: str) -> str:
    p = write(tmp_path, text)
    with pytest.raises(RecipeError) as e:
        load_recipe(p, overrides)
    return str(e.value).replace(str(p), "R")


def test_unknown_key_is_reported_with_line_and_column(tmp_path: Path) -> None:
    text = "steps:\n  - acquire:\n      rig: cyskin\n      repeat: 3\n"
    msg = problems(tmp_path, text)
    assert msg == (
        "1 problem in recipe:\n  R:4:15: steps[0].acquire.repeat: unknown option; expected one "
        "of Ax, Ay, Az, morphologies, objects, output, repeats, rig, seed, session, wx, wy, wz"
    )


def test_wrong_type_and_impossible_value_reported_together(tmp_path: Path) -> None:
    text = (
        "steps:\n"
        "  - acquire: {rig: cyskin, repeats: many}\n"
        "  - encode: {method: pca, input: acquire, components: 0}\n"
    )
    msg = problems(tmp_path, text)
    assert msg.splitlines() == [
        "2 problems in recipe:",
        "  R:2:37: steps[0].acquire.repeats: expected an integer, got 'many'",
        "  R:3:55: steps[1].encode.components: expected a value >= 1, got 0",
    ]


def test_missing_input_and_missing_required(tmp_path: Path) -> None:
    text = "steps:\n  - fit: {input: nowhere.parquet}\n"
    msg = problems(tmp_path, text)
    assert msg.splitlines() == [
        "2 problems in recipe:",
        "  R:2:18: steps[0].fit.input: expected an earlier step id or an existing file, "
        "got 'nowhere.parquet'",
        "  R:2:5: steps[0].fit.task: missing required option",
    ]


def test_unknown_step_and_choice(tmp_path: Path) -> None:
    msg = problems(tmp_path, "steps:\n  - train: {}\n  - acquire: {rig: glove}\n")
    assert msg.splitlines() == [
        "2 problems in recipe:",
        "  R:2:5: steps[0]: unknown step 'train'; expected one of acquire, classify, encode, "
        "evaluate, explore, fit, import, rank, replay, view",
        "  R:3:20: steps[1].acquire.rig: expected one of cyskin, biotac, got 'glove'",
    ]


def test_top_level_and_yaml_errors(tmp_path: Path) -> None:
    assert problems(tmp_path, "name: x\n") == (
        "1 problem in recipe:\n  R:1:1: steps: missing; a recipe needs a list of steps"
    )
    assert problems(tmp_path, "stepz: []\nsteps: [{acquire: {rig: cyskin}}]\n") == (
        "1 problem in recipe:\n  R:1:1: stepz: unknown key; expected one of description, "
        "name, output, rrd, steps"
    )
    assert problems(tmp_path, "steps: [\n").startswith("R:2:1: not valid YAML")


def test_duplicate_ids_and_bad_set(tmp_path: Path) -> None:
    text = "steps:\n  - acquire: {rig: cyskin}\n  - acquire: {rig: biotac}\n"
    msg = problems(tmp_path, text)
    assert "R:3:5: steps[1]: duplicate step id 'acquire' (first at R:2:5)" in msg
    text = "steps:\n  - acquire: {rig: cyskin}\n"
    assert problems(tmp_path, text, "replay.seeds=3", "acquire.repeats=-1").splitlines() == [
        "2 problems in recipe:",
        "  --set:1:1: replay.seeds=3: no step 'replay'; steps are acquire",
        "  --set:1:1: steps[0].acquire.repeats: expected a value >= 1, got -1",
    ]


def test_cli_reports_recipe_errors_in_one_go_without_traceback(tmp_path: Path) -> None:
    p = write(tmp_path, "steps:\n  - acquire: {rig: cyskin, repeats: -2, seed: x}\n")
    res = CliRunner().invoke(cli, ["run", str(p)])
    assert res.exit_code == 2
    assert "Traceback" not in res.output
    assert "repeats: expected a value >= 1, got -2" in res.output
    assert "seed: expected an integer, got 'x'" in res.output


def test_run_caches_overrides_and_reports(tmp_path: Path) -> None:
    out = tmp_path / "out"
    p = write(tmp_path, SMALL.format(out=out))
    dry = CliRunner().invoke(cli, ["run", str(p), "--dry-run", "--set", "fit.covariance=diag"])
    assert dry.exit_code == 0, dry.output
    assert "covariance=diag" in dry.output and not out.exists()

    recipe = load_recipe(p)
    first = run_recipe(recipe, echo=lambda _m: None)
    assert [s["cached"] for s in first["steps"]] == [False] * 4
    assert first["tacticli_version"] == __version__ and first["recipe_hash"] == recipe.hash
    assert (out / "sim.mcap").exists() and (out / "sim.features.csv").exists()
    report = json.loads((out / "report.json").read_text())
    assert report["steps"][0]["summary"]["trials"] == 8 * 2 * 3
    assert report["steps"][3]["summary"]["best_pair"].endswith(("@0mm", "@3mm"))
    assert "## rank: ranking (texture)" in (out / "report.md").read_text()

    again = run_recipe(load_recipe(p), echo=lambda _m: None)
    assert [s["cached"] for s in again["steps"]] == [True] * 4
    assert again["steps"][3]["summary"] == first["steps"][3]["summary"]

    # an override changes that step and everything after it, nothing before
    changed = load_recipe(p, ["fit.covariance=diag"])
    assert changed.hash != recipe.hash
    third = run_recipe(changed, echo=lambda _m: None)
    assert [s["cached"] for s in third["steps"]] == [True, True, False, False]

    # a deleted output file is rebuilt, not trusted from the cache
    (out / "sim.features.csv").unlink()
    fourth = run_recipe(load_recipe(p), echo=lambda _m: None)
    assert [s["cached"] for s in fourth["steps"]][:2] == [True, False]
    assert (out / "sim.features.csv").exists()


def test_every_shipped_recipe_validates() -> None:
    root = Path(__file__).resolve().parents[2] / "recipes"
    recipes = sorted(root.glob("*.yaml"))
    assert recipes
    for r in recipes:
        assert load_recipe(r).steps


def test_recipe_recording_holds_each_steps_results(tmp_path: Path) -> None:
    """The one .rrd of a recipe gets raw signals, encodings, belief ellipses and the ranking;
    a cached rerun logs the same content again."""
    from tacticli.viz.readback import read_rrd

    out = tmp_path / "out"
    text = SMALL.format(out=out).replace("steps:\n", "rrd: small.rrd\nsteps:\n", 1)
    p = write(tmp_path, text)
    res = CliRunner().invoke(cli, ["run", str(p)])
    assert res.exit_code == 0, res.output
    rrd = read_rrd(out / "small.rrd")
    paths = set(rrd.entities)
    assert any(e.startswith("/raw/cyskin") for e in paths), sorted(paths)[:20]
    assert any(e.startswith("/encode/") and e.endswith("/points") for e in paths)
    assert any(e.startswith("/beliefs/") for e in paths)
    assert any(e.startswith("/explore/benefit") for e in paths)
    assert rrd.blueprints >= 1
    report = json.loads((out / "report.json").read_text())
    assert report["rrd"] == str(out / "small.rrd")
    again = CliRunner().invoke(cli, ["run", str(p)])
    assert again.exit_code == 0, again.output
    assert set(read_rrd(out / "small.rrd").entities) == paths


def test_unknown_simulated_movement_is_caught_before_running(tmp_path: Path) -> None:
    text = "name: m\noutput: out\nsteps:\n  - acquire:\n      rig: biotac\n"
    text += "      movements: [press, rub]\n"
    msg = problems(tmp_path, text)
    assert "R:6:" in msg and "steps[0].acquire.movements" in msg and "'rub'" in msg


CLASSIFY = """\
name: classify
output: {out}
steps:
  - acquire:
      rig: cyskin
      repeats: 3
      seed: 0
      morphologies: [0mm]
      Ax: [-2.5, 2.5]
      Ay: [0]
      output: train.mcap
  - encode:
      method: pca
      input: acquire
  - fit:
      input: encode
      task: stiffness
      output: stiffness.beliefs.json
  - acquire:
      id: day2
      rig: cyskin
      repeats: 3
      seed: 1
      morphologies: [0mm]
      Ax: [-2.5, 2.5]
      Ay: [0]
      output: day2.mcap
  - classify:
      beliefs: fit
      input: day2
      output: day2.posteriors.json
"""


def test_classify_step_encodes_new_trials_like_the_cli(tmp_path: Path) -> None:
    out = tmp_path / "out"
    report = run_recipe(load_recipe(write(tmp_path, CLASSIFY.format(out=out))), echo=print)
    summary = report["steps"][-1]["summary"]
    assert summary["rows"] == 8 * 2 * 3 and summary["accuracy"] > 0.85
    saved = json.loads((out / "day2.posteriors.json").read_text())
    res = CliRunner().invoke(
        cli, ["classify", str(out / "stiffness.beliefs.json"), str(out / "day2.mcap"), "--json"]
    )
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["rows"] == saved["rows"]
    assert "## classify: classify (stiffness)" in (out / "report.md").read_text()


def test_electrodes_are_checked_when_the_recipe_loads(tmp_path: Path) -> None:
    head = "name: e\noutput: out\nsteps:\n  - acquire: {rig: biotac}\n"
    step = "  - encode: {{method: biotac, input: acquire, electrodes: {}}}\n"
    msg = problems(tmp_path, head + step.format("left"))
    assert "R:5:" in msg and "steps[1].encode.electrodes" in msg and "E7,E8" in msg
    for ok in ("18", "'E7,E8'", "'E7, e8'", "all"):
        p = write(tmp_path, head + step.format(ok), name=f"ok{len(ok)}.yaml")
        assert load_recipe(p).steps[1].params["electrodes"] is not None
    # unquoted in a flow mapping the comma splits it: a clean error, not a YAML traceback
    msg = problems(tmp_path, head + step.format("E7,E8"))
    assert "steps[1].encode.E8: unknown option" in msg


def test_classify_step_refuses_a_table_encoded_on_its_own(tmp_path: Path) -> None:
    """Issue 17: a PCA fitted on the new trials alone means other coordinates: refused."""
    text = CLASSIFY.replace("repeats: 3", "repeats: 2").replace(
        "  - classify:\n      beliefs: fit\n      input: day2\n",
        "  - encode:\n      id: alone\n      method: pca\n      input: day2\n"
        "  - classify:\n      beliefs: fit\n      input: alone\n",
    )
    with pytest.raises(RecipeError, match=r"encoded with pca\(.*--using"):
        run_recipe(load_recipe(write(tmp_path, text.format(out=tmp_path / "out"))), echo=print)


def test_density_gaussian_beside_covariance_auto_is_refused_at_load(tmp_path: Path) -> None:
    # as on the command line: auto chooses each pair's density, gaussian would not be honoured
    text = (
        "steps:\n  - acquire: {rig: cyskin}\n"
        "  - fit: {input: acquire, task: t, density: gaussian}\n"
    )
    [head, line] = problems(tmp_path, text).splitlines()
    assert head == "1 problem in recipe:"
    assert line.startswith("  R:3:45: steps[1].fit.density: covariance auto chooses each pair's")
    fixed = text.replace("density: gaussian", "density: gaussian, covariance: full")
    assert load_recipe(write(tmp_path, fixed)).steps[1].params["density"] == "gaussian"


def test_a_failed_run_leaves_no_debris_but_keeps_what_it_recorded(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from tacticli.cli.main import cli

    def run(*args: object) -> int:
        return CliRunner().invoke(cli, ["run", *map(str, args)]).exit_code

    (tmp_path / "bad.csv").write_text("not,a,table\n")
    bad = write(tmp_path, "name: x\nsteps:\n  - fit: {input: bad.csv, task: texture}\n")
    # the run made the folder (and its parent) and recorded nothing: both are gone again
    assert run(bad, "-o", tmp_path / "made" / "here") == 2
    assert not (tmp_path / "made").exists()
    # a folder that was there is the user's: it stays, with the run's recipe copy
    (tmp_path / "mine").mkdir()
    assert run(bad, "-o", tmp_path / "mine") == 2
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == [".cache", ".lock",
                                                                     "recipe.yaml"]  # fmt: skip
    # a run that recorded something keeps all of it: acquire and encode done, then fit fails
    kept = tmp_path / "kept"
    assert run(write(tmp_path, SMALL.format(out=kept), "s.yaml"), "--set", "fit.task=nosuch") != 0
    assert {"recipe.yaml", "sim.mcap", "sim.features.csv"} <= {p.name for p in kept.iterdir()}
    assert any((kept / ".cache").iterdir())
