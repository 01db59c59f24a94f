"""``tacticli fit``, ``rank``, ``classify`` on a simulated features table (click CliRunner)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.beliefs import read_beliefs
from tacticli.cli.main import cli
from tacticli.explore import rank
from tacticli.features import FeatureTable, write_table


@pytest.fixture(scope="module")
def table_path(tmp_path_factory):
    """Two pairs: 'press@none' (1-D) separates soft from hard, 'slide@none' (3-D) barely does."""
    rng = np.random.default_rng(0)
    rows = []
    for obj, cls in (("foam", "soft"), ("sponge", "soft"), ("steel", "hard"), ("wood", "hard")):
        for pair, dur, d, sep in (("press", 4.0, 1, 5.0), ("slide", 2.0, 3, 0.3)):
            for t in range(6):
                x = np.full(3, np.nan)
                x[:d] = rng.normal(size=d) + (sep if cls == "hard" else 0.0)
                rows.append((f"{obj}-{pair}-{t}", obj, pair, cls, x, dur, str(t % 2)))
    ft = FeatureTable(
        trial_id=[r[0] for r in rows],
        object=[r[1] for r in rows],
        movement=[r[2] for r in rows],
        morphology=["none"] * len(rows),
        X=np.stack([r[4] for r in rows]),
        labels={"stiffness": np.asarray([r[3] for r in rows])},
        session=[r[6] for r in rows],
        duration_s=[r[5] for r in rows],
    )
    path = tmp_path_factory.mktemp("tbl") / "sim.features.csv"
    write_table(ft, path)
    return path


def _run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def test_fit_rank_classify(table_path, tmp_path):
    out = tmp_path / "b.json"
    res = _run(
        "fit", table_path, "--task", "stiffness", "-o", out, "--covariance", "shrunk", "--json"
    )
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    assert info["classes"] == ["hard", "soft"]
    assert {p["pair"]: p["dims"] for p in info["pairs"]} == {"press@none": 1, "slide@none": 3}
    beliefs, meta = read_beliefs(out)
    assert meta["task"] == "stiffness" and meta["durations_s"] == {
        "press@none": 4.0,
        "slide@none": 2.0,
    }
    assert beliefs.covariance == "shrunk"

    res = _run("rank", out)
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0].split()[:3] == ["rank", "pair", "b_hat"] and "per_second" in lines[0]
    assert lines[2].split()[1] == "press@none"
    res = _run("rank", out, "--json", "--info-samples", "100", "--sampled", "press@none=50")
    ranking = json.loads(res.output)["ranking"]
    ref = {r.pair: r for r in rank(beliefs)}
    for r in ranking:
        assert r["b_hat"] == pytest.approx(ref[r["pair"]].b_hat)
        assert r["info_gain"] is not None
    assert ranking[0]["pair"] == "slide@none"  # sampled 50 times, the press pair is discounted
    res = _run("rank", out, "--prior", "hard=1", "--json")
    assert all(r["b_hat"] == pytest.approx(1.0) for r in json.loads(res.output)["ranking"])

    res = _run("classify", out, table_path)
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("accuracy"))
    assert lines[at + 1].startswith("wrong claims at p >= 0.98")  # calibration beside accuracy
    res = _run("classify", out, table_path, "--per-object", "--json")
    doc = json.loads(res.output)
    assert doc["accuracy"] == 1.0
    assert {r["id"]: r["predicted"] for r in doc["rows"]} == {
        "foam": "soft",
        "sponge": "soft",
        "steel": "hard",
        "wood": "hard",
    }
    res = _run("classify", out, table_path, "--movement", "slide", "--json")
    assert {tuple(r["pairs"]) for r in json.loads(res.output)["rows"]} == {("slide@none",)}


def test_fit_with_half_life_weights_sessions(table_path, tmp_path):
    out = tmp_path / "w.json"
    assert (
        _run("fit", table_path, "--task", "stiffness", "-o", out, "--half-life", "1").exit_code == 0
    )
    beliefs, _ = read_beliefs(out)
    w = beliefs.weights_  # per class: 6 trials of session "0" (older, weight 0.5), 6 of "1"
    np.testing.assert_allclose(w, 6 * 0.5 + 6 * 1.0)


def test_errors_are_one_line(table_path, tmp_path):
    runner = CliRunner()
    res = runner.invoke(
        cli, ["fit", str(table_path), "--task", "colour", "-o", str(tmp_path / "x.json")]
    )
    assert res.exit_code == 2 and "error:" in res.output and "colour" in res.output
    assert "Traceback" not in res.output
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "something else"}')
    res = runner.invoke(cli, ["rank", str(bad)])
    assert res.exit_code == 2 and "bad.json" in res.output and "format" in res.output
    out = tmp_path / "b.json"
    runner.invoke(
        cli, ["fit", str(table_path), "--task", "stiffness", "-o", str(out), "--movement", "press"]
    )
    res = runner.invoke(cli, ["classify", str(out), str(table_path)])
    assert res.exit_code == 2 and "slide@none" in res.output and "pair" in res.output
    res = runner.invoke(cli, ["rank", str(out), "--prior", "hard"])
    assert res.exit_code == 2 and "--prior" in res.output
    res = runner.invoke(
        cli, ["fit", str(out), "--task", "stiffness", "-o", str(tmp_path / "y.json")]
    )
    assert res.exit_code == 2 and "features table" in res.output


@pytest.fixture(scope="module")
def sim_sessions(tmp_path_factory):
    """Two simulated CySkin sessions (train, new) of 8 objects x 2 pairs, different seeds."""
    d = tmp_path_factory.mktemp("sim")
    for name, seed in (("train", 0), ("new", 1)):
        args = ["acquire", "sim", "cyskin", "-o", d / f"{name}.mcap", "--repeats", "4"]
        args += ["--seed", seed, "--morphologies", "0mm", "--Ax=-2.5,2.5", "--Ay", "0"]
        assert _run(*args).exit_code == 0
    return d


def test_classify_encodes_new_mcap_trials_with_the_training_encoder(sim_sessions, tmp_path):
    from tacticli.viz.readback import read_rrd

    d = sim_sessions
    table = tmp_path / "train.features.parquet"
    assert _run("encode", "pca", d / "train.mcap", "-o", table, "--components", "2").exit_code == 0
    beliefs = tmp_path / "stiffness.beliefs.json"
    assert _run("fit", table, "--task", "stiffness", "-o", beliefs).exit_code == 0
    assert read_beliefs(beliefs)[1]["encoder"]["kind"] == "pca"  # fit keeps the encoder

    rrd = tmp_path / "classify.rrd"
    res = _run("classify", beliefs, d / "new.mcap", "--json", "--rrd", rrd)
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)  # the progress bar and "wrote classify.rrd" go to stderr
    assert len(doc["rows"]) == 8 * 2 * 4
    for r in doc["rows"]:
        assert sum(r["posterior"]) == pytest.approx(1.0)
        assert r["p"] == max(r["posterior"])
        assert r["predicted"] == doc["classes"][int(np.argmax(r["posterior"]))]
    assert doc["accuracy"] > 0.85  # two stiffness classes, trials the fit never saw

    # the same numbers by the long way: encode with --using, then classify the table
    new_table = tmp_path / "new.features.parquet"
    assert _run("encode", "pca", d / "new.mcap", "-o", new_table, "--using", table).exit_code == 0
    via_table = json.loads(_run("classify", beliefs, new_table, "--json").stdout)
    assert via_table["rows"] == doc["rows"]

    contents = read_rrd(rrd)
    assert {
        "/classify/posterior/bars",
        "/classify/summary",
        "/classify/confusion/image",
    } <= set(contents.entities)


def test_classify_mcap_needs_an_encoder(table_path, sim_sessions, tmp_path):
    out = tmp_path / "b.json"
    assert _run("fit", table_path, "--task", "stiffness", "-o", out).exit_code == 0
    res = CliRunner().invoke(cli, ["classify", str(out), str(sim_sessions / "new.mcap")])
    assert res.exit_code == 2 and "b.json" in res.output and "meta.encoder" in res.output
    assert "--using" in res.output and "Traceback" not in res.output
    # a beliefs file whose saved encoder was damaged by hand
    doc = json.loads(out.read_text())
    doc["meta"]["encoder"] = {"kind": "pca", "pairs": "x"}
    out.write_text(json.dumps(doc))
    res = CliRunner().invoke(cli, ["classify", str(out), str(sim_sessions / "new.mcap")])
    assert res.exit_code == 2 and "b.json: meta.encoder: not a saved encoder" in res.output
    assert "Traceback" not in res.output


def test_rank_takes_a_prior_file_in_every_documented_form(table_path, tmp_path):
    out = tmp_path / "b.json"
    assert _run("fit", table_path, "--task", "stiffness", "-o", out).exit_code == 0
    beliefs, _ = read_beliefs(out)
    ref = {r.pair: r.b_hat for r in rank(beliefs, prior={"hard": 0.9, "soft": 0.1})}
    one_object = json.loads(_run("classify", out, table_path, "--per-object", "--json").stdout)
    one_object["rows"] = one_object["rows"][:1]
    p_steel = dict(zip(one_object["classes"], one_object["rows"][0]["posterior"], strict=True))
    ref_steel = {r.pair: r.b_hat for r in rank(beliefs, prior=p_steel)}
    for name, doc, want in (
        ("map.json", {"hard": 9, "soft": 1}, ref),  # normalised
        ("list.json", [0.9, 0.1], ref),  # in class order: hard, soft
        ("post.json", {"classes": ["soft", "hard"], "posterior": [0.1, 0.9]}, ref),
        ("classify.json", one_object, ref_steel),
    ):
        f = tmp_path / name
        f.write_text(json.dumps(doc))
        res = _run("rank", out, "--priors", f, "--json")
        assert res.exit_code == 0, res.output
        got = {r["pair"]: r["b_hat"] for r in json.loads(res.stdout)["ranking"]}
        assert got == pytest.approx(want, rel=1e-12), name
    runner = CliRunner()
    for doc, field, what in (
        ({"hard": 0.5, "metal": 0.5}, "prior", "unknown classes ['metal']"),
        ([0.5], "prior", "expected 2 probabilities"),
        ({"hard": -1, "soft": 1}, "prior", "probability >= 0"),
        ({"classes": ["hard"], "rows": [{}, {}]}, "rows", "holds 2 rows"),
    ):
        f = tmp_path / "bad.json"
        f.write_text(json.dumps(doc))
        res = runner.invoke(cli, ["rank", str(out), "--priors", str(f)])
        assert res.exit_code == 2 and f"bad.json: {field}: " in res.output, res.output
        assert what in res.output and "Traceback" not in res.output
    res = runner.invoke(cli, ["rank", str(out), "--priors", str(f), "--prior", "hard=1"])
    assert res.exit_code == 2 and "not both" in res.output


def test_fit_shows_the_auto_choice_and_classify_reports_calibration(table_path, tmp_path):
    from tacticli.beliefs.calibration import calibration_summary
    from tacticli.features import read_table
    from tacticli.viz.blueprints import entity
    from tacticli.viz.readback import read_rrd

    out = tmp_path / "auto.npz"
    res = _run("fit", table_path, "--task", "stiffness", "-o", out)  # defaults: auto, temperature
    assert res.exit_code == 0, res.output
    header = res.output.splitlines()[0].split()
    assert header[:8] == ["pair", "dims", "trials", "classes", "min_per_class", "density",
                          "temperature", "cv_log_p"]  # fmt: skip
    assert {"cv_full", "cv_diag", "cv_pooled", "cv_shrunk", "cv_student"} <= set(header)
    beliefs, _ = read_beliefs(out)
    info = json.loads(_run("fit", table_path, "--task", "stiffness", "-o", out, "--json").output)
    for p in info["pairs"]:
        assert p["density"] == beliefs.choice_[p["pair"]]
        assert p["temperature"] == pytest.approx(beliefs.temperature_[p["pair"]])
        assert p["cv_log_p"] == max(p["cv_scores"].values())
    rrd = tmp_path / "c.rrd"
    res = _run("classify", out, table_path, "--rrd", rrd)
    assert res.exit_code == 0, res.output
    assert "wrong claims at p >= 0.98:" in res.output and "ECE" in res.output
    got = json.loads(_run("classify", out, table_path, "--json").output)
    # the summary is the calibration of the rows printed: recomputed from them
    rows = got["rows"]
    ref = calibration_summary(
        [r["p"] for r in rows],
        [r["true"] == r["predicted"] for r in rows],
        posterior=[r["posterior"] for r in rows],
        truth=[got["classes"].index(r["true"]) for r in rows],
    )
    rel = got["calibration"].pop("reliability")
    assert rel == {k: pytest.approx(v) for k, v in ref.pop("reliability").items()}
    assert got["calibration"] == pytest.approx(ref)
    table = read_table(table_path)
    post = beliefs.predict_proba(table.X, table.pair)
    np.testing.assert_allclose([r["posterior"] for r in rows], post, rtol=1e-12)
    logged = read_rrd(rrd)
    bins = logged[entity("classify", "calibration") + "/bins"].static
    pts = np.asarray(bins["Points2D:positions"])
    np.testing.assert_allclose(pts, np.c_[rel["confidence"], rel["accuracy"]], rtol=1e-6)


def test_classify_reports_accuracy_and_confusion_on_the_object_task(table_path, tmp_path):
    from sklearn.metrics import confusion_matrix

    beliefs = tmp_path / "obj.beliefs.json"
    assert _run("fit", table_path, "--task", "object", "-o", beliefs).exit_code == 0
    doc = json.loads(_run("classify", beliefs, table_path, "--json").stdout)
    assert all(r["true"] is not None for r in doc["rows"])  # the object column is the truth
    true = [r["true"] for r in doc["rows"]]
    pred = [r["predicted"] for r in doc["rows"]]
    assert doc["accuracy"] == pytest.approx(
        np.mean([t == p for t, p in zip(true, pred, strict=True)])
    )
    res = _run("classify", beliefs, table_path)
    assert res.exit_code == 0, res.output
    assert f"accuracy {doc['accuracy']:.4g} over {len(true)} labelled trials" in res.output
    # the confusion table: rows true, columns predicted, against scikit-learn's count
    want = confusion_matrix(true, pred, labels=doc["classes"])
    lines = res.output.split("confusion (rows: true class, columns: predicted):")[1].splitlines()
    header = next(ln for ln in lines if ln.startswith("true"))
    assert header.split()[3:] == doc["classes"]  # "true \ predicted" then the classes
    body = [ln.split() for ln in lines if ln.split() and ln.split()[0] in doc["classes"]]
    got = np.array([[int(v) for v in row[1 : 1 + len(doc["classes"])]] for row in body])
    np.testing.assert_array_equal(got, want)
