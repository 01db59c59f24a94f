"""Options of ``fit``, ``rank`` and ``classify`` checked for their effect (issue 19 part 4):
the row filters (the class means are numpy's means of the kept rows), ``classify --using``
(trials encoded with that table's encoder score as the table's rows do), and
``--rrd/--connect/--spawn`` read back (means, ranking, posteriors as the command printed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tacticli.beliefs import read_beliefs
from tacticli.features import read_table

from .conftest import invoke


def test_fit_filters_keep_only_their_rows_and_the_rrd_shows_the_means(cyskin_table, viz, tmp_path):
    out = tmp_path / "b.json"
    c = viz.run(
        "fit", cyskin_table, "--task", "texture", "-o", out, "--covariance", "full",
        "--object", "rrh", "--object", "rrs", "--object", "rsh",
        "--morphology", "3mm", "--session", "day1", "--json",
    )  # fmt: skip
    beliefs, _ = read_beliefs(out)
    assert sorted(beliefs.pairs_) == ["a0@3mm", "a1@3mm"]
    t = read_table(cyskin_table)
    for pair in beliefs.pairs_:
        rows = t.indices(pair)
        keep = np.isin(t.object[rows], ["rrh", "rrs", "rsh"]) & (t.session[rows] == "day1")
        X, y = t.X_for(pair)[keep], t.labels["texture"][rows][keep]
        for k, cls in enumerate(beliefs.classes_):
            assert beliefs.counts(pair)[k] == (y == cls).sum()
            np.testing.assert_allclose(beliefs.mean(pair)[k], X[y == cls].mean(0), rtol=1e-9)
        means = np.asarray(c[f"/beliefs/{pair.replace('@', chr(92) + '@')}/means"].static[
            "Points2D:positions"
        ])  # fmt: skip
        np.testing.assert_allclose(means, beliefs.mean(pair)[:, :2], rtol=1e-6)


def test_rank_rrd_holds_the_printed_ranking(cyskin_beliefs, viz):
    c = viz.run("rank", cyskin_beliefs, "--top", "2", "--json")
    ranking = json.loads(c.stdout)["ranking"]
    assert len(ranking) == 2
    doc = c["/explore/ranking"].static["TextDocument:text"]
    text = doc if isinstance(doc, str) else doc[0]
    for r in ranking:
        assert r["pair"] in text
    assert text.index(ranking[0]["pair"]) < text.index(ranking[1]["pair"])


def test_classify_using_filters_and_rrd(cyskin_beliefs, cyskin_table, cyskin_dir, viz):
    where = ("--object", "rrh", "--object", "rss", "--morphology", "0mm", "--session", "day2")
    c = viz.run("classify", cyskin_beliefs, cyskin_dir, "--using", cyskin_table, *where, "--json")
    got = json.loads(c.stdout)
    ref = json.loads(invoke("classify", cyskin_beliefs, cyskin_table, *where, "--json").stdout)
    rows = {r["id"]: r for r in got["rows"]}
    # trials encoded with the table's encoder score exactly as the table's own rows
    assert rows.keys() == {r["id"] for r in ref["rows"]}
    assert len(rows) == 2 * 2 * 3  # rrh, rss x a0, a1 x 3 repeats of day2 at 0mm
    for r in ref["rows"]:
        assert rows[r["id"]]["predicted"] == r["predicted"]
        assert rows[r["id"]]["p"] == pytest.approx(r["p"], abs=1e-9)
    t = read_table(cyskin_table)
    kept = set(
        t.trial_id[
            (t.session == "day2") & (t.morphology == "0mm") & np.isin(t.object, ["rrh", "rss"])
        ]
    )
    assert {r["id"] for r in ref["rows"]} == kept
    # the .rrd: one log line and one posterior chart per classified trial
    log = c["/classify/log"].values("TextLog:text", "trial")
    assert len(log) == c["/classify/posterior/bars"].rows.num_rows == len(rows)
    for r in got["rows"]:
        assert any(r["id"] in (line if isinstance(line, str) else line[0]) for line in log)
