"""Options of ``encode pca|lda|standard|biotac`` checked for their effect (issue 19 part 4):
the trial filters, ``--baseline/--length`` against scikit-learn on the stored frames,
``--using`` (the saved encoder, not a new fit), ``--components``, ``--fingers``,
``--compliance-s``, ``--json``, and ``--rrd/--connect/--spawn`` read back."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.decomposition import PCA
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
from sklearn.preprocessing import MinMaxScaler

from tacticli.features import read_table
from tacticli.records import Movement, Stream, Trial
from tacticli.store import read_trials, write_session

from .conftest import invoke


def _trials(path, **where):
    out = []
    for f in sorted(path.glob("*.mcap")) if path.is_dir() else [path]:
        out += read_trials(f)
    return [t for t in out if all(getattr(t, k) in v for k, v in where.items())]


def _frames(trials, n, baseline):
    X = np.stack([t.streams["cyskin/0"]["taxels"][:n].astype(float) for t in trials])
    if baseline == "first":
        X = X - X[:, :1]
    return X.reshape(len(trials), -1)


def test_encode_pca_filters_baseline_length_json_and_rrd(cyskin_dir, viz, tmp_path):
    out = tmp_path / "p.parquet"
    c = viz.run(
        "encode", "pca", cyskin_dir, "-o", out, "--session", "day2", "--morphology", "0mm",
        "--movement", "a1", "--object", "rrh", "--object", "rsh", "--baseline", "none",
        "--length", "50", "--json",
    )  # fmt: skip
    doc = json.loads(c.stdout)
    (pair,) = doc["pairs"]
    assert (doc["trials"], pair["pair"], pair["trials"]) == (6, "a1@0mm", 6)
    table = read_table(out)
    assert set(table.session) == {"day2"} and set(table.object) == {"rrh", "rsh"}
    # --baseline none --length 50: PCA of the first 50 raw frames, as scikit-learn does it
    trials = _trials(cyskin_dir, session={"day2"}, object={"rrh", "rsh"})
    trials = [t for t in trials if t.movement.id == "a1" and t.morphology.id == "0mm"]
    by_id = {t.trial_id: t for t in trials}
    raw = _frames([by_id[i] for i in table.trial_id], 50, "none")
    pca = PCA(2, svd_solver="full").fit(MinMaxScaler().fit_transform(raw))
    assert pair["explained_var"] == pytest.approx(pca.explained_variance_ratio_.sum(), rel=1e-9)
    first = PCA(2, svd_solver="full").fit(
        MinMaxScaler().fit_transform(_frames(trials, 50, "first"))
    )
    assert first.explained_variance_ratio_.sum() != pytest.approx(pair["explained_var"])
    # the .rrd holds each trial's two features as a point of the pair
    pts = np.asarray(c[r"/encode/a1\@0mm/points"].static["Points2D:positions"])
    np.testing.assert_allclose(
        np.sort(pts, axis=0), np.sort(table.X.astype(np.float32), axis=0), rtol=1e-6
    )


def test_encode_lda_components_using_and_rrd(cyskin_dir, viz, tmp_path):
    where = ("--morphology", "3mm", "--movement", "a0")
    fitted = tmp_path / "lda.parquet"
    c = viz.run(
        "encode", "lda", cyskin_dir, "-o", fitted, "--task", "object", "--components", "2",
        "--session", "day1", "--baseline", "none", "--length", "40", *where, "--object", "rrh",
        "--object", "rrs", "--object", "rsh", "--json",
    )  # fmt: skip
    doc = json.loads(c.stdout)
    assert [p["dims"] for p in doc["pairs"]] == [2]
    assert doc["trials"] == 3 * 3  # the three objects kept, 3 trials each
    assert r"/encode/a0\@3mm/points" in c
    train = [t for t in _trials(cyskin_dir, session={"day1"}, object={"rrh", "rrs", "rsh"})]
    train = [t for t in train if t.pair == "a0@3mm"]
    lda = LinearDiscriminantAnalysis(n_components=2).fit(
        _frames(train, 40, "none"), [t.object for t in train]
    )
    # --using applies the day1 projection to day2 (the same map, not a day2 fit)
    applied = tmp_path / "day2.parquet"
    res = invoke(
        "encode", "lda", cyskin_dir, "-o", applied, "--using", fitted, "--session", "day2",
        *where, "--json",
    )  # fmt: skip
    assert json.loads(res.stdout)["applied_saved_encoder"] == str(fitted)
    t2 = read_table(applied)
    by_id = {t.trial_id: t for t in _trials(cyskin_dir, session={"day2"})}
    want = lda.transform(_frames([by_id[i] for i in t2.trial_id], 40, "none"))
    # LDA directions are defined up to sign (and scikit-learn's scaling of them)
    for k in range(2):
        r = np.corrcoef(t2.X[:, k], want[:, k])[0, 1]
        assert abs(r) == pytest.approx(1.0, abs=1e-6)


def test_encode_standard_on_trials_and_on_a_table(cyskin_dir, cyskin_table, viz, tmp_path):
    out = tmp_path / "z.csv"
    c = viz.run(
        "encode", "standard", cyskin_dir, "--output", out, "--baseline", "none", "--length", "3",
        "--session", "day1", "--morphology", "0mm", "--movement", "a0", "--object", "rrh",
        "--object", "rrs", "--json",
    )  # fmt: skip
    (pair,) = json.loads(c.stdout)["pairs"]
    assert pair["dims"] == 21  # 3 raw frames x 7 taxels
    z = read_table(out)
    by_id = {t.trial_id: t for t in _trials(cyskin_dir, session={"day1"})}
    raw = _frames([by_id[i] for i in z.trial_id], 3, "none")
    np.testing.assert_allclose(z.X, (raw - raw.mean(0)) / raw.std(0), atol=1e-6)
    assert r"/encode/a0\@0mm/points" in c
    # a features table: z-scores of day1's columns; --using puts day2 in day1's units
    day1, day2 = tmp_path / "d1.parquet", tmp_path / "d2.parquet"
    invoke("encode", "standard", cyskin_table, "-o", day1, "--session", "day1")
    res = invoke(
        "encode", "standard", cyskin_table, "-o", day2, "--using", day1, "--session", "day2",
        "--json",
    )  # fmt: skip
    assert json.loads(res.stdout)["applied_saved_encoder"] == str(day1)
    src, got = read_table(cyskin_table), read_table(day2)
    for p in src.pairs:
        X1 = src.X_for(p)[src.session[src.indices(p)] == "day1"]
        X2 = src.X_for(p)[src.session[src.indices(p)] == "day2"]
        np.testing.assert_allclose(got.X_for(p), (X2 - X1.mean(0)) / X1.std(0), atol=1e-6)


# --- encode biotac: a two-finger ramp ------------------------------------------------------


def _ramp_trial(tid, obj, session, slope_f1=2):
    """6 s at 100 Hz; contact 1 s in; after it PDC rises 1 (F0) or ``slope_f1`` (F1) a frame."""
    n = 600
    t = np.arange(n, dtype=np.int64) * 10_000_000
    streams = {}
    for finger, slope in (("F0", 1), ("F1", slope_f1)):
        pdc = np.full(n, 2000, np.int64)
        pdc[100:] = 2500 + slope * np.arange(n - 100)
        streams[f"biotac/{finger}"] = Stream(
            t_ns=t,
            device_t_ns=t,
            fields={
                "electrodes": np.full((n, 19), 2000, np.uint16),
                "pdc": pdc.astype(np.uint16),
                "tac": np.full(n, 1000, np.uint16),
                "tdc": np.full(n, 2500, np.uint16),
                "pac": np.full((n, 22), 2000, np.uint16),
            },
        )
    return Trial(
        trial_id=tid,
        sensor="biotac",
        object=obj,
        movement=Movement("hold", "hold", {}, 6.0),
        session=session,
        labels={"material": "metal" if obj == "copper" else "foam"},
        start_ns=int(tid[1:]) * 10**10,
        streams=streams,
    )


@pytest.fixture(scope="module")
def ramps(tmp_path_factory):
    path = tmp_path_factory.mktemp("ramps") / "ramps.mcap"
    trials = [
        _ramp_trial("r0", "copper", "d1"),
        _ramp_trial("r1", "foam", "d1"),
        _ramp_trial("r2", "copper", "d2", slope_f1=3),
    ]
    write_session(path, trials)
    return path


def _pdc(src, out, *extra):
    invoke("encode", "biotac", src, "-o", out, "--features", "pdc_delta", "--onset", "start",
           *extra)  # fmt: skip
    t = read_table(out)
    return dict(zip(t.trial_id, t.X.tolist(), strict=True)), t


def test_encode_biotac_compliance_s_fingers_filters_using_and_rrd(ramps, viz, tmp_path):
    base, _ = _pdc(ramps, tmp_path / "a.csv", "--compliance-s", "2")
    later, _ = _pdc(ramps, tmp_path / "b.csv", "--compliance-s", "3")
    # 1 s later = 100 frames: F0 rises 100 counts, F1 200; the default averages the fingers
    assert later["r0"][0] - base["r0"][0] == pytest.approx(150.0, abs=1e-6)
    f1a, _ = _pdc(ramps, tmp_path / "c.csv", "--compliance-s", "2", "--fingers", "F1")
    f1b, _ = _pdc(ramps, tmp_path / "d.csv", "--compliance-s", "3", "--fingers", "F1")
    assert f1b["r0"][0] - f1a["r0"][0] == pytest.approx(200.0, abs=1e-6)
    each, t = _pdc(ramps, tmp_path / "e.csv", "--fingers", "each")
    assert list(t.names_for(t.pairs[0])) == ["pdc_delta[F0]", "pdc_delta[F1]"]
    assert np.mean(each["r0"]) == pytest.approx(_pdc(ramps, tmp_path / "f.csv")[0]["r0"][0])
    # filters, then --using: the saved encoder's 3 s read-out applied to every trial
    fitted = tmp_path / "fit.parquet"
    c = viz.run(
        "encode", "biotac", ramps, "-o", fitted, "--features", "pdc_delta", "--onset", "start",
        "--compliance-s", "3", "--session", "d1", "--object", "copper", "--movement", "hold",
        "--morphology", "none", "--json",
    )  # fmt: skip
    assert json.loads(c.stdout)["trials"] == 1 and list(read_table(fitted).trial_id) == ["r0"]
    assert any(p.startswith("/encode/") and p.endswith("/points") for p in c.paths())
    invoke("encode", "biotac", ramps, "-o", tmp_path / "g.csv", "--using", fitted)
    t = read_table(tmp_path / "g.csv")
    applied = dict(zip(t.trial_id, t.X.tolist(), strict=True))
    assert applied == later
    assert applied["r2"][0] - base["r2"][0] == pytest.approx(200.0, abs=1e-6)  # (1 + 3) / 2


def test_encode_using_refuses_encoder_options_beside_it(cyskin_dir, ramps, tmp_path):
    """--using applies the saved encoder as it was fitted: encoder options beside it would be
    ignored, so they are a one-line error naming them, and nothing is written."""
    fitted = tmp_path / "fit.parquet"
    invoke("encode", "pca", cyskin_dir, "-o", fitted, "--session", "day1")
    out = tmp_path / "new.parquet"
    res = invoke("encode", "pca", cyskin_dir, "-o", out, "--using", fitted, "--components", "3",
                 "--baseline", "none", ok=False)  # fmt: skip
    assert res.exit_code == 2 and not out.exists()
    assert res.output.strip().splitlines() == [
        f"error: {fitted}: --using: the saved encoder is applied as it was fitted, so "
        "--components, --baseline would be ignored; drop them, or fit a new encoder without "
        "--using"
    ]
    res = invoke("encode", "biotac", ramps, "-o", out, "--using", fitted, "--compliance-s", "2",
                 ok=False)  # fmt: skip
    assert res.exit_code == 2 and "so --compliance-s would be ignored" in res.output
    # the filters and the outputs are not encoder options: they still go with --using
    invoke("encode", "pca", cyskin_dir, "-o", out, "--using", fitted, "--session", "day2")
    assert set(read_table(out).session) == {"day2"}
