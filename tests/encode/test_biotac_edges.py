"""BioTac features never go NaN (issue 12 part 5): short contacts, late onsets, constant or
saturated channels, a finger that never touches: every value finite, or the trial refused with
one line naming it and the reason."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.signal import butter, sosfiltfilt

from tacticli.cli.main import cli
from tacticli.encode import BioTacFeatures
from tacticli.encode.biotac import FEATURES, QUANTISATION_VAR, RICH
from tacticli.errors import InputError
from tacticli.records import Stream
from tacticli.store import write_session

from .test_biotac import PAC_HZ, biotac_trial

BANDS = ["band_20_50", "band_50_100", "band_100_200", "band_200_500"]


def _with(trial, **fields):
    """``trial`` with some biotac/F0 fields replaced."""
    s = trial.streams["biotac/F0"]
    streams = dict(trial.streams)
    streams["biotac/F0"] = Stream(s.t_ns, {**s.fields, **fields})
    return replace(trial, streams=streams)


def _rich(trial):
    enc = BioTacFeatures(features="rich").fit([trial])
    return dict(zip(enc.features_[trial.pair], enc.extract(trial), strict=True))


def test_rich_is_every_descriptor_the_trial_supports():
    tr = biotac_trial("slide", seconds=6.0, force=True)
    v = _rich(tr)
    assert list(v) == BioTacFeatures(features="rich").column_names(
        "slide", [f for f in FEATURES if f in RICH or f in ("compliance", "traction")]
    )
    assert {"compliance", "traction", *BANDS, "e19_delta", "fineness"} <= set(v)
    assert all(np.isfinite(x) for x in v.values())
    # without a force stream traction is left out, not NaN
    assert "traction" not in _rich(biotac_trial("slide", seconds=6.0))
    # a pair keeps only what all of its trials support
    no_disp = replace(
        biotac_trial("slide", seconds=6.0, tid="b"),
        streams={k: s for k, s in biotac_trial("slide", seconds=6.0).streams.items()
                 if not k.startswith("robot/")},
    )  # fmt: skip
    enc = BioTacFeatures(features="rich").fit([biotac_trial("slide", seconds=6.0), no_disp])
    assert "compliance" not in enc.features_["slide@none"]
    assert np.isfinite(enc.transform([no_disp]).X).all()


def test_constant_and_saturated_channels_give_the_quantisation_floor():
    tr = biotac_trial("slide", seconds=6.0)
    T = len(tr.streams["biotac/F0"].t_ns)
    flat = _with(
        tr,
        pac=np.full((T, 22), 4095.0),  # saturated
        pdc=np.full(T, 4095.0),
        tac=np.full(T, 4095.0),
        tdc=np.zeros(T),
        electrodes=np.full((T, 19), 4095.0),
    )
    v = _rich(flat)
    assert all(np.isfinite(x) for x in v.values())
    q = QUANTISATION_VAR / (PAC_HZ / 2)
    assert v["texture"] == pytest.approx(np.log10(q * 480))
    for name, (a, b) in zip(BANDS, ((20, 50), (50, 100), (100, 200), (200, 500)), strict=True):
        assert v[name] == pytest.approx(np.log10(q * (b - a)))
    # white noise floor: its centroid is the middle of the band (to the PSD bins)
    assert v["fineness"] == pytest.approx(260.0, abs=5.0)
    assert v["thermal"] == 0.0 and v["pdc_delta"] == 0.0 and v["electrodes_total"] == 0.0


def test_a_finger_that_never_touches_is_finite():
    v = _rich(biotac_trial("slide", seconds=6.0, contact=False))
    assert all(np.isfinite(x) for x in v.values())


def test_short_windows_measure_band_power_by_parseval_not_nan():
    """A 0.2 s contact: a Welch PSD of it has 1-2 bins in 20-50 Hz (the old NaN); the band power
    is the variance of the contact band-passed to the band, checked against scipy directly."""
    seconds = 3.0
    tr = biotac_trial("slide", seconds=seconds, onset_s=seconds - 0.25, tone_hz=35.0)
    enc = BioTacFeatures(features="pac_bands,texture", onset="pdc").fit([tr])
    v = dict(zip(enc.features_[tr.pair], enc.extract(tr), strict=True))
    assert all(np.isfinite(x) for x in v.values())
    pac = tr.streams["biotac/F0"]["pac"].reshape(-1)
    x = pac[round((seconds - 0.25) * 100) * 22 :]
    n = len(x)
    sos = butter(4, [20, 50], btype="bandpass", fs=PAC_HZ, output="sos")
    y = sosfiltfilt(sos, x - x.mean())[round(0.25 * n) : round(0.75 * n)]
    q = QUANTISATION_VAR / (PAC_HZ / 2)
    assert v["band_20_50"] == pytest.approx(np.log10(np.var(y) + q * 30), abs=1e-12)
    assert BANDS[int(np.argmax([v[b] for b in BANDS]))] == "band_20_50"  # the 35 Hz tone


def test_a_late_onset_is_refused_naming_the_trial():
    tr = biotac_trial("slide", seconds=3.0, onset_s=2.9, tid="slides/felt_07")
    with pytest.raises(InputError) as exc:
        BioTacFeatures(features="rich", onset="pdc").fit([tr]).extract(tr)
    msg = str(exc.value)
    assert "trial slides/felt_07" in msg and "cycles of 20 Hz" in msg and "late" in msg
    # without the vibration features the same trial encodes
    ok = BioTacFeatures(features="thermal,pdc_delta", onset="pdc").fit([tr]).extract(tr)
    assert np.isfinite(ok).all()


def test_nan_in_a_signal_and_traction_without_normal_force_are_refused():
    tr = biotac_trial("press", seconds=6.0, tid="t9")
    tac = tr.streams["biotac/F0"]["tac"].copy()
    tac[400] = np.nan
    with pytest.raises(InputError, match=r"trial t9: thermal_mean of biotac/F0 is nan"):
        BioTacFeatures(features="thermal_mean").fit([tr]).extract(_with(tr, tac=tac))
    forced = biotac_trial("slide", seconds=6.0, force=True, tid="t10")
    F = forced.streams["robot/force"]
    zero = np.zeros_like(F["force_n"])
    forced = replace(
        forced, streams={**forced.streams, "robot/force": Stream(F.t_ns, {"force_n": zero})}
    )
    with pytest.raises(InputError, match=r"trial t10: traction needs a normal force"):
        BioTacFeatures(features="traction").fit([forced]).extract(forced)


def _counts(trial):
    """``trial`` as a rig records it: whole ADC counts."""
    streams = {
        k: Stream(s.t_ns, {f: np.round(v).astype(np.uint16) for f, v in s.fields.items()})
        if k.startswith("biotac/")
        else s
        for k, s in trial.streams.items()
    }
    return replace(trial, streams=streams)


def test_encode_rich_through_the_cli(tmp_path):
    late = _counts(biotac_trial("slide", seconds=3.0, onset_s=2.9, tid="late"))
    good = [
        _counts(biotac_trial("slide", seconds=6.0, tid=f"s{i}", tone_amp=10 + i)) for i in range(3)
    ]
    write_session(tmp_path / "s.mcap", good)
    r = CliRunner().invoke(cli, ["encode", "biotac", str(tmp_path / "s.mcap"), "--features",
                                 "rich", "-o", str(tmp_path / "s.features.parquet")])  # fmt: skip
    assert r.exit_code == 0, r.output
    write_session(tmp_path / "bad.mcap", [*good, late])
    args = ["encode", "biotac", str(tmp_path / "bad.mcap"), "--features", "rich", "--onset", "pdc"]
    r = CliRunner().invoke(cli, [*args, "-o", str(tmp_path / "b.parquet")])
    assert r.exit_code == 2
    err = [ln for ln in r.output.splitlines() if ln.startswith("error:")]
    assert len(err) == 1 and "trial late" in err[0] and "Traceback" not in r.output


def test_help_lists_every_feature_with_its_meaning():
    out = CliRunner().invoke(cli, ["encode", "biotac", "--help"], terminal_width=200).output
    for name, meaning in FEATURES.items():
        assert f"{name}  " in out and meaning.split(",")[0][:30] in out, name
    assert "rich = texture" in out


def test_rich_on_the_real_phac_hold_is_finite(phac_trials):
    enc = BioTacFeatures(features="rich").fit(phac_trials)
    tab = enc.transform(phac_trials)
    names = tab.names_for("hold@none")
    assert "compliance" in names and set(BANDS) <= set(names) and "e19_delta" in names
    assert tab.X.shape == (60, len(names)) and np.isfinite(tab.X).all()
