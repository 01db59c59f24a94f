from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path

import h5py
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from tacticli.errors import FormatError
from tacticli.importers.scimeca import (
    FRAME_PERIOD_NS,
    import_scimeca,
    read_scimeca,
    recording_index,
)
from tacticli.store import read_trials
from tests.importers.conftest import tiny_scimeca

LETTERS = {
    0: {"r": "round", "s": "edged"},
    1: {"r": "rough", "s": "smooth"},
    2: {"h": "hard", "s": "soft"},
}


def _h5(path: Path) -> np.ndarray:
    with h5py.File(path, "r") as f:
        return f["data"][()]


def _info(datasets: Path, exp: str) -> dict:
    return json.loads((datasets / "scimeca2020" / exp / "experiment_info.json").read_text())


@pytest.fixture(scope="module")
def exp1_trials(scimeca_exp1):
    return read_trials(scimeca_exp1.path)


@pytest.fixture(scope="module")
def exp1_raw(datasets) -> dict[str, np.ndarray]:
    """Every experiment_1 touch read independently with h5py, by trial id."""
    folder = datasets / "scimeca2020" / "experiment_1"
    return {f"experiment_1/{p.stem}": _h5(p) for p in folder.glob("*.h5")}


def test_experiment_1_counts(scimeca_exp1, exp1_trials):
    trials = exp1_trials
    assert len(trials) == 2160
    assert all(t.complete for t in trials)
    assert {t.session for t in trials} == {"experiment_1"}
    assert len({t.object for t in trials}) == 8
    assert len({t.pair for t in trials}) == 27
    assert {t.morphology.id for t in trials} == {"0mm", "3mm", "5mm"}
    assert len({t.movement.id for t in trials}) == 9
    # every (object, pair) was touched samples_per_pdf = 10 times
    assert set(Counter((t.object, t.pair) for t in trials).values()) == {10}
    (s,) = scimeca_exp1.summary.sessions
    assert (s.trials, len(s.objects), len(s.pairs), len(s.morphologies)) == (2160, 8, 27, 3)


def test_every_taxel_round_trips_bit_exactly(datasets, exp1_trials, exp1_raw):
    folder = datasets / "scimeca2020" / "experiment_1"
    for t in exp1_trials:
        raw = exp1_raw[t.trial_id]
        taxels = t.streams["cyskin/0"]["taxels"]
        assert taxels.dtype == np.int32 and raw.dtype == np.int32
        assert np.array_equal(taxels, raw.reshape(4, 7))
        f = folder / (t.trial_id.split("/", 1)[1] + ".h5")
        name, digest = t.source.split("#sha256:")
        assert Path(name).name == f.name and not Path(name).is_absolute()
        assert digest == hashlib.sha256(f.read_bytes()).hexdigest()[:16]
    assert len(exp1_raw) == len(exp1_trials)


def test_labels_decode_the_object_name(exp1_trials):
    for t in exp1_trials:
        assert t.labels == {
            "object": t.object,
            "geometry": LETTERS[0][t.object[0]],
            "texture": LETTERS[1][t.object[1]],
            "stiffness": LETTERS[2][t.object[2]],
        }
    assert {t.labels["geometry"] for t in exp1_trials} == {"round", "edged"}


def test_movements_and_morphologies_follow_the_actions(datasets, exp1_trials):
    actions = {a[0]: a for a in _info(datasets, "experiment_1")["actions"]}
    for t in exp1_trials:
        aid = int(t.trial_id.split("/", 1)[1].split("_")[1])
        _, etas, alphas, morph = actions[aid]
        assert t.morphology.id == morph
        assert t.movement.id == f"a{aid % 9}"
        assert t.movement.kind == "sinusoid" and t.movement.duration_s == 2.0
        p = t.movement.params
        for i, ax in enumerate("xyz"):
            assert p[f"A{ax}"] == pytest.approx(alphas[i] * 1000, abs=1e-9)
            assert p[f"w{ax}"] == etas[i]
    centre = next(t for t in exp1_trials if t.movement.id == "a4")
    assert dict(centre.movement.params) == {
        "Ax": 0.0,
        "Ay": 0.0,
        "Az": 1.0,
        "wx": 3.0,
        "wy": 3.0,
        "wz": 1.0,
    }


def test_trials_come_in_recording_order(datasets, exp1_trials):
    stack = _info(datasets, "experiment_1")["motion_stack"]
    recorded = [f"experiment_1/{o}_{a[0]}_{s}" for o, _p, a, s in reversed(stack)]
    assert [t.trial_id for t in exp1_trials] == recorded
    starts = np.array([t.start_ns for t in exp1_trials])
    assert np.all(np.diff(starts) > 0)
    assert [recording_index(t) for t in exp1_trials] == list(range(2160))
    # the filter was swapped twice: 0 mm first, then 3 mm, then 5 mm
    morphs = [t.morphology.id for t in exp1_trials]
    assert morphs == ["0mm"] * 720 + ["3mm"] * 720 + ["5mm"] * 720
    for t in exp1_trials[:50]:
        s = t.streams["cyskin/0"]
        assert np.array_equal(s.t_ns - t.start_ns, np.arange(4) * FRAME_PERIOD_NS)
        assert FRAME_PERIOD_NS == 500_000_000


def test_any_mcap_reader_decodes_every_field(scimeca_exp1, exp1_raw):
    frames: dict[str, list[list[int]]] = {}
    events = Counter()
    with open(scimeca_exp1.path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, _channel, _msg, proto in reader.iter_decoded_messages(
            topics=["/cyskin/0/taxels"]
        ):
            assert schema.name == "tacticli.CySkinFrame" and schema.encoding == "protobuf"
            frames.setdefault(proto.trial_id, []).append(list(proto.taxels))
            assert proto.module == 0
        f.seek(0)
        for _s, _c, msg in make_reader(f).iter_messages(topics=["/tacticli/trial"]):
            events[json.loads(msg.data)["event"]] += 1
        f.seek(0)
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert events == {"start": 2160, "end": 2160}
    assert len(frames) == 2160
    for tid, rows in frames.items():
        assert np.array_equal(np.array(rows), exp1_raw[tid].reshape(4, 7))
    session = meta["tacticli.session"]
    assert session["source_dataset"] == "scimeca2020"
    assert session["importer"] == "tacticli.importers.scimeca"
    assert json.loads(session["file_count"]) == 2160
    assert session["sensor"] == "cyskin"


def test_experiment_0_is_a_session_of_1080(datasets, tmp_path):
    summary = import_scimeca(datasets / "scimeca2020" / "experiment_0", tmp_path)
    (out,) = summary.outputs
    assert Path(out) == tmp_path / "experiment_0.mcap"
    trials = read_trials(out)
    assert len(trials) == 1080
    assert len({t.pair for t in trials}) == 27
    assert len({t.object for t in trials}) == 8
    assert len({t.morphology.id for t in trials}) == 3
    folder = datasets / "scimeca2020" / "experiment_0"
    sums = {t.trial_id: int(t.streams["cyskin/0"]["taxels"].astype(np.int64).sum()) for t in trials}
    for p in folder.glob("*.h5"):
        assert sums[f"experiment_0/{p.stem}"] == int(_h5(p).astype(np.int64).sum())
    # the two sessions' a0 movements differ: movement ids are per session
    a0 = next(t.movement for t in trials if t.movement.id == "a0")
    assert a0.params["Ax"] == pytest.approx(-2.75) and a0.params["Ay"] == pytest.approx(2.75)


def test_parent_folder_gives_one_file_per_session_or_one_file(datasets, tmp_path):
    parent = tiny_scimeca(datasets, tmp_path / "src", n=6)
    folder_out = import_scimeca(parent, tmp_path / "out")
    assert folder_out.outputs == [
        str(tmp_path / "out" / "experiment_0.mcap"),
        str(tmp_path / "out" / "experiment_1.mcap"),
    ]
    for out in folder_out.outputs:
        ts = read_trials(out)
        assert len(ts) == 6 and len({t.session for t in ts}) == 1
    one = import_scimeca(parent, tmp_path / "all.mcap")
    ts = read_trials(tmp_path / "all.mcap")
    assert [t.session for t in ts] == ["experiment_0"] * 6 + ["experiment_1"] * 6
    assert one.trials == 12 and len(one.sessions) == 2
    # the lazy reader yields the same trials
    lazy = list(read_scimeca(parent))
    for a, b in zip(lazy, ts, strict=True):
        assert a.trial_id == b.trial_id
        assert np.array_equal(a.streams["cyskin/0"]["taxels"], b.streams["cyskin/0"]["taxels"])


def test_cli_imports_and_reports(datasets, tmp_path, run):
    parent = tiny_scimeca(datasets, tmp_path / "src", n=4)
    r = run("import", "scimeca", parent / "experiment_1", "-o", tmp_path / "e1.mcap", "--json")
    assert r.exit_code == 0, r.output
    payload = json.loads(r.output[r.output.index("{") :])
    assert payload["trials"] == 4 and payload["files_read"] == 4
    r = run("import", "scimeca", parent, "-o", tmp_path / "both")
    assert r.exit_code == 0, r.output
    assert "experiment_0" in r.output and "experiment_1" in r.output


def test_missing_folder_is_a_one_line_error(tmp_path, run):
    r = run("import", "scimeca", tmp_path / "nowhere", "-o", tmp_path / "x.mcap")
    assert r.exit_code == 2
    assert "nowhere" in r.output and "no such folder" in r.output
    assert "Traceback" not in r.output
    assert not (tmp_path / "x.mcap").exists()


def test_folder_without_experiment_info(tmp_path, run):
    (tmp_path / "empty").mkdir()
    r = run("import", "scimeca", tmp_path / "empty", "-o", tmp_path / "x.mcap")
    assert r.exit_code == 2
    assert "experiment_info.json" in r.output and "Traceback" not in r.output


def test_wrong_shape_names_file_and_field(datasets, tmp_path, run):
    parent = tiny_scimeca(datasets, tmp_path / "src", n=3)
    exp = parent / "experiment_1"
    victim = sorted(exp.glob("*.h5"))[1]
    victim.unlink()
    with h5py.File(victim, "w") as f:
        f["data"] = np.zeros((4, 7), np.int32)
    r = run("import", "scimeca", exp, "-o", tmp_path / "x.mcap")
    assert r.exit_code == 2
    line = r.output.strip().splitlines()[-1]
    assert victim.name in line and ": data:" in line and "(4, 1, 1, 7)" in line
    assert "(4, 7)" in line and "Traceback" not in r.output
    assert not (tmp_path / "x.mcap").exists()
    assert not list(tmp_path.glob("*.partial"))


def test_not_hdf5_and_missing_touch(datasets, tmp_path, run):
    parent = tiny_scimeca(datasets, tmp_path / "src", n=3)
    exp = parent / "experiment_1"
    files = sorted(exp.glob("*.h5"))
    files[0].write_bytes(b"not hdf5 at all")
    r = run("import", "scimeca", exp, "-o", tmp_path / "x.mcap")
    assert r.exit_code == 2 and files[0].name in r.output and "HDF5" in r.output
    files[0].unlink()
    r = run("import", "scimeca", exp, "-o", tmp_path / "x.mcap")
    assert r.exit_code == 2 and files[0].name in r.output and "missing" in r.output


def test_touch_files_missing_from_the_stack_are_kept_after_it(datasets, tmp_path):
    parent = tiny_scimeca(datasets, tmp_path / "src", n=3)
    exp = parent / "experiment_1"
    extra = datasets / "scimeca2020" / "experiment_1" / "sss_26_9.h5"  # recorded last
    (exp / extra.name).write_bytes(extra.read_bytes())
    ts = list(read_scimeca(exp))
    assert len(ts) == 4 and ts[-1].trial_id == "experiment_1/sss_26_9"
    assert ts[-1].morphology.id == "5mm" and ts[-1].movement.id == "a8"
    assert np.array_equal(ts[-1].streams["cyskin/0"]["taxels"], _h5(extra).reshape(4, 7))
    (exp / "notes.h5").write_bytes(b"")
    with pytest.raises(FormatError, match=r"notes\.h5: expected a name"):
        list(read_scimeca(exp))
