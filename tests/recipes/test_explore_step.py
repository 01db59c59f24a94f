"""Recipe step ``explore`` (issue 13 part 8): a live study rehearsed from YAML against an
emulated rig: the same loop and draws as ``explore identify`` against ``emulate --commands``,
its session file inside the output folder, cached on what it reads."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.errors import RecipeError
from tacticli.live.audit import audit_session
from tacticli.live.identify import DECISION_TOPIC
from tacticli.recipes import load_recipe, run_recipe
from tacticli.rig import emulate as em
from tacticli.store import ReadReport, iter_file, write_session
from tacticli.viz.readback import read_rrd
from tests.live.helpers import OBJECTS, xu_session
from tests.recipes.helpers import quiet, write

from ..live.test_identify import live

RECIPE = """\
name: rehearsal
output: {out}
rrd: study.rrd
steps:
  - encode: {{method: biotac, input: {day1}}}
  - fit: {{input: encode, task: object, output: memory.beliefs.npz}}
  - explore:
      beliefs: fit
      emulate: {day2}
      per_object: 2
      seed: {seed}
      budget: 3
      threshold: 0.999
      output: live/day2.mcap
"""


@pytest.fixture(scope="module")
def days(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("xu")
    recorded, _, _ = xu_session(tmp)
    paths = []
    for day in ("day1", "day2"):
        paths.append(tmp / f"{day}.mcap")
        write_session(paths[-1], [t for t in recorded if t.session == day])
    return recorded, *paths


def test_a_recipe_rehearses_a_live_identification_and_caches_it(days, tmp_path: Path) -> None:
    recorded, day1, day2 = days
    out = tmp_path / "out"
    text = RECIPE.format(out=out, day1=day1, day2=day2, seed=3)
    p = write(tmp_path, text)
    r = CliRunner().invoke(cli, ["run", str(p)])  # as `tacticli run`: with the recipe's .rrd
    assert r.exit_code == 0, r.output
    report = json.loads((out / "report.json").read_text())
    step = report["steps"][2]
    session = out / "live" / "day2.mcap"
    assert step["files"] == ["live/day2.mcap"] and session.is_file()
    s = step["summary"]
    rows = s["tables"]["presentations"]
    # every object presented twice (in replay identify's drawn order), a claim for each
    assert sorted(r["truth"] for r in rows) == sorted(OBJECTS * 2)
    assert all(r["claim"] in OBJECTS for r in rows)
    assert s["presentations"] == 6 and s["stopped"] == "refused"
    # the same loop as the CLI's: a direct explore_identify against the same draws agrees
    beliefs = out / "memory.beliefs.npz"
    pools = em.replay_draws([t for t in recorded if t.session == "day2"], seed=3, per_object=2)
    direct = live(pools, beliefs, tmp_path / "direct.mcap", seed=3, budget=3, threshold=0.999)
    assert [(r["claim"], r["movements"]) for r in direct.presentations] == [
        (r["claim"], r["movements"].split()) for r in rows
    ]
    assert s["accuracy"] == direct.summary()["accuracy"]
    # and every decision it recorded is reproduced offline from its own trials
    checked, problems = audit_session(session, beliefs)
    assert checked >= 6 and problems == []
    # nothing outside the output folder but the recipe itself
    assert {f.name for f in tmp_path.iterdir()} == {"r.yaml", "out", "direct.mcap"}
    # the recipe's recording holds the session as the live view draws it
    rep = ReadReport()
    trials = list(iter_file(session, report=rep))
    decisions = [d for topic, _, d in rep.records if topic == DECISION_TOPIC]
    c = read_rrd(out / "study.rrd")
    classes = sorted(OBJECTS)
    bars = c["/live/posterior/bars"].values("value", "time")
    assert bars == [[d["posterior_after"][k] for k in classes] for d in decisions]
    pdc = np.concatenate([t.streams["biotac/F0"]["pdc"] for t in trials])
    got = c["/raw/biotac/F0/pdc"].array("Scalars:scalars", "trial", "sample_time")[:, 0]
    np.testing.assert_array_equal(got, pdc)
    # a second run is served from the cache; a changed seed reruns only the explore step
    again = run_recipe(load_recipe(p), echo=quiet)
    assert [st["cached"] for st in again["steps"]] == [True, True, True]
    write(tmp_path, RECIPE.format(out=out, day1=day1, day2=day2, seed=4))
    other = run_recipe(load_recipe(p), echo=quiet)
    assert [st["cached"] for st in other["steps"]] == [True, True, False]
    # the recording the rig answers from is part of the key: new content, new session
    write_session(day2, [t for t in recorded if t.session == "day2" and t.object != "wood"])
    try:
        fewer = run_recipe(load_recipe(p), echo=quiet)
        assert [st["cached"] for st in fewer["steps"]] == [True, True, False]
        assert fewer["steps"][2]["summary"]["presentations"] == 4
    finally:
        write_session(day2, [t for t in recorded if t.session == "day2"])


def test_an_explore_step_writes_only_inside_the_output_folder(days, tmp_path: Path) -> None:
    _, day1, day2 = days
    text = RECIPE.format(out=tmp_path / "out", day1=day1, day2=day2, seed=0)
    p = write(tmp_path, text.replace("      output: live/day2.mcap", "      output: ../x.mcap"))
    with pytest.raises(RecipeError, match=r"explore\.output: .*climbs out"):
        load_recipe(p)
    assert not (tmp_path / "out").exists()


def test_the_documented_rehearsal_recipe_is_valid() -> None:
    """docs/recipes/live-rehearsal.yaml (not in recipes/: it takes ~30 s) loads and chains."""
    p = Path(__file__).resolve().parents[2] / "docs" / "recipes" / "live-rehearsal.yaml"
    r = load_recipe(p)
    assert [s.kind for s in r.steps] == ["acquire", "acquire", "encode", "fit", "explore"]
    explore = r.steps[-1].params
    assert (explore["beliefs"], explore["emulate"], explore["session"]) == ("fit", "days", "day2")
