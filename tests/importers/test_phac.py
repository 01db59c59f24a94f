from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from tacticli.importers.phac import COMPLIANCE, parse_name, read_phac
from tacticli.store import read_trials

FIELDS = {"electrodes": "Electrodes", "pdc": "pdc", "tac": "tac", "tdc": "tdc", "pac": "pac"}


@pytest.fixture(scope="module")
def mats(datasets) -> dict[str, dict]:
    """Every PHAC-2 file read independently with scipy, by trial id."""
    files = sorted((datasets / "phac2-hold").glob("*_HOLD.mat"))
    return {p.name.removesuffix("_HOLD.mat"): scipy.io.loadmat(p) for p in files}


@pytest.fixture(scope="module")
def trials(phac_hold):
    return read_trials(phac_hold.path)


def test_counts_fingers_and_rates(trials, phac_hold, mats):
    assert len(trials) == 60
    assert all(t.complete and t.sensor == "biotac" for t in trials)
    assert Counter(t.object for t in trials) == {
        "acrylic_211": 10,
        "black_foam_110": 10,
        "car_sponge_101": 10,
        "flour_sack_410": 10,
        "kitchen_sponge_114": 10,
        "steel_vase_702": 10,
    }
    for t in trials:
        assert set(t.streams) == {"biotac/F0", "biotac/F1", "robot/displacement"}
        for s in t.streams.values():
            assert len(s) == mats[t.trial_id]["JPos"].shape[1]
            assert np.all(np.diff(s.t_ns) == 10_000_000)  # 100 Hz
        for f in ("F0", "F1"):
            assert t.streams[f"biotac/{f}"]["pac"].shape == (len(s), 22)
            assert t.streams[f"biotac/{f}"]["electrodes"].shape == (len(s), 19)
        assert t.movement.id == "hold" and t.movement.kind == "hold"
        assert t.movement.duration_s == 10.0
        assert t.pair == "hold@none"
    # the files are 10 s holds; one of them has a 1001st frame
    lengths = Counter(len(t.streams["biotac/F0"]) for t in trials)
    assert lengths == {1000: 59, 1001: 1}
    starts = [t.start_ns for t in trials]
    ends = [t.end_ns for t in trials]
    assert all(e < s for e, s in zip(ends, starts[1:], strict=False))  # no overlap in time
    assert phac_hold.summary.trials == 60 and phac_hold.summary.files_read == 60


def test_values_round_trip_bit_exactly(trials, mats, datasets):
    assert {t.trial_id for t in trials} == set(mats)
    for t in trials:
        m = mats[t.trial_id]
        for f in ("F0", "F1"):
            s = t.streams[f"biotac/{f}"]
            for ours, theirs in FIELDS.items():
                raw = m[f"{f}{theirs}"]
                assert raw.dtype == np.uint16 and s[ours].dtype == np.uint16
                assert np.array_equal(s[ours], raw.T if raw.shape[0] > 1 else raw[0])
        d = t.streams["robot/displacement"]
        assert d["disp_m"].tobytes() == np.ascontiguousarray(m["JPos"].T).tobytes()
        assert d["effort"].tobytes() == np.ascontiguousarray(m["JEff"].T).tobytes()
        f = datasets / "phac2-hold" / f"{t.trial_id}_HOLD.mat"
        assert t.source == f"{f.name}#sha256:{hashlib.sha256(f.read_bytes()).hexdigest()[:16]}"


def test_labels_and_compliance(trials):
    for t in trials:
        name, oid = t.object.rsplit("_", 1)
        assert t.labels["object"] == t.object
        assert t.labels["name"] == name and t.labels["object_id"] == oid
        assert t.labels["compliance"] == COMPLIANCE[name]
    rigid = {t.object for t in trials if t.labels["compliance"] == "rigid"}
    assert rigid == {"acrylic_211", "steel_vase_702"}
    assert parse_name("acrylic_07_HOLD.mat")["object"] == "acrylic"
    assert parse_name("black_foam_110_03_SQUEEZE.mat") == {
        "name": "black_foam",
        "object_id": "110",
        "object": "black_foam_110",
        "trial": "03",
        "procedure": "squeeze",
    }


def test_any_mcap_reader_decodes_every_field(phac_hold, trials, mats):
    # Every message of one trial per object, through the mcap library's own protobuf decoder
    # (all 180k messages take several seconds; the time window keeps this test fast).
    picked = {t.object: t for t in trials}.values()
    for t in picked:
        m = mats[t.trial_id]
        rows: dict[str, list] = {}
        with open(phac_hold.path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for schema, channel, msg, p in reader.iter_decoded_messages(
                topics=["/biotac/F0/frame", "/biotac/F1/frame", "/robot/displacement"],
                starting_at=t.start_ns,
                ending_at=t.end_ns,
            ):
                assert p.trial_id == t.trial_id
                assert schema.encoding == "protobuf"
                if schema.name == "tacticli.BioTacFrame":
                    assert channel.topic == f"/biotac/F{p.finger}/frame"
                    row = [*p.electrodes, p.pdc, p.tac, p.tdc, *p.pac]
                else:
                    assert schema.name == "tacticli.Displacement" and p.unit == "m"
                    row = [*p.values, *p.effort]
                rows.setdefault(channel.topic, []).append(row)
                assert p.device_time_us == msg.publish_time // 1000
        for finger in ("F0", "F1"):
            got = np.array(rows[f"/biotac/{finger}/frame"])
            parts = [m[f"{finger}{k}"] for k in ("Electrodes", "pdc", "tac", "tdc", "pac")]
            assert np.array_equal(got, np.concatenate(parts).T)
        got = np.array(rows["/robot/displacement"])
        assert got.tobytes() == np.concatenate([m["JPos"], m["JEff"]]).T.copy().tobytes()
    with open(phac_hold.path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
        f.seek(0)
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == 3 * 60_001 + 2 * 60  # frames plus trial start/end records
    session = meta["tacticli.session"]
    assert session["source_dataset"] == "phac2-hold"
    assert json.loads(session["file_count"]) == 60
    assert session["importer"] == "tacticli.importers.phac"


def _write_mat(path: Path, **overrides) -> None:
    rng = np.random.default_rng(0)
    n = 20
    d = {}
    for f in ("F0", "F1"):
        d[f"{f}Electrodes"] = rng.integers(0, 4096, (19, n)).astype(np.uint16)
        d[f"{f}pac"] = rng.integers(0, 4096, (22, n)).astype(np.uint16)
        for k in ("pdc", "tac", "tdc"):
            d[f"{f}{k}"] = rng.integers(0, 4096, (1, n)).astype(np.uint16)
    d["JEff"] = rng.normal(size=(1, n))
    d["JPos"] = rng.normal(size=(1, n))
    d["JVel"] = rng.normal(size=(1, n))
    d.update(overrides)
    d = {k: v for k, v in d.items() if v is not None}
    scipy.io.savemat(path, d)


def test_a_small_folder_imports_through_the_cli(tmp_path, run):
    src = tmp_path / "src"
    src.mkdir()
    _write_mat(src / "glass_bottle_301_01_HOLD.mat")
    _write_mat(src / "glass_bottle_301_02_HOLD.mat")
    r = run("import", "phac", src, "-o", tmp_path / "out.mcap", "--session", "day1")
    assert r.exit_code == 0, r.output
    ts = read_trials(tmp_path / "out.mcap")
    assert [t.trial_id for t in ts] == ["glass_bottle_301_01", "glass_bottle_301_02"]
    assert {t.session for t in ts} == {"day1"}
    assert "compliance" not in ts[0].labels  # not in our table
    assert list(read_phac(src, session="day1"))[1].trial_id == "glass_bottle_301_02"


@pytest.mark.parametrize(
    ("override", "field", "expected"),
    [
        ({"F1pac": None}, "F1pac", "missing variable"),
        ({"F0Electrodes": np.zeros((19, 20), np.float64)}, "F0Electrodes", "expected uint16"),
        ({"F0pdc": np.zeros((1, 7), np.uint16)}, "F0pdc", "expected 20 frames"),
        ({"JPos": np.zeros((3, 20))}, "JPos", "expected float64 (1, T)"),
    ],
)
def test_bad_files_name_file_and_field(tmp_path, run, override, field, expected):
    path = tmp_path / "acrylic_211_01_HOLD.mat"
    _write_mat(path, **override)
    r = run("import", "phac", path, "-o", tmp_path / "out.mcap")
    assert r.exit_code == 2
    line = r.output.strip().splitlines()[-1]
    assert path.name in line and f": {field}:" in line and expected in line
    assert "Traceback" not in r.output and not (tmp_path / "out.mcap").exists()


def test_missing_path_and_not_a_mat_file(tmp_path, run):
    r = run("import", "phac", tmp_path / "nothing", "-o", tmp_path / "out.mcap")
    assert r.exit_code == 2 and "no such file or folder" in r.output
    bogus = tmp_path / "acrylic_211_01_HOLD.mat"
    bogus.write_text("hello")
    r = run("import", "phac", bogus, "-o", tmp_path / "out.mcap")
    assert r.exit_code == 2 and bogus.name in r.output and "MAT" in r.output
    assert "Traceback" not in r.output
    odd = tmp_path / "folder"
    odd.mkdir()
    _write_mat(odd / "whatever.mat")
    r = run("import", "phac", odd, "-o", tmp_path / "out.mcap")
    assert r.exit_code == 2 and "whatever.mat" in r.output and "{object}_{id}" in r.output
