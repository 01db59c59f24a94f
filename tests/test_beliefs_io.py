"""Beliefs files: write_beliefs/read_beliefs as JSON and as .npz (chosen by the extension)."""

from __future__ import annotations

import json
import os
import re
import zipfile

import numpy as np
import pytest
from click.testing import CliRunner

from tacticli.beliefs import BELIEFS_FORMAT, PairBeliefs, read_beliefs, write_beliefs
from tacticli.cli.main import cli
from tacticli.errors import FormatError, InputError, OutputError
from tacticli.features import FeatureTable, write_table

DIMS = (("a1@0mm", 2), ("t@none", 4), ("a2@3mm", 2), ("p@none", 1))
PARAMS = [
    {"covariance": "full"},
    {"covariance": "diag"},
    {"covariance": "pooled"},
    {"covariance": "shrunk"},
    {"covariance": "shrunk", "shrinkage": 0.3},
    {"density": "student", "covariance": "full"},
    {"density": "student", "covariance": "diag", "prior_kappa": 0.5},
]


def _table(seed: int, labels, n: int = 9, dims=DIMS):
    """Padded table: pairs of dimensions 1, 2 and 4, NaN outside their columns."""
    rng = np.random.default_rng(seed)
    D = max(d for _, d in dims)
    X, y, pairs = [], [], []
    for pair, d in dims:
        for k, cls in enumerate(labels):
            block = np.full((n, D), np.nan)
            A = rng.normal(size=(d, d)) * 0.5 + np.eye(d)
            block[:, :d] = rng.normal(size=(n, d)) @ A.T + 2.0 * k + 7.0
            X.append(block)
            y += [cls] * n
            pairs += [pair] * n
    return np.vstack(X), np.asarray(y), np.asarray(pairs)


def _fit(params, labels=("hard", "soft", "spongy"), seed=3) -> tuple[PairBeliefs, tuple]:
    X, y, pairs = _table(seed, labels)
    w = np.random.default_rng(seed).uniform(0.3, 1.0, len(y))
    # two calls, the second adding new pairs, so the pair order interleaves the dimensions
    first = np.isin(pairs, ["t@none", "a1@0mm"])
    b = PairBeliefs(**params).fit(X[first], y[first], pairs[first], sample_weight=w[first])
    b.partial_fit(X[~first], y[~first], pairs[~first], sample_weight=w[~first])
    return b, (X, y, pairs)


def _assert_identical(a: PairBeliefs, b: PairBeliefs, X, pairs) -> None:
    np.testing.assert_array_equal(a.log_likelihood(X, pairs), b.log_likelihood(X, pairs))
    assert a.pairs_.tolist() == b.pairs_.tolist()
    assert a.classes_.dtype == b.classes_.dtype and a.classes_.tolist() == b.classes_.tolist()
    assert a.get_params() == b.get_params() and a.n_features_in_ == b.n_features_in_
    ga, gb = a.groups(), b.groups()
    assert [g.n_features for g in ga] == [g.n_features for g in gb]
    for g, h in zip(ga, gb, strict=True):
        assert g.pairs == h.pairs
        np.testing.assert_array_equal(g.index, h.index)
        np.testing.assert_array_equal(g.means, h.means)
        np.testing.assert_array_equal(g.covariances, h.covariances)
        np.testing.assert_array_equal(g.counts, h.counts)
    for p in a.pairs_:
        np.testing.assert_array_equal(a.columns(p), b.columns(p))


# ---------------------------------------------------------------- round trips
@pytest.mark.parametrize("params", PARAMS, ids=lambda p: "-".join(map(str, p.values())))
def test_npz_round_trip_is_exact_and_equals_json(params, tmp_path):
    b, (X, y, pairs) = _fit(params)
    assert sorted({int(d) for d in b.n_features_}) == [1, 2, 4]
    meta = {"task": "stiffness", "durations_s": {"t@none": 2.5}, "source": "sim.csv"}
    write_beliefs(tmp_path / "b.beliefs.npz", b, **meta)
    write_beliefs(tmp_path / "b.beliefs.json", b, **meta)
    bn, meta_n = read_beliefs(tmp_path / "b.beliefs.npz")
    bj, meta_j = read_beliefs(tmp_path / "b.beliefs.json")
    assert meta_n == meta_j == meta
    _assert_identical(b, bn, X, pairs)
    _assert_identical(bj, bn, X, pairs)
    assert bn.to_dict() == b.to_dict()  # every sufficient statistic, float for float
    # keeps learning identically after the round trip
    for m in (b, bn):
        m.update(X[0], y[0], pairs[0]).decay(0.7)
    np.testing.assert_array_equal(bn.log_likelihood(X, pairs), b.log_likelihood(X, pairs))


def test_npz_layout_stacks_pairs_of_one_dimension(tmp_path):
    b, _ = _fit({"covariance": "full"})
    write_beliefs(tmp_path / "b.npz", b)
    with np.load(tmp_path / "b.npz", allow_pickle=False) as z:
        assert z["header"].dtype == np.uint8  # UTF-8 JSON bytes, 1 byte per character
        header = json.loads(z["header"].tobytes())
        assert header["format"] == BELIEFS_FORMAT
        # pairs in first-seen order; a dimension's rows follow that order
        assert [e["pair"] for e in header["beliefs"]["pairs"]] == b.pairs_.tolist()
        two = [p for p in b.pairs_.tolist() if b.columns(p).size == 2]
        assert two == ["a1@0mm", "a2@3mm"]
        assert z["S2_2"].shape == (2, 3, 2, 2) and z["S1_4"].shape == (1, 3, 4)
        assert z["n_1"].dtype == np.int64
        np.testing.assert_array_equal(z["n_2"], np.stack([b.counts(p) for p in two]))
        assert not any(z[name].dtype == object for name in z.files)


def test_integer_labels_come_back_as_the_json_path_keeps_them(tmp_path):
    b, (X, _, pairs) = _fit({"covariance": "shrunk"}, labels=(3, 10, 7))
    for ext in ("json", "npz"):
        write_beliefs(tmp_path / f"b.{ext}", b)
    bn, _ = read_beliefs(tmp_path / "b.npz")
    bj, _ = read_beliefs(tmp_path / "b.json")
    assert bn.classes_.tolist() == bj.classes_.tolist() == [3, 7, 10]
    assert bn.classes_.dtype.kind == bj.classes_.dtype.kind == "i"
    np.testing.assert_array_equal(bn.predict(X, pairs), b.predict(X, pairs))
    _assert_identical(bj, bn, X, pairs)


def test_extension_is_case_insensitive_and_other_extensions_write_json(tmp_path):
    b, _ = _fit({"covariance": "diag"})
    write_beliefs(tmp_path / "B.NPZ", b)
    assert zipfile.is_zipfile(tmp_path / "B.NPZ")
    write_beliefs(tmp_path / "b.beliefs", b, task="té")
    doc = {"format": BELIEFS_FORMAT, "meta": {"task": "té"}, "beliefs": b.to_dict()}
    # byte for byte what json.dump wrote before .npz existed
    with open(tmp_path / "ref.json", "w", encoding="utf-8") as fh:
        json.dump(doc, fh, allow_nan=False)
    assert (tmp_path / "b.beliefs").read_bytes() == (tmp_path / "ref.json").read_bytes()


# ---------------------------------------------------------------- writing safely
def test_write_replaces_atomically_and_keeps_the_usual_permissions(tmp_path):
    b, _ = _fit({"covariance": "full"})
    path = tmp_path / "b.npz"
    path.write_bytes(b"old")
    write_beliefs(path, b)
    assert zipfile.is_zipfile(path)
    assert sorted(os.listdir(tmp_path)) == ["b.npz"]
    ref = tmp_path / "ref"
    ref.write_text("x")
    assert (path.stat().st_mode & 0o777) == (ref.stat().st_mode & 0o777)


@pytest.mark.parametrize("name", ["b.json", "b.npz"])
def test_failed_write_leaves_the_old_file_and_no_temporary(name, tmp_path, monkeypatch):
    b, _ = _fit({"covariance": "full"})
    path = tmp_path / name
    path.write_bytes(b"old")
    with pytest.raises(TypeError):  # meta that JSON cannot encode
        write_beliefs(path, b, task=object())
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == [name]

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:  # Ctrl-C once the file is written, before the rename
        m.setattr(os, "replace", interrupted)
        with pytest.raises(KeyboardInterrupt):
            write_beliefs(path, b)
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == [name]


def test_interrupted_npz_write_leaves_no_half_archive(tmp_path, monkeypatch):
    b, _ = _fit({"covariance": "full"})

    def savez(fh, *args, **kwargs):  # Ctrl-C half-way through the archive
        fh.write(b"PK\x03\x04 half an archive")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez", savez)
    with pytest.raises(KeyboardInterrupt):
        write_beliefs(tmp_path / "b.npz", b)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("ext", ["json", "npz"])
def test_write_errors(ext, tmp_path):
    b, _ = _fit({"covariance": "full"})
    with pytest.raises(OutputError, match="cannot write") as info:
        write_beliefs(tmp_path / "nowhere" / f"b.{ext}", b)
    assert info.value.path == str(tmp_path / "nowhere" / f"b.{ext}")
    (tmp_path / f"dir.{ext}").mkdir()
    with pytest.raises(OutputError, match="cannot write"):
        write_beliefs(tmp_path / f"dir.{ext}", b)
    assert sorted(os.listdir(tmp_path)) == [f"dir.{ext}"]


# ---------------------------------------------------------------- reading bad files
@pytest.fixture()
def good_npz(tmp_path):
    b, _ = _fit({"covariance": "full"})
    path = tmp_path / "good.npz"
    write_beliefs(path, b, task="stiffness")
    with np.load(path, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    return path, members


def _rewrite(path, members, **changes):
    out = path.with_name("bad.npz")
    new = {k: v for k, v in {**members, **changes}.items() if v is not None}
    with open(out, "wb") as fh:
        np.savez(fh, **new)
    return out


def _raises(path, field, match, cls=FormatError):
    with pytest.raises(cls, match=match) as info:
        read_beliefs(path)
    assert info.value.path == str(path) and info.value.field == field
    assert "\n" not in str(info.value) and str(path) in str(info.value)
    return info.value


def _member_at(path, offset: int) -> str:
    """Name of the archive member whose stored bytes contain ``offset``."""
    raw = path.read_bytes()
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            start = _data_start(raw, info)
            if start <= offset < start + info.compress_size:
                return info.filename.removesuffix(".npy")
    raise AssertionError(f"no member at byte {offset}")


def _inside_largest_member(path) -> int:
    """A byte offset in the middle of the stored data of the archive's largest member."""
    with zipfile.ZipFile(path) as zf:
        info = max(zf.infolist(), key=lambda i: i.compress_size)
    return _data_start(path.read_bytes(), info) + info.compress_size // 2


def _data_start(raw: bytes, info: zipfile.ZipInfo) -> int:
    """Where a member's stored bytes begin: its local header is 30 bytes, then name and extra
    field, whose lengths sit at bytes 26-29 of it."""
    h = info.header_offset
    name_len = int.from_bytes(raw[h + 26 : h + 28], "little")
    extra_len = int.from_bytes(raw[h + 28 : h + 30], "little")
    return h + 30 + name_len + extra_len


def test_missing_file(tmp_path):
    e = _raises(tmp_path / "none.npz", None, "cannot read", InputError)
    assert not isinstance(e, FormatError)


def _hdr(text: str) -> np.ndarray:
    """A header member as the writer stores it: UTF-8 bytes (lone surrogates kept, to break)."""
    return np.frombuffer(text.encode("utf-8", "surrogatepass"), dtype=np.uint8)


def test_files_that_are_not_npz_archives(tmp_path, good_npz):
    path, _ = good_npz
    js = tmp_path / "json.npz"
    js.write_text('{"format": "tacticli.beliefs"}')
    _raises(js, "format", r"expected an \.npz archive.*looks like JSON")
    for name, data in (("empty.npz", b""), ("text.npz", b"hello")):
        (tmp_path / name).write_bytes(data)
        _raises(tmp_path / name, "format", r"expected an \.npz archive \(numpy\.savez\)$")
    raw = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    _raises(tmp_path / "cut.npz", "format", "damaged .npz archive")
    flipped = bytearray(raw)
    at = _inside_largest_member(path)
    flipped[at] ^= 0xFF  # inside one member's data: its CRC no longer matches
    (tmp_path / "flipped.npz").write_bytes(bytes(flipped))
    _raises(tmp_path / "flipped.npz", _member_at(path, at), "unreadable member.*CRC")
    npy = tmp_path / "array.npz"
    with open(npy, "wb") as fh:
        np.save(fh, np.zeros(3))
    _raises(npy, "format", r"expected an \.npz archive")


def test_npz_without_the_marker_or_header(good_npz):
    path, members = good_npz
    _raises(_rewrite(path, members, header=None), "header", "missing member")
    other = _hdr(json.dumps({"format": "something.else"}))
    _raises(_rewrite(path, members, header=other), "format", BELIEFS_FORMAT)
    _raises(_rewrite(path, members, header=_hdr("{nope")), "header", "not JSON")
    _raises(
        _rewrite(path, members, header=np.zeros(3)), "header", r"expected shape \(n,\) of uint8"
    )
    _raises(_rewrite(path, members, header=_hdr("\udcff")), "header", "not JSON")
    doc = json.loads(members["header"].tobytes())
    del doc["beliefs"]["pairs"]
    _raises(_rewrite(path, members, header=_hdr(json.dumps(doc))), "beliefs", "pairs")


def test_npz_with_missing_or_misshaped_members(good_npz):
    path, members = good_npz
    _raises(_rewrite(path, members, S2_4=None), "S2_4", "missing member")
    _raises(
        _rewrite(path, members, S2_2=members["S2_2"][:, :, :1]),
        "S2_2",
        r"expected shape \(2, 3, 2, 2\) of float64, got \(2, 3, 1, 2\)",
    )
    _raises(_rewrite(path, members, W_2=members["W_2"][:1]), "W_2", r"expected shape \(2, 3\)")
    _raises(_rewrite(path, members, n_1=members["n_1"].astype(float)), "n_1", "int64")
    nan = members["Q4_4"].copy()
    nan[0, 1] = np.nan
    _raises(_rewrite(path, members, Q4_4=nan), "Q4_4", "finite")
    objects = path.with_name("objects.npz")
    np.savez(objects, **{**members, "shift_1": np.array([None], dtype=object)})
    _raises(objects, "shift_1", "unreadable member")


def test_npz_with_bad_params_names_the_beliefs(good_npz):
    path, members = good_npz
    doc = json.loads(members["header"].tobytes())
    doc["beliefs"]["params"]["covariance"] = "spherical"
    _raises(_rewrite(path, members, header=_hdr(json.dumps(doc))), "beliefs", "spherical")


# ---------------------------------------------------------------- the CLI
def test_cli_fit_to_npz_ranks_like_json(tmp_path):
    X, y, pairs = _table(5, ("hard", "soft"), n=6)
    objects = np.char.add(y.astype(str), (np.arange(len(y)) % 2).astype(str))
    movement = [p.split("@")[0] for p in pairs]
    morphology = [p.split("@")[1] for p in pairs]
    ft = FeatureTable(
        trial_id=[f"t{i}" for i in range(len(y))],
        object=objects.tolist(),
        movement=movement,
        morphology=morphology,
        X=X,
        labels={"stiffness": y},
        session=["0"] * len(y),
        duration_s=[1.0 + len(m) for m in movement],
    )
    table = tmp_path / "sim.features.csv"
    write_table(ft, table)
    runner = CliRunner()
    ranks = {}
    for ext in ("json", "npz"):
        out = tmp_path / f"x.beliefs.{ext}"
        res = runner.invoke(cli, ["fit", str(table), "--task", "stiffness", "-o", str(out)])
        assert res.exit_code == 0, res.output
        res = runner.invoke(cli, ["rank", str(out), "--json", "--info-samples", "50"])
        assert res.exit_code == 0, res.output
        doc = json.loads(res.output)
        assert doc.pop("beliefs") == str(out)
        ranks[ext] = doc
    assert ranks["npz"] == ranks["json"]
    assert len(ranks["npz"]["ranking"]) == len(DIMS)
    assert all(r["duration_s"] is not None for r in ranks["npz"]["ranking"])
    bad = tmp_path / "bad.npz"
    bad.write_text("not an archive")
    res = runner.invoke(cli, ["rank", str(bad)])
    assert res.exit_code == 2 and "bad.npz" in res.output and "npz archive" in res.output
    assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1


def test_damaged_archives_never_escape_as_other_errors(good_npz, tmp_path):
    path, _ = good_npz
    raw = path.read_bytes()
    rng = np.random.default_rng(7)
    bad = tmp_path / "bad.npz"
    outcomes = set()
    for _ in range(300):
        data = bytearray(raw)
        if rng.random() < 0.5:
            data = data[: int(rng.integers(0, len(data)))]
        else:
            for i in rng.integers(0, len(data), size=int(rng.integers(1, 4))):
                data[i] ^= int(rng.integers(1, 256))
        bad.write_bytes(bytes(data))
        try:
            read_beliefs(bad)
            outcomes.add("read")
        except InputError as exc:  # FormatError is an InputError
            assert exc.path == str(bad) and "\n" not in str(exc)
            outcomes.add(type(exc).__name__)
    assert "FormatError" in outcomes


def test_an_npz_header_without_a_version_is_read_as_version_1(good_npz, tmp_path):
    # version 1 archives had no fourth moments: without "version" the reader must not ask for them
    path, members = good_npz
    header = json.loads(members["header"].tobytes())
    del header["beliefs"]["version"]
    old = {k: v for k, v in members.items() if not k.startswith(("Q3_", "Q4_"))}
    old["header"] = _hdr(json.dumps(header))
    v1 = _rewrite(path, old)
    got, meta = read_beliefs(v1)
    want, _ = read_beliefs(path)
    X, _, pairs = _table(3, ("hard", "soft", "spongy"))
    np.testing.assert_allclose(got.log_likelihood(X, pairs), want.log_likelihood(X, pairs))
    assert meta == {"task": "stiffness"}


def test_a_features_table_or_a_missing_file_where_beliefs_were_expected(tmp_path):
    table = tmp_path / "t.features.csv"
    table.write_text("trial_id,object\n")
    for path in (table, tmp_path / "T.CSV", tmp_path / "t.parquet"):
        path.write_bytes(table.read_bytes())
        with pytest.raises(InputError, match="is a features table, not beliefs") as info:
            read_beliefs(path)
        assert info.value.path == str(path)
    missing = tmp_path / "none.beliefs.json"
    with pytest.raises(InputError, match=r"cannot read: No such file or directory$") as info:
        read_beliefs(missing)
    assert info.value.path == str(missing) and str(missing) in str(info.value)


def test_read_prior_takes_every_documented_form_and_names_the_bad_field(tmp_path):
    from tacticli.beliefs import read_prior

    classes = ["hard", "soft"]
    for doc, want in (
        ({"hard": 9, "soft": 1}, {"hard": 9.0, "soft": 1.0}),
        ({"soft": 0.5}, {"soft": 0.5}),
        ([0.9, 0.1], {"hard": 0.9, "soft": 0.1}),  # in class order
        ({"classes": ["soft", "hard"], "posterior": [0.1, 0.9]}, {"soft": 0.1, "hard": 0.9}),
        ({"classes": ["soft", "hard"], "prior": [0.2, 0.8]}, {"soft": 0.2, "hard": 0.8}),
        (
            {"classes": ["hard", "soft"], "rows": [{"posterior": [0.3, 0.7]}]},
            {"hard": 0.3, "soft": 0.7},
        ),
    ):
        f = tmp_path / "p.json"
        f.write_text(json.dumps(doc))
        assert read_prior(f, classes) == want, doc
    for doc, field, match in (  # the message starts "<file>: <field>: "
        ({"classes": ["soft", "hard"], "prior": [0.2]}, "prior", "expected equally long"),
        (
            {"classes": ["soft", "hard"], "posterior": [0.2]},
            "posterior",
            "expected equally long lists",
        ),
        (
            {"classes": ["soft"], "prior": [-1]},
            "prior",
            r"expected a probability >= 0 for 'soft', got -1",
        ),
        ({"classes": ["soft"], "posterior": [True]}, "posterior", "expected a probability >= 0"),
        ([0.5], "prior", r"expected 2 probabilities, one per class \(hard, soft\), got 1"),
        ({"hard": 0, "soft": 0}, "prior", "every probability is 0"),
        (
            {"rows": [{}, {}]},
            "rows",
            r"holds 2 rows; expected one \(classify --per-object on one object, or a file with "
            r"one posterior\)$",
        ),
        ("hard", "prior", "expected a mapping class -> probability"),
        ({"metal": 1}, "prior", r"unknown classes \['metal'\]; the beliefs have hard, soft"),
    ):
        f = tmp_path / "bad.json"
        f.write_text(json.dumps(doc))
        with pytest.raises(FormatError, match=rf"^{re.escape(str(f))}: {field}: {match}"):
            read_prior(f, classes)


@pytest.mark.parametrize("ext", [".json", ".npz"])
def test_a_value_that_is_not_json_is_never_written(ext, tmp_path):
    # NaN is not JSON: neither format writes it (other readers would refuse the file), and
    # nothing is left behind
    b, _ = _fit({"covariance": "full"})
    path = tmp_path / f"b{ext}"
    with pytest.raises(ValueError, match="JSON compliant"):
        write_beliefs(path, b, durations_s=[1.0, float("nan")])
    assert list(tmp_path.iterdir()) == []


def test_a_beliefs_file_without_beliefs_or_with_malformed_ones_names_the_field(tmp_path):
    path = tmp_path / "b.json"
    path.write_text(json.dumps({"format": BELIEFS_FORMAT, "meta": {}}))
    _raises(path, "beliefs", r"beliefs: missing$")
    with pytest.raises(InputError, match=r"^type: expected type 'PairBeliefs', got 'Other'$"):
        PairBeliefs.from_dict({"type": "Other"})
    b, _ = _fit({"covariance": "full"})
    doc = b.to_dict()
    del doc["pairs"][0]["S2"]
    with pytest.raises(InputError, match=r"^pairs: malformed beliefs: 'S2'$"):
        PairBeliefs.from_dict(doc)


def test_a_parquet_table_under_any_name_is_named_as_a_table(tmp_path):
    path = tmp_path / "t.beliefs.json"
    path.write_bytes(b"PAR1" + b"\0" * 16)
    with pytest.raises(InputError, match="is a features table, not beliefs"):
        read_beliefs(path)
