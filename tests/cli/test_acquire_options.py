"""Options of ``acquire sim cyskin|biotac`` checked for their effect (issue 19 part 4): the
probe's angular frequencies ``--wy/--wz`` in the recorded displacement, ``--session``,
``--seed`` (same seed, same file), ``--format csv`` (the same trials as the MCAP),
``--heatmap`` and ``--rrd/--connect/--spawn`` (the recording's raw signals read back)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tacticli.store import read_trials

from .conftest import invoke


def _frequency(t_s: np.ndarray, travel: np.ndarray) -> float:
    """The w of ``A (cos(w t) - 1)`` that fits ``travel`` best (least squares over a fine grid)."""
    grid = np.linspace(0.05, 6.0, 1200)
    best, err = 0.0, np.inf
    for w in grid:
        basis = np.cos(w * t_s) - 1.0
        a = basis @ travel / max(basis @ basis, 1e-12)
        e = np.sum((travel - a * basis) ** 2)
        if e < err:
            best, err = w, e
    return best


def test_sim_cyskin_wy_wz_session_heatmap_and_rrd(viz, tmp_path):
    out = tmp_path / "c.mcap"
    objects = tmp_path / "objects.yaml"
    objects.write_text(
        "- {name: rrh, geometry: round, texture: rough, stiffness: hard}\n"
        "- {name: ssh, geometry: edged, texture: smooth, stiffness: hard}\n"
    )
    c = viz.run(
        "acquire", "sim", "cyskin", "-o", out, "--objects", objects, "--repeats", "2",
        "--morphologies", "0mm", "--Ax", "0", "--Ay", "2.5", "--Az", "1", "--wy", "2",
        "--wz", "0.5", "--session", "lab7", "--displacement", "--heatmap", "every", "--json",
    )  # fmt: skip
    (row,) = json.loads(c.stdout)
    trials = read_trials(out)
    assert row["trials"] == len(trials) == 4
    for t in trials:
        assert t.session == "lab7"
        assert (t.movement.params["wy"], t.movement.params["wz"]) == (2.0, 0.5)
    # the probe really moved at those frequencies: y at wy = 2, z (depth) at wz = 0.5 rad/s
    t = trials[0]
    disp = t.streams["robot/displacement"]
    ts = (disp.device_t_ns - disp.device_t_ns[0]) / 1e9
    assert _frequency(ts, disp["disp_mm"][:, 1]) == pytest.approx(2.0, rel=0.1)
    assert _frequency(ts, -disp["disp_mm"][:, 2]) == pytest.approx(0.5, rel=0.1)
    # --heatmap every: one image per frame; the taxel series are every stored value
    frames = sum(len(t.streams["cyskin/0"]) for t in trials)
    assert c["/raw/cyskin/0/heatmap"].rows.num_rows == frames
    got = c["/raw/cyskin/0/taxels"].array("Scalars:scalars", "trial", "sample_time")
    stored = np.concatenate([t.streams["cyskin/0"]["taxels"] for t in trials])
    np.testing.assert_array_equal(got, stored)
    assert c["/raw/robot/displacement/disp_mm"].rows.num_rows == frames


def test_sim_biotac_seed_format_csv_and_rrd(viz, tmp_path):
    common = ("--movements", "slide", "--trials", "1", "--sessions", "1")
    a, other = tmp_path / "a.mcap", tmp_path / "o.mcap"
    c = viz.run("acquire", "sim", "biotac", "-o", a, *common, "--seed", "4", "--heatmap", "off")
    invoke("acquire", "sim", "biotac", "-o", other, *common, "--seed", "5")
    ta, to = read_trials(a), read_trials(other)
    pdc = [np.asarray(t.streams["biotac/F0"]["pdc"]) for t in ta]
    assert not all(
        np.array_equal(p, t.streams["biotac/F0"]["pdc"]) for p, t in zip(pdc, to, strict=True)
    )
    # the .rrd: every PDC value of every trial, and no heatmap (BioTac has none; --heatmap off)
    got = c["/raw/biotac/F0/pdc"].array("Scalars:scalars", "trial", "sample_time")[:, 0]
    np.testing.assert_array_equal(got, np.concatenate(pdc))
    assert not [p for p in c.paths() if "heatmap" in p]
    # --format csv with the same seed: per-trial logs in a folder, holding the MCAP's trials
    logs = tmp_path / "logs"
    res = invoke("acquire", "sim", "biotac", "-o", logs, *common, "--seed", "4",
                 "--format", "csv", "--json")  # fmt: skip
    (row,) = json.loads(res.stdout)
    files = sorted(logs.rglob("*_bio.csv"))
    assert row["files"] == len(files) == len(ta)
    imported = tmp_path / "imported.mcap"
    regex = r"(?P<object>[^/]+)_(?P<session>[^_/-]+)-(?P<movement>[a-z]+)-(?P<trial>\d+)_bio\.csv$"
    invoke("import", "csv", str(logs / "*" / "*_bio.csv"), "-o", imported, "--sensor", "biotac",
           "--labels-regex", regex)  # fmt: skip
    key = lambda t: (t.object, t.session, t.movement.id)  # noqa: E731
    back = {key(t): np.asarray(t.streams["biotac/F0"]["pdc"]) for t in read_trials(imported)}
    want = {key(t): np.asarray(t.streams["biotac/F0"]["pdc"]) for t in ta}
    assert back.keys() == want.keys() and len(want) == len(ta)
    assert all(np.array_equal(back[k], want[k]) for k in want)
