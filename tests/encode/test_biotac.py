from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from sklearn.metrics import roc_auc_score

from tacticli.cli.main import cli
from tacticli.encode import BioTacFeatures, encoder_from_dict
from tacticli.encode.biotac import bandpass, contact_onset
from tacticli.errors import InputError, NotFittedError
from tacticli.features import read_table, write_table
from tacticli.records import Movement, Stream, Trial
from tacticli.store import write_session

HZ = 100.0
PAC_HZ = 2200.0


def biotac_trial(
    kind: str = "press",
    seconds: float = 20.0,
    onset_s: float = 1.0,
    d_e18: float = 50.0,
    disp_mm: float = 2.0,
    tac_step: float = 30.0,
    tdc_slope: float = -2.0,
    tone_hz: float = 100.0,
    tone_amp: float = 20.0,
    contact: bool = True,
    fingers: tuple[str, ...] = ("F0",),
    e18_scale: tuple[float, ...] = (1.0, 3.0),
    force: bool = False,
    tid: str = "t",
) -> Trial:
    """A BioTac trial with known answers: steps and ramps start 0.2 s after contact."""
    T = int(seconds * HZ)
    t = np.arange(T) / HZ
    rel = t - onset_s
    after = (rel >= 0.2) if contact else np.zeros(T, bool)
    streams = {}
    for j, f in enumerate(fingers):
        pdc = np.full(T, 2000.0) + (100.0 * (rel >= 0) if contact else 0)
        e = np.full((T, 19), 3000.0)
        e[:, 17] += d_e18 * e18_scale[j] * np.clip((rel - 0.2) / 0.8, 0, 1) * after
        e[:, 9] -= 40.0 * after
        tac = 2000.0 + tac_step * (rel >= 6.0)
        tdc = 1900.0 + tdc_slope * np.clip(rel, 0, None)
        tp = np.arange(T * 22) / PAC_HZ
        pac = (
            1700
            + tone_amp * np.sin(2 * np.pi * tone_hz * tp)
            + 200 * np.sin(2 * np.pi * 3 * tp)
            + 50 * np.sin(2 * np.pi * 900 * tp)
        )
        streams[f"biotac/{f}"] = Stream(
            np.arange(T, dtype=np.int64) * 10_000_000,
            {"electrodes": e, "pdc": pdc, "tac": tac, "tdc": tdc, "pac": pac.reshape(T, 22)},
        )
    d = disp_mm * np.clip((rel - 0.2) / 0.8, 0, 1) * after
    streams["robot/displacement"] = Stream(
        np.arange(T, dtype=np.int64) * 10_000_000, {"disp_mm": d[:, None]}
    )
    if force:
        F = np.tile([0.6, 0.8, -2.0], (T, 1))
        streams["robot/force"] = Stream(np.arange(T, dtype=np.int64) * 10_000_000, {"force_n": F})
    return Trial(tid, "biotac", "obj", Movement(kind, kind, {}, seconds), streams=streams)


def test_contact_onset_is_the_pdc_step():
    tr = biotac_trial(onset_s=1.23)
    s = tr.streams["biotac/F0"]
    assert contact_onset(s["pdc"], s.t_ns, 10.0, 0.1) == 123
    assert contact_onset(s["pdc"], s.t_ns, 150.0, 0.1) is None


def test_compliance_thermal_by_hand():
    tr = biotac_trial()
    enc = BioTacFeatures(
        features="compliance,thermal,thermal_mean,tdc_delta,pdc_delta,electrodes_total"
    ).fit([tr])
    v = dict(zip(enc.column_names("press"), enc.extract(tr), strict=True))
    assert v["compliance"] == pytest.approx(np.log((50 + 1) / (2 + 0.001)), abs=1e-12)
    assert v["thermal"] == pytest.approx(30.0, abs=1e-12)  # TAC stepped at 6 s, read at 15 s
    # mean over the 15 s window of a step at 6 s: the share of samples at or after 6 s
    rel = np.arange(2000) / HZ - 1.0
    win = (rel >= 0) & (rel <= 15.0 + 1e-9)
    assert v["thermal_mean"] == pytest.approx(30.0 * np.mean(rel[win] >= 6.0 - 1e-9), abs=1e-9)
    # TDC ramp -2/s: read-out mean over 14.5-15 s is -29.5, reference mean over 0-0.05 s is -0.05
    assert v["tdc_delta"] == pytest.approx(-2.0 * (14.75 - 0.025), abs=1e-9)
    assert v["pdc_delta"] == pytest.approx(100.0)
    assert v["electrodes_total"] == pytest.approx(50.0 + 40.0)
    # a shorter thermal window reads before the step
    short = BioTacFeatures(features="thermal", thermal_s=3.0).fit([tr])
    assert short.extract(tr)[0] == pytest.approx(0.0)
    # electrodes are configurable: E10 alone sees 40 counts
    e10 = BioTacFeatures(features="compliance", electrodes=(10,)).fit([tr]).extract(tr)[0]
    assert e10 == pytest.approx(np.log(41 / 2.001))
    both = BioTacFeatures(features="compliance", electrodes="all").fit([tr]).extract(tr)[0]
    assert both == pytest.approx(np.log(91 / 2.001))


def test_texture_is_log10_variance_of_the_in_band_tone():
    tr = biotac_trial("slide", seconds=6.0, onset_s=0.5, tone_amp=20.0)
    enc = BioTacFeatures(features="texture,roughness,fineness").fit([tr])
    v = dict(zip(enc.column_names("slide"), enc.extract(tr), strict=True))
    # 20-500 Hz removes the 3 Hz drift and 900 Hz hum; a sinusoid of amplitude A has variance A²/2
    assert v["texture"] == pytest.approx(np.log10(20.0**2 / 2), abs=0.01)
    assert v["roughness"] == pytest.approx(
        v["texture"], abs=0.05
    )  # Parseval: PSD integral = variance
    assert v["fineness"] == pytest.approx(100.0, abs=3.0)
    louder = (
        BioTacFeatures(features="texture")
        .fit([tr])
        .extract(biotac_trial("slide", seconds=6.0, tone_amp=200.0))[0]
    )
    assert louder - v["texture"] == pytest.approx(2.0, abs=0.01)  # 10x amplitude = 100x power


def test_bandpass_passes_band_and_rejects_outside():
    fs = PAC_HZ
    t = np.arange(22000) / fs
    for f, gain in ((100.0, 1.0), (300.0, 1.0), (2.0, 0.0), (1000.0, 0.0)):
        y = bandpass(np.sin(2 * np.pi * f * t), fs, (20, 500))[2000:-2000]
        assert np.sqrt(2 * np.var(y)) == pytest.approx(gain, abs=0.02)
    with pytest.raises(InputError, match="band"):
        bandpass(np.zeros(1000), fs, (20, 1500))


def test_pac_bands_peak_at_the_tone():
    tr = biotac_trial("slide", seconds=6.0, tone_hz=150.0)
    enc = BioTacFeatures(features="pac_bands").fit([tr])
    names = enc.column_names("slide")
    assert names == ["band_20_50", "band_50_100", "band_100_200", "band_200_500"]
    v = enc.extract(tr)
    assert names[int(np.argmax(v))] == "band_100_200"
    assert v[2] == pytest.approx(np.log10(20.0**2 / 2), abs=0.1)


def test_traction_from_force():
    tr = biotac_trial("slide", seconds=4.0, force=True)
    assert BioTacFeatures(features="traction").fit([tr]).extract(tr)[0] == pytest.approx(0.5)
    with pytest.raises(InputError, match="force_n"):
        BioTacFeatures(features="traction").fit([biotac_trial("slide", seconds=4.0)]).extract(
            biotac_trial("slide", seconds=4.0)
        )


def test_onset_modes_and_defaults_per_movement():
    none = biotac_trial(contact=False)
    with pytest.raises(InputError, match="never rises"):
        BioTacFeatures(onset="pdc").fit([none]).extract(none)
    # auto: the trial is taken to start in contact
    assert np.isfinite(BioTacFeatures(onset="auto").fit([none]).extract(none)).all()
    enc = BioTacFeatures()
    assert enc.column_names("press") == ["compliance"]
    assert enc.column_names("slide") == ["texture"]
    assert enc.column_names("static") == ["thermal"]
    assert enc.column_names("hold") == ["compliance", "thermal"]
    with pytest.raises(InputError, match="no default"):
        enc.column_names("sinusoid")
    with pytest.raises(InputError, match="unknown feature"):
        BioTacFeatures(features="colour").column_names("press")


def test_fingers_mean_each_and_one():
    tr = biotac_trial(fingers=("F0", "F1"))  # F1 sees three times the E18 change
    c0, c1 = np.log(51 / 2.001), np.log(151 / 2.001)
    assert BioTacFeatures(fingers="mean").fit([tr]).extract(tr)[0] == pytest.approx((c0 + c1) / 2)
    each = BioTacFeatures(fingers="each").fit([tr])
    assert each.features_["press@none"] == ["compliance[F0]", "compliance[F1]"]
    np.testing.assert_allclose(each.extract(tr), [c0, c1])
    assert BioTacFeatures(fingers="F1").fit([tr]).extract(tr)[0] == pytest.approx(c1)


def test_one_movement_per_pair_table_and_round_trip(tmp_path):
    trials = [
        biotac_trial("press", tid="p"),
        biotac_trial("slide", seconds=6.0, tid="s"),
        biotac_trial("static", tid="h"),
    ]
    trials = [
        Trial(**{**t.__dict__, "movement": Movement(t.movement.kind, t.movement.kind)})
        for t in trials
    ]
    enc = BioTacFeatures()
    with pytest.raises(NotFittedError):
        enc.transform(trials)
    tab = enc.fit_transform(trials)
    assert tab.pairs == ["press@none", "slide@none", "static@none"]
    assert [tab.names_for(p) for p in tab.pairs] == [["compliance"], ["texture"], ["thermal"]]
    path = write_table(tab, tmp_path / "xu.features.csv")
    again = encoder_from_dict(read_table(path).encoder)
    np.testing.assert_array_equal(again.transform(trials).X, tab.X)


def _groups(objects: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rigid = np.isin(objects, ["acrylic_211", "steel_vase_702"])
    foam = np.isin(objects, ["black_foam_110", "car_sponge_101", "kitchen_sponge_114"])
    return rigid, foam


def test_real_phac_hold_separates_rigid_from_soft_and_steel_from_foams(phac_trials):
    enc = BioTacFeatures(features="compliance,thermal,tdc_delta")
    tab = enc.fit_transform(phac_trials)
    assert tab.pairs == ["hold@none"] and len(tab) == 60
    X = tab.X_for("hold@none")
    comp, therm, tdc = X.T
    rigid, foam = _groups(tab.object)
    steel = tab.object == "steel_vase_702"
    sf = steel | foam
    # compliance (Xu eq. 1, E18, fingers averaged): more electrode change per mm on rigid objects
    assert roc_auc_score(rigid, comp) > 0.98
    assert roc_auc_score(steel[sf], comp[sf]) == 1.0
    # thermal (ΔTAC over the hold): the steel vase draws heat, foams insulate
    assert roc_auc_score(steel[sf], therm[sf]) > 0.95
    # the DC temperature falls further on the rigid objects, with no overlap at all
    assert roc_auc_score(rigid, -tdc) == 1.0
    # all 19 electrodes: compliance alone separates rigid from soft without overlap
    all_e = (
        BioTacFeatures(features="compliance", electrodes="all")
        .fit_transform(phac_trials)
        .X_for("hold@none")[:, 0]
    )
    assert all_e[rigid].min() > all_e[~rigid].max()
    # the compliance label the importer gives agrees
    assert set(tab.y_for("compliance")[rigid]) == {"rigid"}


def test_cli_encode_biotac(tmp_path, phac_trials):
    sub = [t for t in phac_trials if t.trial_id.endswith("_01")]
    write_session(tmp_path / "hold.mcap", sub)
    out = tmp_path / "phac.features.parquet"
    res = CliRunner().invoke(
        cli, ["encode", "biotac", str(tmp_path / "hold.mcap"), "-o", str(out), "--json"]
    )
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["pairs"] == [
        {"pair": "hold@none", "trials": 6, "dims": 2, "features": "compliance,thermal"}
    ]
    tab = read_table(out)
    np.testing.assert_allclose(tab.X, BioTacFeatures().fit_transform(sub).X, rtol=1e-12)
    res = CliRunner().invoke(
        cli,
        [
            "encode",
            "biotac",
            str(tmp_path / "hold.mcap"),
            "-o",
            str(out),
            "--features",
            "texture,colour",
        ],
    )
    assert res.exit_code == 2 and "unknown feature 'colour'" in res.output


def test_simulated_xu_rig_orders_objects_like_the_paper():
    from tacticli.sim.biotac import simulate_biotac

    trials = list(simulate_biotac(trials=2, sessions=1, seed=0))
    tab = BioTacFeatures().fit_transform(trials)
    assert [tab.names_for(p) for p in tab.pairs] == [["compliance"], ["texture"], ["thermal"]]

    def auc(pair: str, task: str, positive: str) -> float:
        y = tab.y_for(task, pair)
        return roc_auc_score(y == positive, tab.X_for(pair)[:, 0])

    assert auc("press@none", "compliance", "rigid") == 1.0
    assert auc("slide@none", "texture", "rough") > 0.95
    rows = tab.rows("static@none")
    thermal = {o: tab.X[rows & (tab.object == o), 0].mean() for o in tab.objects}
    assert max(thermal, key=thermal.get) == "copper"  # largest heat flow (Xu Fig. 4)
