"""Issue 17 part 1: a features table carries its encoding's fingerprint; ``classify`` refuses a
table encoded otherwise than the beliefs' training table (CliRunner, small in-memory tables)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from tacticli.beliefs import read_beliefs, write_beliefs
from tacticli.cli.main import cli
from tacticli.features import (
    FINGERPRINT_KEY,
    FeatureTable,
    encoding_fingerprint,
    read_table,
    sidecar_path,
    write_table,
)


def _raw(seed: int, shift: float = 0.0) -> FeatureTable:
    rng = np.random.default_rng(seed)
    rows = []
    for obj, cls in (("foam", "soft"), ("sponge", "soft"), ("steel", "hard"), ("wood", "hard")):
        for t in range(6):
            x = rng.normal(size=4) + (3.0 if cls == "hard" else 0.0) + shift
            rows.append((f"{obj}-{t}-{seed}", obj, cls, x))
    return FeatureTable(
        trial_id=[r[0] for r in rows],
        object=[r[1] for r in rows],
        movement=["press"] * len(rows),
        morphology=["none"] * len(rows),
        X=np.stack([r[3] for r in rows]),
        labels={"stiffness": [r[2] for r in rows]},
    )


def _run(*args, ok: bool = True):
    res = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
    if ok:
        assert res.exit_code == 0, res.output
    return res


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("fp")
    write_table(_raw(0), d / "train.csv")  # hand-written: no encoder
    write_table(_raw(1, shift=5.0), d / "new.csv")
    _run("encode", "pca", d / "train.csv", "-o", d / "train.features.parquet", "--components", 2)
    _run("encode", "pca", d / "new.csv", "-o", d / "alone.features.parquet", "--components", 2)
    _run(
        "encode", "pca", d / "new.csv", "--using", d / "train.features.parquet",
        "-o", d / "using.features.parquet",
    )  # fmt: skip
    _run("fit", d / "train.features.parquet", "--task", "stiffness", "-o", d / "b.json")
    return d


def test_table_carries_its_fingerprint(files):
    train = read_table(files / "train.features.parquet")
    assert len(train.fingerprint) == 16 and train.fingerprint == encoding_fingerprint(train.encoder)
    stored = pq.read_schema(files / "train.features.parquet").metadata[FINGERPRINT_KEY.encode()]
    assert stored.decode() == train.fingerprint
    assert read_table(files / "using.features.parquet").fingerprint == train.fingerprint
    assert read_table(files / "alone.features.parquet").fingerprint != train.fingerprint
    assert read_table(files / "train.csv").fingerprint is None
    # CSV: in the sidecar, and the same after a round trip
    write_table(train, files / "train.features.csv")
    side = json.loads(sidecar_path(files / "train.features.csv").read_text())
    assert side["fingerprint"] == train.fingerprint
    assert read_table(files / "train.features.csv").fingerprint == train.fingerprint
    _, meta = read_beliefs(files / "b.json")
    assert meta["fingerprint"] == train.fingerprint


def test_classify_refuses_a_table_encoded_on_its_own(files):
    res = _run("classify", files / "b.json", files / "alone.features.parquet", ok=False)
    assert res.exit_code != 0
    msg = res.output.strip()
    assert len(msg.splitlines()) == 1, msg
    assert msg.count("pca(") == 2 and "n_components=2" in msg
    assert "tacticli encode pca NEW.mcap --using" in msg and "train.features.parquet" in msg


def test_classify_accepts_encode_using(files):
    res = _run("classify", files / "b.json", files / "using.features.parquet", "--json")
    assert "warning" not in res.stderr
    assert json.loads(res.stdout)["accuracy"] is not None
    # re-encoding the training trials with --using gives the training table's rows exactly
    _run(
        "encode", "pca", files / "train.csv", "--using", files / "train.features.parquet",
        "-o", files / "again.features.parquet",
    )  # fmt: skip
    a, b = (
        read_table(files / "again.features.parquet"),
        read_table(files / "train.features.parquet"),
    )
    np.testing.assert_array_equal(a.X, b.X)
    assert a.fingerprint == b.fingerprint


def test_hand_written_table_warns_and_works(files, tmp_path):
    _run("fit", files / "train.csv", "--task", "stiffness", "-o", tmp_path / "raw.json")
    res = _run("classify", files / "b.json", files / "train.csv")
    assert res.stderr.count("\n") == 1 and "no encoding fingerprint" in res.stderr
    # beliefs fit on a hand-written table carry none: nothing to check, no warning
    res = _run("classify", tmp_path / "raw.json", files / "new.csv")
    assert "warning" not in res.stderr


def test_old_beliefs_skip_the_check(files, tmp_path):
    beliefs, meta = read_beliefs(files / "b.json")
    meta.pop("fingerprint")
    write_beliefs(tmp_path / "old.json", beliefs, **meta)
    res = _run("classify", tmp_path / "old.json", files / "alone.features.parquet")
    assert "warning" not in res.stderr
