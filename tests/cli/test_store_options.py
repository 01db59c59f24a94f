"""Options of ``info``, ``export ros2`` and ``run`` checked for their effect (issue 19 part 4):
``info --heatmap every`` (one image per frame, the series exact), ``export ros2 --json`` (the
trial count as written, read back with rosbags), ``run --no-cache`` (steps run again instead of
coming from the cache)."""

from __future__ import annotations

import json

import numpy as np

from tacticli.store import read_trials, write_session

from .conftest import invoke


def test_info_heatmap_every_logs_one_image_per_frame(cyskin_dir, viz, tmp_path):
    small = tmp_path / "two.mcap"
    trials = read_trials(cyskin_dir / "day1.mcap")[:2]
    write_session(small, trials)
    c = viz.run("info", small, "--heatmap", "every")
    frames = sum(len(t.streams["cyskin/0"]) for t in trials)
    assert c["/raw/cyskin/0/heatmap"].rows.num_rows == frames
    got = c["/raw/cyskin/0/taxels"].array("Scalars:scalars", "trial", "sample_time")
    np.testing.assert_array_equal(
        got, np.concatenate([t.streams["cyskin/0"]["taxels"] for t in trials])
    )
    trial = viz.run("info", small, "--heatmap", "trial", name="t.rrd", stream=False)
    assert trial["/raw/cyskin/0/heatmap"].rows.num_rows == 2


def test_export_ros2_json_counts_what_the_bag_holds(cyskin_dir, tmp_path):
    from rosbags.highlevel import AnyReader

    small = tmp_path / "two.mcap"
    write_session(small, read_trials(cyskin_dir / "day2.mcap")[:3])
    out = tmp_path / "bag"
    doc = json.loads(invoke("export", "ros2", small, "-o", out, "--json").stdout)
    assert doc["trials"] == 3 and doc["problems"] == 0 and doc["problem_list"] == []
    with AnyReader([out]) as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
    assert sum(n for t, n in topics.items() if "cyskin" in t) == 3 * 100  # every frame


def test_run_no_cache_runs_the_steps_again(cyskin_table, tmp_path):
    recipe = tmp_path / "r.yaml"
    recipe.write_text(
        f"name: tiny\noutput: {tmp_path / 'out'}\nsteps:\n"
        f"  - fit:\n      input: {cyskin_table}\n      task: texture\n      covariance: diag\n"
        "  - rank:\n      input: fit\n"
    )

    def cached(*extra):
        doc = json.loads(invoke("run", recipe, "--json", *extra).stdout)
        return [s["cached"] for s in doc["steps"]]

    assert cached() == [False, False]
    assert cached() == [True, True]
    assert cached("--no-cache") == [False, False]
