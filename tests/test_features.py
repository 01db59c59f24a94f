from __future__ import annotations

import csv
import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tacticli.errors import FormatError, InputError
from tacticli.features import ENCODER_KEY, FeatureTable, read_table, sidecar_path, write_table


def _table(encoder=None) -> FeatureTable:
    # two pairs with different dimensions: press (1-D) and slide (3-D)
    X = np.full((5, 3), np.nan)
    X[:2, 0] = [1.5, -2.25]
    X[2:, :] = np.arange(9, dtype=float).reshape(3, 3) / 7
    return FeatureTable(
        trial_id=["t0", "t1", "t2", "t3", "t4"],
        object=["foam", "steel", "foam", "steel", "cork"],
        movement=["press", "press", "slide", "slide", "slide"],
        morphology=["none"] * 5,
        X=X,
        labels={"compliance": ["soft", "rigid", "soft", "rigid", ""]},
        session=["d1", "d1", "d2", "d2", "d2"],
        duration_s=[4.0, 4.0, 2.0, 2.0, 2.0],
        feature_names={
            "press@none": ["compliance"],
            "slide@none": ["texture", "fineness", "roughness"],
        },
        encoder=encoder,
    )


@pytest.mark.parametrize("ext", ["parquet", "csv"])
def test_round_trip_keeps_values_labels_names_and_encoder(tmp_path, ext):
    enc = {"kind": "biotac", "params": {"features": None}, "pairs": {"press@none": ["compliance"]}}
    t = _table(enc)
    path = write_table(t, tmp_path / f"x.features.{ext}")
    back = read_table(path)
    np.testing.assert_array_equal(back.X, t.X)  # bit exact, NaN padding included
    assert back.trial_id.tolist() == t.trial_id.tolist()
    assert back.pairs == ["press@none", "slide@none"]
    assert back.tasks == ["compliance"]
    assert back.labels["compliance"].tolist() == ["soft", "rigid", "soft", "rigid", ""]
    assert back.session.tolist() == ["d1", "d1", "d2", "d2", "d2"]
    assert back.duration_s.tolist() == [4.0, 4.0, 2.0, 2.0, 2.0]
    assert back.encoder == enc
    assert back.names_for("slide@none") == ["texture", "fineness", "roughness"]
    assert back.X_for("press@none").shape == (2, 1)
    assert back.X_for("slide@none").shape == (3, 3)
    if ext == "csv":
        assert sidecar_path(path).name == "x.features.encoder.json"
        assert json.loads(sidecar_path(path).read_text())["encoder"] == enc
    else:
        assert json.loads(pq.read_schema(path).metadata[ENCODER_KEY.encode()]) == enc


def test_csv_without_encoder_replaces_a_stale_sidecar(tmp_path):
    path = tmp_path / "x.csv"
    write_table(_table({"kind": "pca", "pairs": {}}), path)
    assert json.loads(sidecar_path(path).read_text())["encoder"] == {"kind": "pca", "pairs": {}}
    t = _table()
    write_table(FeatureTable(**{**t.__dict__, "feature_names": {}}), path)
    # the sidecar now only pins the row count: no stale encoder is attached
    assert json.loads(sidecar_path(path).read_text())["encoder"] is None
    assert read_table(path).encoder is None


def test_a_cut_csv_is_refused(tmp_path):
    """A CSV cut short (a full disk, a killed copy) is an error, not a smaller table."""
    path = tmp_path / "x.csv"
    write_table(_table(), path)
    data = path.read_bytes()
    path.write_bytes(data[: data.rindex(b"\n", 0, len(data) - 1) + 1])  # one row fewer
    with pytest.raises(FormatError, match="rows, its sidecar"):
        read_table(path)
    path.write_bytes(data[:-3])  # the last value cut
    with pytest.raises(FormatError, match="cut short"):
        read_table(path)


def test_hand_written_minimal_csv(tmp_path):
    p = tmp_path / "hand.csv"
    p.write_text("object,pair,f0\nfoam,press,0.5\nsteel,press,2.0\n")
    t = read_table(p)
    assert t.pairs == ["press@none"]  # a pair without '@' has no morphology
    assert t.trial_id.tolist() == ["row0", "row1"]
    assert t.session.tolist() == ["0", "0"]
    assert np.isnan(t.duration_s).all()
    assert t.tasks == []
    np.testing.assert_array_equal(t.X_for("press@none"), [[0.5], [2.0]])


def test_hand_written_csv_with_movement_morphology_and_labels(tmp_path):
    p = tmp_path / "hand.csv"
    p.write_text(
        "movement,morphology,object,label:texture,stiffness,f0,f1\n"
        "a1,3mm,rrh,rough,hard,1,2\n"
        "a1,3mm,ssh,smooth,hard,3,4\n"
        "a2,,rrh,rough,hard,5,\n"
    )
    t = read_table(p)
    assert t.pairs == ["a1@3mm", "a2@none"]
    assert t.tasks == ["stiffness", "texture"]
    assert t.y_for("texture", "a1@3mm").tolist() == ["rough", "smooth"]
    assert t.X_for("a2@none").tolist() == [[5.0]]
    assert t.n_features("a1@3mm") == 2


@pytest.mark.parametrize(
    ("text", "field", "words"),
    [
        ("pair,f0\np,1\n", "object", "required"),
        ("object,f0\na,1\n", "pair", "movement"),
        ("object,pair,x\na,p,1\n", "f0", "f0"),
        ("object,pair,f0,f2\na,p,1,2\n", "f1", "gaps"),
        ("object,pair,f0\na,p,abc\n", "f0", "row 2"),
        ("object,pair,f0,f1\na,p,1,2\nb,p,1,\n", "f1", "row 3"),
        ("object,pair,movement,f0\na,x@none,y,1\n", "pair", "disagrees"),
        ("object,pair,f0\n,p,1\n", "object", "empty"),
        ("object,pair,f0\na,p,1,2\n", None, "cells"),
    ],
)
def test_bad_csv_names_file_and_column(tmp_path, text, field, words):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(FormatError) as err:
        read_table(p)
    msg = str(err.value)
    assert str(p) in msg and words in msg
    if field is not None:
        assert err.value.field == field


def test_unknown_extension_and_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"parquet or \.csv"):
        write_table(_table(), tmp_path / "x.txt")
    with pytest.raises(InputError, match="no such file"):
        read_table(tmp_path / "none.parquet")
    bad = tmp_path / "broken.parquet"
    bad.write_bytes(b"not parquet")
    with pytest.raises(FormatError, match="Parquet"):
        read_table(bad)


def test_subset_and_unknown_task_or_pair():
    t = _table()
    s = t.subset(t.object == "foam")
    assert s.trial_id.tolist() == ["t0", "t2"]
    assert s.labels["compliance"].tolist() == ["soft", "soft"]
    with pytest.raises(InputError, match="no task 'colour'"):
        t.y_for("colour")
    with pytest.raises(InputError, match="no trials of pair"):
        t.X_for("tap@none")


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["a0", "a1", "b", "a0@x"]),
            st.sampled_from(["none", "3mm", "0mm"]),
            st.sampled_from([1.0, 2.5, 4.0, np.nan, np.inf]),
        ),
        min_size=1,
        max_size=40,
    )
)
def test_pairs_groups_and_durations_match_a_row_by_row_loop(rows):
    mov, mor, dur = (list(c) for c in zip(*rows, strict=True))
    t = FeatureTable(
        trial_id=[f"t{i}" for i in range(len(rows))],
        object=["o"] * len(rows),
        movement=mov,
        morphology=mor,
        X=np.zeros((len(rows), 1)),
        duration_s=dur,
    )
    naive = [f"{m}@{h}" for m, h in zip(mov, mor, strict=True)]
    assert t.pair.tolist() == naive
    assert t.pairs == sorted(set(naive))
    durations = t.durations()
    for p in t.pairs:
        idx = [i for i, q in enumerate(naive) if q == p]
        assert t.indices(p).tolist() == idx
        d = np.array([dur[i] for i in idx])
        want = float(np.nanmedian(d)) if np.isfinite(d).any() else None
        assert t.duration_of(p) == want
        assert durations.get(p) == want
    assert t.durations(["nope", t.pairs[0]]).keys() <= {t.pairs[0]}


def test_parquet_pair_column_is_checked_against_movement(tmp_path):
    t = _table()
    path = write_table(t, tmp_path / "t.parquet")
    tbl = pq.read_table(path)
    pairs = tbl.column("pair").to_pylist()
    pairs[3] = "press@none"
    import pyarrow as pa

    tbl = tbl.set_column(tbl.column_names.index("pair"), "pair", pa.array(pairs))
    pq.write_table(tbl, path)
    with pytest.raises(FormatError, match="row 5: pair press@none disagrees"):
        read_table(path)


@pytest.mark.parametrize("ext", ["parquet", "csv"])
def test_a_table_read_table_would_refuse_is_not_written(tmp_path, ext):
    # a trial without a value where the other trials of its pair have one (slide's fineness of
    # t3), and a table without rows: read_table refuses both, so write_table says so first
    holed = _table()
    holed.X[3, 1] = np.nan
    empty = _table().subset(np.zeros(5, bool))
    for table, words, field in ((holed, "trial 't3' (pair slide@none)", "f1"),
                                (empty, "no rows", "trial_id")):  # fmt: skip
        out = tmp_path / f"t.features.{ext}"
        with pytest.raises(InputError) as exc:
            write_table(table, out)
        assert words in str(exc.value) and exc.value.field == field
        assert str(out) in str(exc.value) and not out.exists()
    # the reader's message for the same hole names the row of the file, as before
    good = write_table(_table(), tmp_path / "g.features.csv")
    rows = list(csv.DictReader(good.open(newline="")))
    rows[3]["slide@none:fineness"] = ""  # t3, the file's row 5
    with good.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with pytest.raises(FormatError, match=r"row 5 \(pair slide@none\) has no value"):
        read_table(good)
