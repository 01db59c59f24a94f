"""``object`` is a task wherever a task is accepted (issue 12 part 7): encode lda, fit, classify."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.encode import PairLDA
from tacticli.features import read_table
from tacticli.store import write_session

from .conftest import cyskin_trials


def test_lda_separates_the_objects_without_an_object_label():
    trials = cyskin_trials(np.random.default_rng(0), n=24)
    assert all("object" not in t.labels for t in trials)
    enc = PairLDA(task="object").fit(trials)
    tab = enc.transform(trials)
    assert tab.X.shape[1] == 3  # 4 objects: K - 1 discriminant directions
    # the discriminant separates the objects: each trial is nearest its own object's mean
    means = {o: tab.X[tab.object == o].mean(0) for o in tab.objects}
    near = [min(means, key=lambda o: np.linalg.norm(x - means[o])) for x in tab.X]
    assert np.mean(np.array(near) == tab.object) > 0.9


def test_encode_fit_classify_with_task_object(tmp_path):
    trials = cyskin_trials(np.random.default_rng(1), n=24)
    write_session(tmp_path / "c.mcap", trials)
    run = lambda *a: CliRunner().invoke(cli, [str(x) for x in a])  # noqa: E731
    r = run("encode", "lda", tmp_path / "c.mcap", "--task", "object", "-o", tmp_path / "l.parquet")
    assert r.exit_code == 0, r.output
    assert read_table(tmp_path / "l.parquet").encoder["params"]["task"] == "object"
    r = run("fit", tmp_path / "l.parquet", "--task", "object", "-o", tmp_path / "m.beliefs.npz")
    assert r.exit_code == 0, r.output
    r = run("classify", tmp_path / "m.beliefs.npz", tmp_path / "l.parquet", "--json")
    assert r.exit_code == 0, r.output
    rows = json.loads(r.stdout)["rows"]
    # the truth of the task object is each trial's object: classify scores it
    truth = {t.trial_id: t.object for t in trials}
    assert [row["true"] for row in rows] == [truth[row["id"]] for row in rows]
    assert np.mean([row["true"] == row["predicted"] for row in rows]) > 0.9
