"""Raw signals in the .rrd, read back with rerun's own chunk reader."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.store import read_trials
from tacticli.viz import Sink
from tacticli.viz.raw import (
    CYSKIN_HEX_LAYOUT,
    HEATMAP_PX_PER_PITCH,
    heatmap_images,
    hex_index_map,
    log_trials,
    peak_frame,
    trial_slot_ns,
)
from tacticli.viz.readback import read_rrd

ORDER = ("trial", "sample_time")


def _log(tmp_path: Path, trials, **kw) -> Path:
    out = tmp_path / "raw.rrd"
    with Sink(out, command="info") as sink:
        log_trials(sink, trials, **kw)
    return out


def test_cyskin_taxels_equal_the_stored_values(tmp_path: Path, cyskin) -> None:
    c = read_rrd(_log(tmp_path, cyskin, max_rows=10))  # small batches: many send_columns calls
    ent = c["/raw/cyskin/0/taxels"]
    expected = np.concatenate([t.streams["cyskin/0"]["taxels"] for t in cyskin])
    np.testing.assert_array_equal(ent.array("Scalars:scalars", *ORDER), expected)
    rows = ent.sorted(*ORDER)
    trial = np.asarray(rows.column("trial").to_pylist())
    np.testing.assert_array_equal(trial, np.repeat(np.arange(len(cyskin)), 6))
    sample = rows.column("sample_time").cast("int64").to_numpy().reshape(len(cyskin), 6)
    # each trial's own clock, shifted to start on a whole second after the previous trial
    np.testing.assert_array_equal(
        sample - sample[:, :1], np.tile(np.arange(6) * 20_000_000, (len(cyskin), 1))
    )
    starts = sample[:, 0]
    slots = [
        trial_slot_ns(int(t.streams["cyskin/0"].t_ns.max() - t.start_ns) + 20_000_000)
        for t in cyskin
    ]
    np.testing.assert_array_equal(starts, np.concatenate([[0], np.cumsum(slots)[:-1]]))
    assert np.all(starts % 1_000_000_000 == 0) and np.all(np.diff(starts) > 5 * 20_000_000)
    # a recording of a file puts each trial's line on ``time`` (its start), not every frame
    assert c.timelines("/raw/cyskin/0/taxels") == {"trial", "sample_time"}
    lines = c["/raw/trials"].sorted("trial")
    np.testing.assert_array_equal(
        lines.column("time").cast("int64").to_numpy(), [t.start_ns for t in cyskin]
    )
    assert ent.static["SeriesLines:names"] == [f"taxel {j}" for j in range(7)]
    assert c.blueprints == 1


def test_trial_log_names_every_trial(tmp_path: Path, cyskin) -> None:
    c = read_rrd(_log(tmp_path, cyskin))
    text = [r[0] for r in c["/raw/trials"].values("TextLog:text", "trial")]
    assert len(text) == len(cyskin)
    for line, t in zip(text, cyskin, strict=True):
        assert line.startswith(f"{t.trial_id}: {t.object} {t.pair}")


def test_hex_layout_cells() -> None:
    idx = hex_index_map()
    counts = np.bincount(idx[idx >= 0], minlength=7)
    assert len(counts) == 7 and counts.min() > 0
    # every cell is the same hexagon: equal areas up to pixel rounding
    assert counts.max() - counts.min() <= 0.1 * counts.mean()
    # each cell's centroid sits on its taxel's centre (pixels -> pitch units)
    ys, xs = np.nonzero(idx >= 0)
    lo = CYSKIN_HEX_LAYOUT.min(axis=0) - 0.6
    for k in range(7):
        m = idx[ys, xs] == k
        cx = lo[0] + (xs[m].mean() + 0.5) / HEATMAP_PX_PER_PITCH
        cy = lo[1] + (ys[m].mean() + 0.5) / HEATMAP_PX_PER_PITCH
        np.testing.assert_allclose([cx, cy], CYSKIN_HEX_LAYOUT[k], atol=0.5 / HEATMAP_PX_PER_PITCH)


def test_heatmap_pixels_show_the_taxel_values(tmp_path: Path, cyskin) -> None:
    c = read_rrd(_log(tmp_path, cyskin, heatmap="every"))
    ent = c["/raw/cyskin/0/heatmap"]
    idx = hex_index_map()
    fmt = ent.static["DepthImage:format"][0]
    assert (fmt["height"], fmt["width"]) == idx.shape
    buffers = ent.values("DepthImage:buffer", *ORDER)
    imgs = np.stack([np.frombuffer(bytes(b[0]), np.float16).reshape(idx.shape) for b in buffers])
    exact = np.concatenate([t.streams["cyskin/0"]["taxels"] for t in cyskin])
    taxels = exact.astype(np.float16)  # half floats: exact to 2048, 0.05 % above
    np.testing.assert_allclose(taxels, exact, rtol=5e-4)
    assert imgs.shape[0] == len(taxels)
    for k in range(7):  # every pixel of cell k holds taxel k's value, frame by frame
        np.testing.assert_array_equal(
            imgs[:, idx == k], np.repeat(taxels[:, k : k + 1], (idx == k).sum(), axis=1)
        )
    assert np.all(imgs[:, idx < 0] == 0)
    np.testing.assert_array_equal(heatmap_images(taxels[:1], idx)[0][idx == 3], taxels[0, 3])
    lo, hi = ent.static["DepthImage:depth_range"][0]
    assert (lo, hi) == (exact.min(), exact.max())


def test_heatmap_by_default_one_image_per_trial_at_its_peak_frame(tmp_path: Path, cyskin) -> None:
    c = read_rrd(_log(tmp_path, cyskin))
    ent = c["/raw/cyskin/0/heatmap"]
    idx = hex_index_map()
    rows = ent.sorted(*ORDER)
    assert rows.column("trial").to_pylist() == list(range(len(cyskin)))
    imgs = [
        np.frombuffer(bytes(b[0]), np.float16).reshape(idx.shape)
        for b in rows.column("DepthImage:buffer").to_pylist()
    ]
    for img, t in zip(imgs, cyskin, strict=True):
        x = t.streams["cyskin/0"]["taxels"].astype(float)
        k = int(np.argmax(np.abs(x - x[0]).sum(axis=1)))  # a plain loop's peak
        assert peak_frame(x) == k
        for j in range(7):
            assert np.all(img[idx == j] == np.float16(x[k, j]))
    # the exact series stay complete
    assert len(c["/raw/cyskin/0/taxels"].rows) == sum(len(t.streams["cyskin/0"]) for t in cyskin)
    # and it is labelled with taxel numbers in the series' colours
    numbers = c["/raw/cyskin/0/heatmap/numbers"].static
    assert numbers["Points2D:labels"] == [f"taxel {j}" for j in range(7)]


def test_heatmap_off_logs_only_the_series(tmp_path: Path, cyskin) -> None:
    c = read_rrd(_log(tmp_path, cyskin, heatmap="off"))
    assert "/raw/cyskin/0/heatmap" not in c and "/raw/cyskin/0/taxels" in c
    with pytest.raises(ValueError, match="heatmap"):
        _log(tmp_path, cyskin, heatmap="sometimes")


def test_biotac_channels_at_their_own_rates(tmp_path: Path, biotac) -> None:
    c = read_rrd(_log(tmp_path, biotac))
    assert set(c.paths("/raw/biotac/F0")) == {
        f"/raw/biotac/F0/{ch}" for ch in ("electrodes", "pdc", "tac", "tdc", "pac")
    }
    el = np.concatenate([t.streams["biotac/F0"]["electrodes"] for t in biotac])
    np.testing.assert_array_equal(
        c["/raw/biotac/F0/electrodes"].array("Scalars:scalars", *ORDER), el
    )
    for ch in ("pdc", "tac", "tdc"):
        want = np.concatenate([t.streams["biotac/F0"][ch] for t in biotac])
        np.testing.assert_array_equal(
            c[f"/raw/biotac/F0/{ch}"].array("Scalars:scalars", *ORDER)[:, 0], want
        )
    # PAC: every sample of a trial, exact and in time order, in one bar chart per trial
    pac = c["/raw/biotac/F0/pac"].sorted(*ORDER)
    assert pac.column("trial").to_pylist() == list(range(len(biotac)))
    starts = c["/raw/biotac/F0/pdc"].sorted(*ORDER).column("sample_time").cast("int64")
    first = np.cumsum([0] + [len(t.streams["biotac/F0"]) for t in biotac])[:-1]
    np.testing.assert_array_equal(
        pac.column("sample_time").cast("int64").to_numpy(), starts.to_numpy()[first]
    )
    for cell, t in zip(pac.column("BarChart:values").to_pylist(), biotac, strict=True):
        want = np.asarray(t.streams["biotac/F0"]["pac"])
        (tensor,) = cell
        assert tensor["shape"] == [want.size]  # 1-D: a bar per sample
        np.testing.assert_array_equal(tensor["buffer"], want.reshape(-1))
    disp = np.concatenate([t.streams["robot/displacement"]["disp_mm"] for t in biotac])
    np.testing.assert_array_equal(
        c["/raw/robot/displacement/disp_mm"].array("Scalars:scalars", *ORDER), disp
    )


def test_biotac_pac_one_row_per_sample_as_the_live_view_logs_it(tmp_path: Path, biotac) -> None:
    c = read_rrd(_log(tmp_path, biotac, pac="samples", host_time=True))
    # PAC: 22 samples per 10 ms frame, each on its own timestamp (2.2 kHz)
    pac = c["/raw/biotac/F0/pac"].sorted("time")
    t_ns = pac.column("time").cast("int64").to_numpy()
    frames = np.concatenate([t.streams["biotac/F0"].t_ns for t in biotac])
    want_t = (frames[:, None] + (np.arange(22) * 10_000_000) // 22).reshape(-1)
    np.testing.assert_array_equal(t_ns, want_t)
    want_v = np.concatenate([t.streams["biotac/F0"]["pac"] for t in biotac]).reshape(-1)
    np.testing.assert_array_equal(
        np.asarray(pac.column("Scalars:scalars").to_pylist())[:, 0], want_v
    )
    within = np.diff(t_ns.reshape(len(biotac), -1), axis=1)
    np.testing.assert_allclose(1e9 / within.mean(), 2200, rtol=1e-3)
    assert c.timelines("/raw/biotac/F0/pdc") == {"trial", "sample_time", "time"}


def test_info_rrd_logs_the_file_it_summarises(
    tmp_path: Path, cyskin_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """...and a second look is served by the decoded-trials cache: it decodes nothing."""
    from tacticli.store import reader

    real = reader.decode_stream

    def headers_only(*args, **kwargs):  # info itself reads headers: decode=False
        decode = args[2] if len(args) > 2 else kwargs.get("decode", True)
        assert not decode, "the second info --rrd decoded frames"
        return real(*args, **kwargs)

    monkeypatch.setenv("TACTICLI_CACHE", str(tmp_path / "cache"))
    stored = read_trials(cyskin_file)
    want = np.concatenate([t.streams["cyskin/0"]["taxels"] for t in stored])
    for i in range(2):
        out = tmp_path / f"info{i}.rrd"
        res = CliRunner().invoke(cli, ["info", str(cyskin_file), "--rrd", str(out)])
        assert res.exit_code == 0, res.output
        assert "trials" in res.output
        c = read_rrd(out)
        taxels = c["/raw/cyskin/0/taxels"].array("Scalars:scalars", *ORDER)
        np.testing.assert_array_equal(taxels, want)
        assert len(c["/raw/trials"].rows) == len(stored)
        monkeypatch.setattr(reader, "decode_stream", headers_only)


def test_info_without_options_writes_nothing(tmp_path: Path, cyskin_file: Path) -> None:
    res = CliRunner().invoke(cli, ["info", str(cyskin_file)])
    assert res.exit_code == 0 and "wrote" not in res.output
    assert list(tmp_path.iterdir()) == []


def test_scimeca_touches(tmp_path: Path, datasets: Path) -> None:
    from tacticli.importers.scimeca import read_scimeca

    trials = list(itertools.islice(read_scimeca(datasets / "scimeca2020" / "experiment_1"), 12))
    c = read_rrd(_log(tmp_path, trials))
    ent = c["/raw/cyskin/0/taxels"]
    assert len(ent.rows) == 12 * 4
    want = np.concatenate([t.streams["cyskin/0"]["taxels"] for t in trials])
    np.testing.assert_array_equal(ent.array("Scalars:scalars", *ORDER), want)


def test_phac_trial(tmp_path: Path, datasets: Path) -> None:
    from tacticli.importers.phac import read_phac

    trials = list(itertools.islice(read_phac(datasets / "phac2-hold"), 1))
    c = read_rrd(_log(tmp_path, trials))
    s = trials[0].streams["biotac/F1"]
    ((tensor,),) = c["/raw/biotac/F1/pac"].rows.column("BarChart:values").to_pylist()
    assert tensor["shape"] == [22 * len(s)]  # every sample of the real trial, exact
    np.testing.assert_array_equal(tensor["buffer"], s["pac"].reshape(-1))
    np.testing.assert_array_equal(
        c["/raw/biotac/F1/tdc"].array("Scalars:scalars", *ORDER)[:, 0], s["tdc"]
    )
    effort = trials[0].streams["robot/displacement"]["effort"]
    np.testing.assert_array_equal(
        c["/raw/robot/displacement/effort"].array("Scalars:scalars", *ORDER), effort
    )


@pytest.mark.parametrize("args", [[], ["--connect", "http://127.0.0.1:9876"]])
def test_sink_rejects_bad_targets(tmp_path: Path, args: list[str]) -> None:
    from tacticli.errors import InputError

    with pytest.raises(InputError):
        Sink(None, connect=args[1] if args else None)
