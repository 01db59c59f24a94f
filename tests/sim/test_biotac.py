"""The simulated BioTac rig: layout, baselines like PHAC-2, Xu 2013's physics and day drift."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from scipy.signal import butter, sosfiltfilt
from sklearn.naive_bayes import GaussianNB

from tacticli.errors import FormatError, InputError
from tacticli.sim import XU2013_OBJECTS, resolve_objects, simulate_biotac
from tacticli.sim.biotac import PRESS, STATIC
from tacticli.sim.objects import load_objects_yaml
from tacticli.store import read_trials, write_session

RIGID = {"acrylic", "brick", "copper", "wood"}
ROUGH = {"brick", "damp_sponge", "foam", "wood"}
INSULATORS = {"feather", "foam", "plush_toy", "soft_foam"}
_PAC_BAND = butter(4, [20, 500], btype="bandpass", fs=2200, output="sos")


def onset(trial) -> int:
    """Contact onset: PDC 10 counts above its pre-contact level."""
    pdc = trial.streams["biotac/F0"]["pdc"].astype(float)
    return int(np.argmax(pdc > np.median(pdc[:40]) + 10))


def feature(trial) -> float:
    """Xu 2013 eq. 1-3, computed here independently of tacticli.encode."""
    frames = trial.streams["biotac/F0"]
    disp = trial.streams["robot/displacement"]["disp_mm"][:, 0]
    o = onset(trial)
    if trial.movement.id == "press":  # log(dE18 / d disp) at steady state
        e18 = frames["electrodes"][:, 17].astype(float)
        return float(np.log((e18[-20:].mean() - e18[:40].mean()) / (disp[-20:].mean() - disp[o])))
    if trial.movement.id == "slide":  # log10 var of 20-500 Hz PAC over the middle 1.4 cm
        pac = frames["pac"].astype(float).ravel()
        slid = np.interp(np.arange(pac.size) / 22, np.arange(disp.size), disp)
        band = sosfiltfilt(_PAC_BAND, pac - pac.mean())
        return float(np.log10(band[(slid > 3) & (slid < 17)].var()))
    tac = frames["tac"].astype(float)  # TAC 15 s after contact minus TAC at contact
    return float(tac[o + 1495 : o + 1505].mean() - tac[o - 10 : o].mean())


def features(trials) -> dict[tuple[str, str, int], dict[str, float]]:
    """(session, object, repetition) -> movement -> feature."""
    out: dict[tuple[str, str, int], dict[str, float]] = defaultdict(dict)
    for t in trials:
        rep = int(t.trial_id.rsplit("_", 1)[1])
        out[(t.session, t.object, rep)][t.movement.id] = feature(t)
    return out


@pytest.fixture(scope="module")
def day1(tmp_path_factory) -> list:
    path = tmp_path_factory.mktemp("biotac") / "day1.mcap"
    write_session(path, simulate_biotac(trials=2, sessions=1, seed=0))
    return read_trials(path)


@pytest.fixture(scope="module")
def per_object(day1) -> dict[str, dict[str, float]]:
    """movement -> object -> mean feature over the day's trials."""
    acc: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for (_, obj, _), f in features(day1).items():
        for mv, v in f.items():
            acc[mv][obj].append(v)
    return {mv: {o: float(np.mean(v)) for o, v in d.items()} for mv, d in acc.items()}


def test_trials_carry_the_biotac_channels_at_their_real_durations(day1):
    assert len(day1) == 10 * 3 * 2
    assert [o.name for o in XU2013_OBJECTS] == [
        "acrylic", "brick", "copper", "damp_sponge", "feather",
        "foam", "plush_toy", "silicone", "soft_foam", "wood",
    ]  # fmt: skip
    for t in day1[:3]:
        f = t.streams["biotac/F0"]
        n = round(t.movement.duration_s * 100)
        assert f["electrodes"].shape == (n, 19) and f["electrodes"].dtype == np.uint16
        assert f["pac"].shape == (n, 22)
        for name in ("pdc", "tac", "tdc"):
            assert f[name].shape == (n,) and f[name].dtype == np.uint16
        assert np.all(np.diff(f.device_t_ns) == 10_000_000)
        assert t.streams["robot/displacement"]["disp_mm"].shape == (n, 1)
        assert t.session == "day1" and t.labels["object"] == t.object
    assert {t.movement.id for t in day1} == {"press", "slide", "static"}
    assert STATIC.duration_s > 15 and PRESS.duration_s > 4  # 15 s of heat flow, 4 s of pressure
    for t in day1:
        for v in t.streams["biotac/F0"].fields.values():
            assert v.max() <= 4095  # 12-bit
    copper = next(t for t in day1 if t.object == "copper")
    assert dict(copper.labels) == {
        "object": "copper", "compliance": "rigid", "texture": "smooth", "thermal": "conductor",
    }  # fmt: skip


def test_adc_values_are_like_the_phac2_recordings(day1, datasets: Path):
    real = defaultdict(list)
    for f in sorted((datasets / "phac2-hold").glob("*_0[1-3]_HOLD.mat")):
        m = scipy.io.loadmat(f)
        for k in ("Electrodes", "pdc", "tac", "tdc", "pac"):
            real[k].append(m[f"F0{k}"].astype(float))
    real_e = np.median(np.hstack(real["Electrodes"]), axis=1)
    # in-contact frames of the simulated holds (static contact, after the first second)
    held = [t.streams["biotac/F0"] for t in day1 if t.movement.id == "static"]
    sim_e = np.median(np.vstack([h["electrodes"][200:] for h in held]), axis=0)
    assert np.corrcoef(real_e, sim_e)[0, 1] > 0.9  # the same electrode-to-electrode pattern
    assert np.median(np.abs(real_e - sim_e)) < 60
    for k, tol in (("pac", 15), ("tac", 60), ("tdc", 120), ("pdc", 250)):
        r = np.median(np.hstack([x.ravel() for x in real[k]]))
        s = np.median(np.hstack([h[k][200:].ravel() for h in held]))
        assert abs(r - s) < tol, (k, r, s)
    # vibration noise while holding still: same order as the real holds (real ~7-35 counts)
    sim_pac_sd = np.median([h["pac"][300:].std() for h in held])
    assert 3 < sim_pac_sd < 40


def test_compliance_orders_the_objects_as_the_paper(per_object):
    c = per_object["press"]
    assert min(c[o] for o in RIGID) > max(c[o] for o in c if o not in RIGID)
    assert max(c[o] for o in RIGID) - min(c[o] for o in RIGID) < 0.3  # rigid ones look alike
    order = ["silicone", "damp_sponge", "foam", "plush_toy", "soft_foam"]
    assert [c[o] for o in order] == sorted((c[o] for o in order), reverse=True)
    assert abs(c["damp_sponge"] - c["feather"]) < 0.35  # the paper's one confusion


def test_texture_separates_rough_from_smooth_only(per_object):
    x = per_object["slide"]
    smooth = [x[o] for o in x if o not in ROUGH]
    assert min(x[o] for o in ROUGH) > max(smooth) + 0.3
    assert max(smooth) - min(smooth) < 0.25  # smooth objects drown in motor noise alike
    assert x["brick"] == max(x.values())


def test_heat_flow_follows_effusivity(per_object):
    th = per_object["static"]
    assert max(th, key=th.get) == "copper"
    assert max(th[o] for o in INSULATORS) < min(th[o] for o in th if o not in INSULATORS)
    assert th["brick"] > th["acrylic"]
    assert abs(th["acrylic"] - th["wood"]) < 6  # thermally alike: texture tells them apart


def test_drift_between_days_hurts_and_supervised_correction_recovers():
    f = features(simulate_biotac(trials=5, sessions=3, seed=0, only_sessions=["day1", "day3"]))
    movements = ("press", "slide", "static")

    def xy(day: str, movs=movements):
        keys = sorted(k for k in f if k[0] == day)
        X = np.array([[f[k][m] for m in movs] for k in keys])
        return X, np.array([k[1] for k in keys]), np.array([k[2] for k in keys])

    X1, y1, r1 = xy("day1")
    X3, y3, r3 = xy("day3")
    same_day = np.mean(
        [np.mean(GaussianNB().fit(X1[r1 != r], y1[r1 != r]).predict(X1[r1 == r]) == y1[r1 == r])
         for r in range(5)]
    )  # fmt: skip
    next_days = np.mean(GaussianNB().fit(X1, y1).predict(X3) == y3)
    corrected = np.mean(
        GaussianNB()
        .fit(np.vstack([X1, X3[r3 < 2]]), np.concatenate([y1, y3[r3 < 2]]))
        .predict(X3[r3 >= 2])
        == y3[r3 >= 2]
    )
    assert same_day >= 0.95
    assert next_days <= same_day - 0.08  # day-1 memory misleads on day 3
    assert corrected >= 0.95
    for m in movements:  # no single movement identifies the objects
        Xm, ym, rm = xy("day1", (m,))
        acc = np.mean(
            [np.mean(GaussianNB().fit(Xm[rm != r], ym[rm != r]).predict(Xm[rm == r]) == ym[rm == r])
             for r in range(5)]
        )  # fmt: skip
        assert acc < 0.8, m


def test_sensor_baselines_drift_between_days():
    trials = list(simulate_biotac(XU2013_OBJECTS[:1], [PRESS], trials=1, sessions=3, seed=0))
    rest = {t.session: t.streams["biotac/F0"] for t in trials}
    tdc = {d: float(np.mean(r["tdc"][:40])) for d, r in rest.items()}
    e = {d: r["electrodes"][:40].astype(float).mean(axis=0) for d, r in rest.items()}
    assert abs(tdc["day3"] - tdc["day1"]) > 20  # the room's temperature moved
    assert np.abs(e["day3"] - e["day1"]).mean() > 5


def test_same_seed_same_bytes(tmp_path):
    kw = dict(objects=XU2013_OBJECTS[2:3], movements=[PRESS], trials=1, sessions=2)
    paths = [tmp_path / f"{k}.mcap" for k in range(3)]
    for p, seed in zip(paths, (4, 4, 5), strict=True):
        write_session(p, simulate_biotac(seed=seed, **kw), metadata={"seed": seed})
    assert paths[0].read_bytes() == paths[1].read_bytes() != paths[2].read_bytes()


def test_objects_from_yaml(tmp_path):
    good = tmp_path / "objects.yaml"
    good.write_text(
        "objects:\n"
        "  - {name: sandpaper, compliance_mm_n: 0, roughness: 300, fineness_hz: 200,"
        " effusivity: 500, labels: {texture: rough}}\n"
        "  - {name: glass, compliance_mm_n: 0, roughness: 3, fineness_hz: 80, effusivity: 1400}\n"
    )
    objs = resolve_objects(str(good), "biotac")
    assert [o.name for o in objs] == ["sandpaper", "glass"]
    trials = list(simulate_biotac(objs, trials=2, sessions=1, seed=1))
    assert trials[0].labels == {"object": "sandpaper", "texture": "rough"}
    per = defaultdict(list)
    for (_, obj, _), fs in features(trials).items():
        per[obj].append(fs["slide"])
    assert min(per["sandpaper"]) > max(per["glass"]) + 1  # much rougher
    bad = tmp_path / "bad.yaml"
    bad.write_text("- {name: x, compliance_mm_n: 0, roughness: 1, fineness_hz: 10}\n")
    with pytest.raises(FormatError, match="effusivity"):
        load_objects_yaml(bad, "biotac")
    bad.write_text("- {name: x, colour: red}\n")
    with pytest.raises(FormatError, match="unknown key 'colour'"):
        load_objects_yaml(bad, "biotac")
    bad.write_text(
        "- {name: x, compliance_mm_n: -1, roughness: 1, fineness_hz: 10, effusivity: 1}\n"
    )
    with pytest.raises(FormatError, match="compliance_mm_n"):
        load_objects_yaml(bad, "biotac")


def test_bad_parameters_are_rejected():
    with pytest.raises(InputError, match="sessions"):
        next(simulate_biotac(sessions=0))
    with pytest.raises(InputError, match="trials"):
        next(simulate_biotac(trials=-2))
    with pytest.raises(InputError, match="unknown object set"):
        resolve_objects("xu2014", "biotac")
    with pytest.raises(InputError, match="no such session"):
        next(simulate_biotac(sessions=2, only_sessions=["day3"]))
