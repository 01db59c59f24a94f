"""Options of ``import csv|phac|rosbag|scimeca`` checked for their effect (issue 19 part 4):
``--labels-csv``, ``--session/--morphology`` on every trial, ``--trial-gap`` with
``--contact-threshold`` (a threshold above the contact's rise finds no contact to split on),
``--json`` (the summary as printed), ``--heatmap`` and ``--rrd/--connect/--spawn`` (every
imported value read back)."""

from __future__ import annotations

import json

import numpy as np

from tacticli.store import read_trials
from tests.importers import rosbag_writer as rw
from tests.importers.conftest import tiny_scimeca
from tests.importers.test_rosbag import _shadow_messages

from .conftest import invoke


def _write_csv(path, cols):
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(cols)
    rows = np.column_stack([cols[n] for n in names])
    path.write_text(",".join(names) + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")


def test_import_csv_labels_csv_session_morphology_heatmap_json_and_rrd(viz, tmp_path):
    rng = np.random.default_rng(5)
    data = {}
    for name in ("a.csv", "b.csv"):
        taxels = rng.integers(0, 60000, (5, 7))
        _write_csv(tmp_path / "logs" / name, {f"taxel{i + 1}": taxels[:, i] for i in range(7)})
        data[name] = taxels
    mapping = tmp_path / "labels.csv"
    mapping.write_text("file,object,texture\na.csv,cube,rough\nb.csv,ball,smooth\n")
    out = tmp_path / "o.mcap"
    c = viz.run(
        "import", "csv", str(tmp_path / "logs" / "*.csv"), "--sensor", "cyskin", "-o", out,
        "--labels-csv", mapping, "--movement", "press", "--morphology", "3mm", "--session", "lab",
        "--rate-hz", "50", "--heatmap", "off", "--json",
    )  # fmt: skip
    summary = json.loads(c.stdout)
    assert summary["trials"] == 2
    trials = {t.object: t for t in read_trials(out)}
    assert set(trials) == {"cube", "ball"}
    assert (
        trials["cube"].labels["texture"] == "rough" and trials["ball"].labels["texture"] == "smooth"
    )
    for t in trials.values():
        assert (t.session, t.morphology.id, t.pair) == ("lab", "3mm", "press@3mm")
    np.testing.assert_array_equal(trials["cube"].streams["cyskin/0"]["taxels"], data["a.csv"])
    got = c["/raw/cyskin/0/taxels"].array("Scalars:scalars", "trial", "sample_time")
    np.testing.assert_array_equal(
        np.sort(got, axis=0), np.sort(np.vstack(list(data.values())), axis=0)
    )
    assert not [p for p in c.paths() if "heatmap" in p]  # --heatmap off


def test_import_rosbag_trial_gap_contact_threshold_session_morphology_and_rrd(viz, tmp_path):
    ts = rw.typestore("ros1")
    touching = lambda i: 10 <= i < 20 or 35 <= i < 45  # noqa: E731  (PDC +300 counts)
    msgs, _ = _shadow_messages(ts, "ros1", n=60, electrodes=19, start_contact=touching)
    bag = rw.write_bag(tmp_path / "gaps.bag", "ros1", msgs)
    out = tmp_path / "g.mcap"
    common = ["import", "rosbag", bag, "--object", "mug", "--movement", "grasp", "--trial-gap",
              "0.1"]  # fmt: skip
    c = viz.run(
        *common, "-o", out, "--contact-threshold", "100", "--session", "s9", "--morphology",
        "glove", "--heatmap", "every", "--json",
    )  # fmt: skip
    assert json.loads(c.stdout)["trials"] == 2
    trials = read_trials(out)
    assert len(trials) == 2 and {(t.session, t.morphology.id) for t in trials} == {("s9", "glove")}
    pdc = np.concatenate([t.streams["biotac/F0"]["pdc"] for t in trials])
    got = c["/raw/biotac/F0/pdc"].array("Scalars:scalars", "trial", "sample_time")[:, 0]
    np.testing.assert_array_equal(got, pdc)
    # above the 300-count rise nothing is contact: a one-line error naming the option
    res = invoke(*common, "-o", tmp_path / "h.mcap", "--contact-threshold", "400", ok=False)
    assert res.exit_code != 0 and "Traceback" not in res.output
    assert "no contact found (PDC never rises 400 counts" in res.output


def test_import_phac_json_heatmap_and_rrd(datasets, viz, tmp_path):
    src = datasets / "phac2-hold" / "acrylic_211_01_HOLD.mat"
    out = tmp_path / "p.mcap"
    c = viz.run("import", "phac", src, "-o", out, "--session", "d0", "--heatmap", "trial", "--json")
    summary = json.loads(c.stdout)
    (trial,) = read_trials(out)
    assert summary["trials"] == 1 and trial.session == "d0"
    for name, stream in trial.streams.items():
        if name.startswith("biotac/"):
            got = c[f"/raw/{name}/pdc"].array("Scalars:scalars", "trial", "sample_time")[:, 0]
            np.testing.assert_array_equal(got, stream["pdc"])


def test_import_scimeca_heatmap_and_rrd(datasets, viz, tmp_path):
    root = tiny_scimeca(datasets, tmp_path / "src", n=2)
    out = tmp_path / "exp1.mcap"
    c = viz.run("import", "scimeca", root / "experiment_1", "-o", out, "--heatmap", "trial")
    trials = read_trials(out)
    stored = np.concatenate([t.streams["cyskin/0"]["taxels"] for t in trials])
    got = c["/raw/cyskin/0/taxels"].array("Scalars:scalars", "trial", "sample_time")
    np.testing.assert_array_equal(got, stored)
    assert c["/raw/cyskin/0/heatmap"].rows.num_rows == len(trials)  # one image per trial
