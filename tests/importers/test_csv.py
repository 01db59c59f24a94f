from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from tacticli.errors import FormatError, InputError
from tacticli.importers.csv import import_csv, label_regex, parse_columns, read_csv_trials
from tacticli.store import read_trials


def write_csv(path: Path, columns: dict[str, np.ndarray | list], delimiter: str = ",") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(columns)
    n = len(next(iter(columns.values())))
    lines = [delimiter.join(names)]
    for i in range(n):
        lines.append(delimiter.join(str(columns[c][i]) for c in names))
    path.write_text("\n".join(lines) + "\n")


def biotac_columns(rng: np.random.Generator, n: int, style: str = "e") -> dict[str, np.ndarray]:
    """Recognised BioTac column names; ``style`` picks the electrode spelling."""
    cols: dict[str, np.ndarray] = {"t_us": 1_000_000 + np.arange(n) * 10_000}
    names = {
        "e": [f"e{i}" for i in range(1, 20)],
        "ele": [f"ele{i}" for i in range(1, 20)],
        "electrode_": [f"electrode_{i:02d}" for i in range(1, 20)],
    }[style]
    for name in names:
        cols[name] = rng.integers(0, 4096, n)
    for name in ("pdc", "tac", "tdc"):
        cols[name] = rng.integers(0, 4096, n)
    for i in range(1, 23):
        cols[f"PAC{i}"] = rng.integers(0, 4096, n)
    return cols


def expected_fields(cols: dict[str, np.ndarray], electrode_names: list[str]) -> dict:
    return {
        "electrodes": np.stack([cols[c] for c in electrode_names], 1).astype(np.uint16),
        "pdc": np.asarray(cols["pdc"], np.uint16),
        "tac": np.asarray(cols["tac"], np.uint16),
        "tdc": np.asarray(cols["tdc"], np.uint16),
        "pac": np.stack([cols[f"PAC{i}"] for i in range(1, 23)], 1).astype(np.uint16),
    }


def test_recognised_biotac_columns_round_trip_exactly(tmp_path, run):
    rng = np.random.default_rng(1)
    written = {}
    for obj, style in (("acrylic", "e"), ("black_foam", "ele"), ("wood", "electrode_")):
        for trial in ("01", "02"):
            cols = biotac_columns(rng, 37, style)
            path = tmp_path / "logs" / obj / f"{obj}_{trial}_bio.csv"
            write_csv(path, cols)
            enames = [c for c in cols if c.startswith(("e", "ele"))]
            written[f"{obj}/{obj}_{trial}_bio"] = (cols, enames, path)
    out = tmp_path / "slides.mcap"
    r = run(
        "import", "csv", str(tmp_path / "logs" / "*" / "*_bio.csv"), "--sensor", "biotac",
        "--labels", "{object}/{object}_{trial}_bio.csv", "--movement", "slide", "-o", out,
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    trials = read_trials(out)
    assert sorted(t.trial_id for t in trials) == sorted(written)
    for t in trials:
        cols, enames, path = written[t.trial_id]
        s = t.streams["biotac/F0"]
        for k, v in expected_fields(cols, enames).items():
            assert s[k].dtype == np.uint16 and np.array_equal(s[k], v), k
        assert np.array_equal(s.device_t_ns, cols["t_us"] * 1000)
        assert np.all(np.diff(s.t_ns) == 10_000_000)
        assert t.object == t.trial_id.split("/")[0]
        assert t.labels == {"object": t.object}
        assert t.movement.id == "slide" and t.movement.kind == "slide"
        rel = path.relative_to(tmp_path / "logs").as_posix()
        assert t.source == f"{rel}#sha256:{hashlib.sha256(path.read_bytes()).hexdigest()[:16]}"
    starts = [t.start_ns for t in trials]
    assert all(b > a.end_ns for a, b in zip(trials, starts[1:], strict=False))
    with open(out, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["tacticli.session"]["importer"] == "tacticli.importers.csv"
    assert json.loads(meta["tacticli.session"]["file_count"]) == 6


def test_columns_map_for_other_names(tmp_path):
    rng = np.random.default_rng(2)
    n = 12
    cols: dict[str, np.ndarray] = {}
    order = rng.permutation(19)  # file order scrambled: the map orders by number
    for i in order:
        cols[f"elec[{i:02d}]"] = rng.integers(0, 4096, n)
    cols["P"] = rng.integers(0, 4096, n)
    cols["T"] = rng.integers(0, 4096, n)
    cols["TD"] = rng.integers(0, 4096, n)
    for i in range(22):
        cols[f"AC{i}"] = rng.integers(0, 4096, n)
    cols["clock"] = [f"{0.01 * k:.2f}" for k in range(n)]
    cols["junk_a"] = ["x"] * n
    write_csv(tmp_path / "day3" / "sponge-slide.csv", cols)
    trials = list(
        read_csv_trials(
            str(tmp_path / "*" / "*.csv"),
            sensor="biotac",
            labels="{session}/{object}-{movement}.csv",
            columns="electrodes=elec*,pdc=P,tac=T,tdc=TD,pac=AC*,time=clock,ignore=junk*",
        )
    )
    (t,) = trials
    s = t.streams["biotac/F0"]
    assert np.array_equal(s["electrodes"], np.stack([cols[f"elec[{i:02d}]"] for i in range(19)], 1))
    assert np.array_equal(s["pac"], np.stack([cols[f"AC{i}"] for i in range(22)], 1))
    assert np.array_equal(s["pdc"], cols["P"]) and np.array_equal(s["tdc"], cols["TD"])
    # decimal seconds become exact integer ns
    assert np.array_equal(s.device_t_ns, np.arange(n) * 10_000_000)
    assert (t.session, t.object, t.movement.id) == ("day3", "sponge", "slide")


def test_cyskin_without_time_uses_the_rate_and_extra_labels(tmp_path, run):
    rng = np.random.default_rng(3)
    for day in ("d1", "d2"):
        taxels = rng.integers(-300, 60000, (4, 7))
        cols = {f"taxel{i + 1}": taxels[:, i] for i in range(7)}
        cols |= {"disp_mm_x": rng.normal(size=4), "disp_mm_z": rng.normal(size=4)}
        write_csv(tmp_path / day / "rrh_a4_3mm.csv", cols, delimiter=";")
    out = tmp_path / "sky.mcap"
    r = run(
        "import", "csv", str(tmp_path / "*" / "*.csv"), "--sensor", "cyskin",
        "--labels", "{day}/{object}_{movement}_{morphology}.csv", "--rate-hz", "2", "-o", out,
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    trials = read_trials(out)
    assert [t.labels for t in trials] == [
        {"day": "d1", "object": "rrh"},
        {"day": "d2", "object": "rrh"},
    ]
    assert {t.pair for t in trials} == {"a4@3mm"}
    for t in trials:
        s = t.streams["cyskin/0"]
        assert s["taxels"].dtype == np.int32 and s["taxels"].shape == (4, 7)
        assert np.all(np.diff(s.t_ns) == 500_000_000)
        assert t.streams["robot/displacement"]["disp_mm"].shape == (4, 2)
    # any MCAP reader decodes the frames
    with open(out, "rb") as f:
        n = sum(
            len(p.taxels) == 7
            for *_, p in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/cyskin/0/taxels"]
            )
        )
    assert n == 8


@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    frames=st.integers(1, 30),
    taxels=st.integers(1, 16),
    seed=st.integers(0, 2**32 - 1),
)
def test_any_int32_table_round_trips(tmp_path_factory, frames, taxels, seed):
    rng = np.random.default_rng(seed)
    data = rng.integers(
        np.iinfo(np.int32).min, np.iinfo(np.int32).max, (frames, taxels), endpoint=True
    )
    root = tmp_path_factory.mktemp("prop")
    write_csv(root / "obj.csv", {f"taxel_{i + 1}": data[:, i] for i in range(taxels)})
    import_csv(str(root / "*.csv"), root / "o.mcap", sensor="cyskin", object="obj")
    (t,) = read_trials(root / "o.mcap")
    assert np.array_equal(t.streams["cyskin/0"]["taxels"], data.astype(np.int32))


def test_unknown_column_is_a_one_line_error(tmp_path, run):
    cols = biotac_columns(np.random.default_rng(4), 3)
    cols["humidity"] = [1, 2, 3]
    write_csv(tmp_path / "cube_01.csv", cols)
    r = run("import", "csv", str(tmp_path / "*.csv"), "--sensor", "biotac",
            "--labels", "{object}_{trial}.csv", "-o", tmp_path / "o.mcap")  # fmt: skip
    assert r.exit_code == 2
    lines = r.output.strip().splitlines()
    err = [ln for ln in lines if ln.startswith("error:")]
    assert len(err) == 1
    assert "cube_01.csv: humidity: unknown column; expected" in err[0] and "--columns" in err[0]
    assert "Traceback" not in r.output and not (tmp_path / "o.mcap").exists()


@pytest.mark.parametrize(
    ("edit", "field", "message"),
    [
        (lambda c: c.pop("tac"), "tac", "expected biotac columns for tac"),
        (lambda c: c.pop("e7"), "electrodes", "missing [7]"),
        (lambda c: c.__setitem__("pdc", ["1", "2.5", "3"]), "pdc", "expected integer ADC counts"),
        (lambda c: c.__setitem__("pdc", ["1", "", "3"]), "pdc", "empty value on line 3"),
        (lambda c: c.__setitem__("e1", [1, 70000, 3]), "e1", "70000 on line 3 does not fit uint16"),
        (lambda c: c.__setitem__("t_us", [3, 2, 1]), "t_us", "time goes backwards"),
    ],
)
def test_bad_values_name_file_and_column(tmp_path, edit, field, message):
    cols = biotac_columns(np.random.default_rng(5), 3)
    edit(cols)
    write_csv(tmp_path / "cube_01.csv", cols)
    with pytest.raises(FormatError) as exc:
        list(read_csv_trials(str(tmp_path / "*.csv"), sensor="biotac", object="cube"))
    assert exc.value.path.endswith("cube_01.csv") and exc.value.field == field
    assert message in str(exc.value)


def test_bad_input_through_the_cli(tmp_path, run):
    r = run("import", "csv", str(tmp_path / "*.csv"), "--sensor", "biotac", "--object", "x",
            "-o", tmp_path / "o.mcap")  # fmt: skip
    assert r.exit_code == 2 and "no files match" in r.output
    write_csv(tmp_path / "a" / "cube.csv", biotac_columns(np.random.default_rng(6), 2))
    r = run("import", "csv", str(tmp_path / "a" / "*.csv"), "--sensor", "biotac",
            "--labels", "{object}_{trial}.csv", "-o", tmp_path / "o.mcap")  # fmt: skip
    assert r.exit_code == 2 and "cube.csv: --labels: path does not match" in r.output
    r = run("import", "csv", str(tmp_path / "a" / "*.csv"), "--sensor", "biotac",
            "-o", tmp_path / "o.mcap")  # fmt: skip
    assert r.exit_code == 2 and "{object}" in r.output
    r = run("import", "csv", str(tmp_path / "a" / "*.csv"), "--sensor", "biotac", "--object",
            "c", "--columns", "volts=V*", "-o", tmp_path / "o.mcap")  # fmt: skip
    assert r.exit_code == 2 and "--columns: unknown field 'volts'" in r.output
    r = run("import", "csv", str(tmp_path / "a" / "*.csv"), "--sensor", "biotac", "--object",
            "c", "--columns", "pdc=nothing*", "-o", tmp_path / "o.mcap")  # fmt: skip
    assert (
        r.exit_code == 2 and "cube.csv: pdc: --columns pdc=nothing* matches no column" in r.output
    )
    assert "Traceback" not in r.output


def test_label_patterns_and_column_specs():
    rx = label_regex("{object}/{object}_{trial}_bio.csv")
    m = rx.search("logs/black_foam/black_foam_03_bio.csv")
    assert m is not None and m.groupdict() == {"object": "black_foam", "trial": "03"}
    assert rx.search("logs/black_foam/acrylic_03_bio.csv") is None  # {object} twice must agree
    assert label_regex("*/{object}.csv").search("a/b/cube.csv").group("object") == "cube"
    assert parse_columns("electrodes=E*, pdc=P,ignore=x,ignore=y") == {
        "electrodes": ["E*"],
        "pdc": ["P"],
        "ignore": ["x", "y"],
    }
    with pytest.raises(InputError, match="expected field=column-glob"):
        parse_columns("electrodes")


def test_no_absolute_path_is_recorded(tmp_path, run):
    """Issue 17: sources are relative to the import root plus a content hash; nothing in the
    file (trial headers, session metadata) names the importer's folders."""
    from mcap.reader import make_reader

    rng = np.random.default_rng(2)
    path = tmp_path / "logs" / "wood" / "wood_01_bio.csv"
    write_csv(path, biotac_columns(rng, 20, "e"))
    out = tmp_path / "one.mcap"
    r = run(
        "import", "csv", str(tmp_path / "logs" / "*" / "*_bio.csv"), "--sensor", "biotac",
        "--object", "wood", "--movement", "slide", "-o", out,
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    (t,) = read_trials(out)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    assert t.source == f"wood/wood_01_bio.csv#sha256:{digest}"
    forbidden = [str(p).encode() for p in (tmp_path, tmp_path.resolve(), Path.home())]
    seen = 0
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        for meta in reader.iter_metadata():
            text = json.dumps(meta.metadata).encode()
            assert not any(f in text for f in forbidden), text
            seen += "source" in text.decode()
        for _schema, channel, message in reader.iter_messages():
            assert not any(f in message.data for f in forbidden), channel.topic
            assert not any(f in json.dumps(channel.metadata).encode() for f in forbidden)
    assert seen
