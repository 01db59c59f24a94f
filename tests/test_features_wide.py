"""Self-describing tables: one column per (pair, feature), named, with field metadata."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from tacticli.errors import FormatError
from tacticli.features import FeatureTable, read_table, write_table


def _table() -> FeatureTable:
    rng = np.random.default_rng(0)
    n = 12
    movement = np.array(["press", "slide", "static"] * 4, dtype=object)
    X = np.full((n, 3), np.nan)
    X[movement == "press", :1] = rng.normal(size=(4, 1))
    X[movement == "slide", :3] = rng.normal(size=(4, 3))
    X[movement == "static", :2] = rng.normal(size=(4, 2))
    return FeatureTable(
        trial_id=[f"t{i}" for i in range(n)],
        object=np.repeat(["foam", "steel", "cork", "wood"], 3),
        movement=movement,
        morphology=["none"] * n,
        X=X,
        labels={"texture": np.repeat(["soft", "hard", "soft", "hard"], 3)},
        feature_names={
            "press@none": ("compliance",),
            "slide@none": ("texture", "roughness", "fineness"),
            "static@none": ("thermal", "tdc_delta"),
        },
        encoder={"kind": "biotac", "params": {}, "pairs": {}},
    )


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_round_trip_and_one_column_means_one_thing(tmp_path, suffix):
    t = _table()
    path = write_table(t, tmp_path / f"x.features{suffix}")
    df = pd.read_parquet(path) if suffix == ".parquet" else pd.read_csv(path)
    # the label `texture` and the slide's texture feature are different columns
    assert "texture" in df.columns and "slide@none:texture" in df.columns
    assert not any(c.startswith("f") and c[1:].isdigit() for c in df.columns)
    slide = (df["pair"] == "slide@none").to_numpy()
    np.testing.assert_allclose(df.loc[slide, "slide@none:fineness"], t.X_for("slide@none")[:, 2])
    assert df.loc[~slide, "slide@none:fineness"].isna().all()
    back = read_table(path)
    np.testing.assert_array_equal(back.X, t.X)
    assert back.names_for("slide@none") == ["texture", "roughness", "fineness"]
    assert back.tasks == ["texture"]


def test_parquet_fields_carry_their_meaning(tmp_path):
    path = write_table(_table(), tmp_path / "x.parquet")
    field = pq.read_schema(path).field("static@none:thermal")
    meta = {k.decode(): v.decode() for k, v in field.metadata.items()}
    assert meta["pair"] == "static@none" and meta["feature"] == "thermal"
    assert "TAC" in meta["description"] and meta["encoder"] == "biotac"


def test_a_value_on_another_pairs_row_is_refused(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("object,pair,a@none:x,b@none:y\nfoam,a@none,1,\nsteel,b@none,2,3\n")
    with pytest.raises(FormatError, match=r"a@none:x.*row 3 holds a value, but its pair is b@none"):
        read_table(p)


def test_hand_written_f_columns_still_read(tmp_path):
    p = tmp_path / "old.csv"
    p.write_text("object,pair,f0,f1\nfoam,press,0.5,1\nsteel,press,2.0,3\n")
    t = read_table(p)
    np.testing.assert_array_equal(t.X_for("press@none"), [[0.5, 1], [2.0, 3]])
    again = read_table(write_table(t, tmp_path / "new.csv"))  # rewritten self-describing
    assert again.names_for("press@none") == ["f0", "f1"]
    np.testing.assert_array_equal(again.X, t.X)
