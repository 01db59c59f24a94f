"""CSV as labs write it (issue 12 part 6): every dialect of the corpus imports bit for bit, and
bad values get one-line errors naming the file, the line and the column."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tacticli.errors import FormatError
from tacticli.importers.csv import read_csv_trials
from tacticli.store import read_trials

from .csv_corpus import CANON, CORPUS, device_ns, dialects, write

DIALECTS = sorted(dialects())


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The corpus as the tests write it (one file per dialect)."""
    return write(tmp_path_factory.mktemp("csv") / "logs" / "cube").pop().parent


def test_the_committed_corpus_is_what_the_tests_write(corpus):
    assert sorted(p.name for p in CORPUS.glob("*.csv")) == DIALECTS
    for name in DIALECTS:
        assert (CORPUS / name).read_bytes() == (corpus / name).read_bytes(), name


@pytest.mark.parametrize("name", DIALECTS)
def test_each_dialect_imports_bit_exactly(corpus, name):
    (trial,) = read_csv_trials(str(corpus / name), sensor="biotac", object="cube")
    s = trial.streams["biotac/F0"]
    for field in ("electrodes", "pdc", "tac", "tdc", "pac"):
        assert s[field].dtype == np.uint16 and np.array_equal(s[field], CANON[field]), field
    assert np.array_equal(s.device_t_ns, device_ns(name))
    assert np.array_equal(s.t_ns - s.t_ns[0], device_ns(name) - device_ns(name)[0])


def test_the_whole_corpus_through_the_cli_round_trips(corpus, run, tmp_path):
    out = tmp_path / "all.mcap"
    r = run("import", "csv", str(corpus / "*.csv"), "--sensor", "biotac",
            "--labels", "cube/{trial}.csv", "--object", "cube", "-o", out)  # fmt: skip
    assert r.exit_code == 0, r.output
    trials = read_trials(out)
    assert sorted(t.trial_id for t in trials) == sorted(n[:-4] for n in DIALECTS)
    for t in trials:
        s = t.streams["biotac/F0"]
        assert np.array_equal(s["electrodes"], CANON["electrodes"])
        assert np.array_equal(s["pac"], CANON["pac"])


def _published(tmp_path: Path, edit) -> Path:
    """The published-layout file with line ``edit[0]`` (1-based) cell ``edit[1]`` replaced."""
    text = dialects()["published_biotac_trailing_comma.csv"].decode().splitlines()
    line, col, value = edit
    cells = text[line - 1].split(",")
    cells[col] = value
    text[line - 1] = ",".join(cells)
    p = tmp_path / "cube_01.csv"
    p.write_text("\n".join(text) + "\n")
    return p


@pytest.mark.parametrize(
    ("edit", "field", "message"),
    [
        ((5, 3, "1e30"), "pdc", "value 1e+30 on line 5 does not fit uint16"),
        ((4, 30, "nan"), "ele5", "expected integer ADC counts, got nan on line 4"),
        ((7, 2, "inf"), "tac", "expected integer ADC counts, got inf on line 7"),
        ((6, 0, "nan"), "timestamp", "expected a time on line 6, got 'nan'"),
        ((3, 0, "inf"), "timestamp", "expected a time on line 3, got 'inf'"),
        ((9, 0, "1e30"), "timestamp", "time 1e30 on line 9 is out of range"),
        ((8, 5, "12x"), "pac2", "expected a number on line 8, got '12x'"),
        ((11, 7, ""), "pac4", "empty value on line 11"),
        ((4, 0, "1000"), "timestamp", "time goes backwards on line 4"),
        ((10, 45, "7"), "line 10", "line 10 has 46 values, the header has 45"),
    ],
)
def test_bad_values_name_file_line_and_column(tmp_path, edit, field, message):
    p = _published(tmp_path, edit)
    with pytest.raises(FormatError) as exc:
        list(read_csv_trials(str(p), sensor="biotac", object="cube"))
    assert exc.value.path.endswith("cube_01.csv") and exc.value.field == field, str(exc.value)
    assert message in str(exc.value)


def test_a_ragged_row_through_the_cli_is_one_line(tmp_path, run):
    text = dialects()["bom_crlf.csv"].decode("utf-8-sig").split("\r\n")
    text[6] = text[6] + ",1,2"
    (tmp_path / "cube_01.csv").write_text("\r\n".join(text))
    r = run("import", "csv", str(tmp_path / "*.csv"), "--sensor", "biotac", "--object", "cube",
            "-o", tmp_path / "o.mcap")  # fmt: skip
    assert r.exit_code == 2, r.output
    err = [ln for ln in r.output.splitlines() if ln.startswith("error:")]
    assert len(err) == 1
    assert "cube_01.csv: line 7: line 7 has 47 values, the header has 45" in err[0]
    assert "Traceback" not in r.output and not (tmp_path / "o.mcap").exists()


def test_simulated_logs_in_the_published_layout_import_exactly(tmp_path, run, monkeypatch):
    """``acquire sim biotac --format csv`` writes what the README's ``import csv`` reads back."""
    from tacticli.sim import XU2013_OBJECTS, simulate_biotac, xu_movements

    monkeypatch.chdir(tmp_path)
    r = run("acquire", "sim", "biotac", "-o", "logs", "--movements", "slide", "--format", "csv",
            "--trials", "2", "--sessions", "1", "--objects", "xu2013")  # fmt: skip
    assert r.exit_code == 0, r.output
    first = sorted(Path("logs").glob("*/*_bio.csv"))[0].read_text().splitlines()
    assert first[0].split(",")[:5] == ["timestamp", "tdc", "tac", "pdc", "pac1"]
    assert all(line.endswith(",") for line in first[1:])  # a trailing comma on every row
    labels = "{object}/{object}_{session}-{movement}-{trial}_bio.csv"
    r = run("import", "csv", "logs/*/*_bio.csv", "--sensor", "biotac", "--labels", labels,
            "-o", "x.mcap")  # fmt: skip
    assert r.exit_code == 0, r.output
    got = {(t.object, t.session, t.movement.id, t.trial_id.rsplit("-", 1)[1][:2]): t
           for t in read_trials("x.mcap")}  # fmt: skip
    sims = list(simulate_biotac(list(XU2013_OBJECTS), xu_movements(["slide"]), 2, 1, 0))
    assert len(got) == len(sims) == 2 * len(XU2013_OBJECTS)
    seen: dict[str, int] = {}
    for t in sims:
        seen[t.object] = seen.get(t.object, 0) + 1
        mine = got[(t.object, t.session, "slide", f"{seen[t.object]:02d}")]
        a, b = t.streams["biotac/F0"], mine.streams["biotac/F0"]
        for f in ("electrodes", "pdc", "tac", "tdc", "pac"):
            assert np.array_equal(np.asarray(a[f]).reshape(b[f].shape), b[f]), f
        want = a.device_t_ns if a.device_t_ns is not None else a.t_ns
        assert np.array_equal(b.device_t_ns, want)
    # and the README's command, as written, runs
    r = run("import", "csv", "logs/*/*_bio.csv", "--sensor", "biotac",
            "--labels", "{object}/{object}_{trial}_bio.csv", "-o", "y.mcap")  # fmt: skip
    assert r.exit_code == 0, r.output
