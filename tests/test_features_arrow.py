"""Parquet tables are written and read without pandas, and are the files pa.array would make."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tacticli.features import FeatureTable, read_table, write_table


def _table(n: int = 12, pairs: int = 3) -> FeatureTable:
    rng = np.random.default_rng(3)
    pair = np.arange(n) % pairs
    X = rng.normal(size=(n, 2))
    X[pair == 0, 1] = np.nan  # pair 0 has one feature: its second column is padding
    dur = np.where(np.arange(n) % 4 == 0, np.nan, 1.5 + np.arange(n))
    return FeatureTable(
        trial_id=[f"t{i}" for i in range(n)],
        object=[["schwamm-ä", "steel", "Ω foam"][i % 3] for i in range(n)],
        movement=[f"a{p}" for p in pair],
        morphology=["3mm" if p else "none" for p in pair],
        X=X,
        labels={"texture": [["rough", "", "smooth"][i % 3] for i in range(n)]},
        session=["d1"] * n,
        duration_s=dur,
        sensor=["cyskin"] * n,
        feature_names={"a0@none": ("pc1",), "a1@3mm": ("pc1", "pc2"), "a2@3mm": ("x", "y")},
        encoder={"kind": "pca", "params": {"n_components": 2}},
    )


def _pa_array_columns(table: FeatureTable) -> dict[str, pa.Array]:
    """The columns as write_table built them with pa.array before: NaN -> null in feature
    columns (``from_pandas``), NaN kept elsewhere."""
    from tacticli.features import _columns

    out = {}
    for k, v in _columns(table).items():
        if ":" in k:
            out[k] = pa.array(v, type=pa.float64(), from_pandas=True)
        elif k == "duration_s" or k.startswith("f"):
            out[k] = pa.array(v, type=pa.float64())
        else:
            out[k] = pa.array(v, type=pa.string())
    return out


def _cells(col: pa.ChunkedArray) -> list[object]:
    return ["NaN" if isinstance(v, float) and math.isnan(v) else v for v in col.to_pylist()]


@pytest.mark.parametrize("wide", [True, False])
def test_parquet_round_trip_is_exact_and_the_file_is_what_pa_array_wrote(
    tmp_path: Path, wide: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    if not wide:  # the compact f0.. layout of tables too large to widen
        monkeypatch.setattr("tacticli.features.WIDE_MAX_CELLS", 0)
    table = _table()
    path = write_table(table, tmp_path / "t.parquet")
    back = read_table(path)
    assert back.X.tobytes() == table.X.tobytes()  # bit for bit, NaN padding included
    assert back.duration_s.tobytes() == table.duration_s.tobytes()
    for name in ("trial_id", "object", "movement", "morphology", "session", "sensor"):
        assert getattr(back, name).tolist() == getattr(table, name).tolist()
    assert back.labels["texture"].tolist() == table.labels["texture"].tolist()
    assert back.encoder == table.encoder and back.fingerprint == table.fingerprint
    assert {k: tuple(v) for k, v in back.feature_names.items()} == table.feature_names

    ours = pq.read_table(path)
    ref = _pa_array_columns(table)
    assert ours.column_names == list(ref)
    for name, col in ref.items():
        assert ours.schema.field(name).type == col.type
        assert ours.column(name).null_count == col.null_count
        assert _cells(ours.column(name)) == _cells(pa.chunked_array([col]))
    # empty cells are nulls in the wide layout (as from_pandas made them), NaN in f0..
    col = "a0@none:pc1" if wide else "f1"
    assert ours.column(col).null_count == (8 if wide else 0)
    assert math.isnan(ours.column("duration_s")[0].as_py())
    assert ours.schema.field("object").type == pa.string()
    if wide:
        assert ours.schema.field("a2@3mm:y").metadata[b"feature"] == b"y"

    import pandas as pd

    df = pd.read_parquet(path)
    assert df["object"].tolist() == table.object.tolist()
    np.testing.assert_array_equal(df["duration_s"].to_numpy(), table.duration_s)


def test_parquet_read_of_row_groups_offsets_float32_and_nulls(tmp_path: Path) -> None:
    """A hand-made table: several row groups, float32 features with nulls, a sliced column."""
    n = 10
    feat = pa.array([None if i % 2 else float(i) + 0.25 for i in range(n)], pa.float32())
    other = pa.array([float(i) if i % 2 else None for i in range(n)], pa.float32())
    t = pa.table(
        {
            "object": pa.array([f"o{i % 2}" for i in range(n)]),
            "pair": pa.array(["a@x" if i % 2 == 0 else "b@x" for i in range(n)]),
            "a@x:f": feat,
            "b@x:f": other,
            "kind": pa.array(["k", None] * 5),
        }
    )
    pq.write_table(t.slice(0), tmp_path / "h.parquet", row_group_size=3)
    back = read_table(tmp_path / "h.parquet")
    want = np.array([float(i) + 0.25 if i % 2 == 0 else float(i) for i in range(n)])
    np.testing.assert_array_equal(back.X[:, 0], want.astype(np.float32).astype(float))
    assert back.labels["kind"].tolist() == ["k", ""] * 5


def test_parquet_read_of_dictionary_columns_with_unsigned_codes(tmp_path: Path) -> None:
    """Another tool's categorical labels with uint8 codes past 127 (and uint16) read as the
    labels they are, in every row group and slice (a signed view made code 128 into -128)."""
    n = 300
    names = pa.array([f"o{i}" for i in range(200)])
    for codes in (pa.uint8(), pa.uint16()):
        obj = pa.DictionaryArray.from_arrays(pa.array(np.arange(n) % 200, codes), names)
        t = pa.table(
            {
                "object": obj,
                "pair": pa.array(["a@x"] * n),
                "a@x:f": pa.array(np.arange(n, dtype=np.float64)),
            }
        )
        assert t.schema.field("object").type.index_type == codes
        cut = pa.concat_tables([t.slice(3, 200), t.slice(250)])
        pq.write_table(cut, tmp_path / "d.parquet", row_group_size=33)
        back = read_table(tmp_path / "d.parquet")
        rows = [*range(3, 203), *range(250, n)]
        assert list(back.object) == [f"o{i % 200}" for i in rows]
        np.testing.assert_array_equal(back.X[:, 0], rows)


CODE = """
import sys
from tacticli.cli.main import cli
for args in (["encode", "pca", sys.argv[1], "-o", sys.argv[2]],
             ["fit", sys.argv[2], "--task", "texture", "-o", sys.argv[3]]):
    try:
        cli.main(args, standalone_mode=False)
    except SystemExit:
        pass
    print(args[0], sorted(m for m in ("pandas", "sklearn", "scipy") if m in sys.modules))
"""


def test_encode_pca_and_fit_on_a_table_import_no_pandas(tmp_path: Path) -> None:
    from tacticli.store import write_session
    from tests.viz.conftest import cyskin_trials

    cyskin_file = tmp_path / "c.mcap"
    write_session(cyskin_file, cyskin_trials())
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            CODE,
            str(cyskin_file),
            str(tmp_path / "f.parquet"),
            str(tmp_path / "b.json"),
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    lines = [ln for ln in out.splitlines() if ln.startswith(("encode [", "fit ["))]
    # encode pca writes the table, fit reads it (fit's beliefs use scipy, not pandas)
    assert lines == ["encode []", "fit ['scipy']"]
    table = read_table(tmp_path / "f.parquet")
    assert len(table) == 12 and table.pairs == ["a0@0mm", "a1@3mm"]
    assert (tmp_path / "b.json").stat().st_size > 0
