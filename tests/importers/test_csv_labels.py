"""Label patterns that real file names need: typed fields, a regex, a mapping file."""

from __future__ import annotations

import numpy as np
import pytest

from tacticli.errors import FormatError, InputError
from tacticli.importers.csv import label_regex, path_labels, read_csv_trials
from tests.importers.test_csv import biotac_columns, write_csv


def _files(tmp_path, names):
    rng = np.random.default_rng(0)
    for n in names:
        write_csv(tmp_path / n, biotac_columns(rng, 5))


@pytest.mark.parametrize(
    ("pattern", "path", "expected"),
    [
        ("{object}{trial:d}.csv", "sp/slide/mug12.csv", {"object": "mug", "trial": "12"}),
        (
            "{movement}/{object}{trial:d}.csv",
            "slide/cup3.csv",
            {"movement": "slide", "object": "cup", "trial": "3"},
        ),
        (
            "{object:a}{trial:d}_{x}.csv",
            "ab12_z_q.csv",
            {"object": "ab", "trial": "12", "x": "z_q"},
        ),
        (
            "{object}_{trial}_bio.csv",
            "foam_block_3_bio.csv",
            {"object": "foam_block", "trial": "3"},
        ),
    ],
)
def test_typed_fields(pattern, path, expected):
    assert path_labels(path, label_regex(pattern), pattern) == expected


def test_typed_field_must_match(tmp_path):
    with pytest.raises(FormatError, match="does not match the labels pattern"):
        path_labels("mug.csv", label_regex("{object}{trial:d}.csv"), "{object}{trial:d}.csv")
    with pytest.raises(InputError, match="bad field in the labels pattern"):
        label_regex("{object:x}.csv")


def test_biotac_sp_style_names_with_pattern_regex_and_mapping(tmp_path):
    _files(tmp_path, ["slide/mug12.csv", "slide/cup3.csv", "press/mug4.csv"])
    glob = str(tmp_path / "*" / "*.csv")
    by_pattern = list(
        read_csv_trials(glob, sensor="biotac", labels="{movement}/{object}{trial:d}.csv")
    )
    by_regex = list(
        read_csv_trials(
            glob,
            sensor="biotac",
            labels_regex=r"(?P<movement>[a-z]+)/(?P<object>[a-z]+)(?P<trial>[0-9]+)\.csv$",
        )
    )
    mapping = tmp_path / "labels.csv"
    mapping.write_text(
        "\ufefffile,object,movement,texture\n"
        "slide/mug12.csv,mug,slide,smooth\nslide/cup3.csv,cup,slide,rough\n"
        "mug4.csv,mug,press,smooth\n"
    )
    by_csv = list(read_csv_trials(glob, sensor="biotac", labels_csv=mapping))
    for trials in (by_pattern, by_regex, by_csv):
        got = sorted((t.object, t.movement.id) for t in trials)
        assert got == [("cup", "slide"), ("mug", "press"), ("mug", "slide")]
    assert sorted(t.labels["texture"] for t in by_csv) == ["rough", "smooth", "smooth"]


def test_mapping_file_errors(tmp_path):
    _files(tmp_path, ["a/x1.csv", "a/y2.csv"])
    glob = str(tmp_path / "a" / "*.csv")
    m = tmp_path / "m.csv"
    m.write_text("file,object\nx1.csv,cube\n")
    with pytest.raises(FormatError, match=r"y2.csv is not listed in the labels file"):
        list(read_csv_trials(glob, sensor="biotac", labels_csv=m))
    m.write_text("name,object\nx1.csv,cube\n")
    with pytest.raises(FormatError, match="expected a 'file' column"):
        list(read_csv_trials(glob, sensor="biotac", labels_csv=m))
    with pytest.raises(InputError, match="give one of --labels"):
        list(
            read_csv_trials(
                glob, sensor="biotac", labels="{object}.csv", labels_regex="(?P<object>.)"
            )
        )
    with pytest.raises(InputError, match="names no group"):
        list(read_csv_trials(glob, sensor="biotac", labels_regex="x[0-9]"))


def test_cli_labels_regex(tmp_path, run):
    _files(tmp_path, ["d/mug12.csv", "d/cup3.csv"])
    out = tmp_path / "o.mcap"
    r = run(
        "import", "csv", str(tmp_path / "d" / "*.csv"), "--sensor", "biotac",
        "--labels-regex", r"(?P<object>[a-z]+)(?P<trial>\d+)\.csv$", "-o", out,
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    from tacticli.store import read_trials

    assert sorted(t.object for t in read_trials(out)) == ["cup", "mug"]
