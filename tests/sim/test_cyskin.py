"""The simulated CySkin rig: file layout, determinism, and the physics of Scimeca 2020."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from sklearn.decomposition import PCA
from sklearn.naive_bayes import GaussianNB
from sklearn.preprocessing import MinMaxScaler

from tacticli.errors import InputError
from tacticli.sim import SCIMECA2020_OBJECTS, parse_morphology, simulate_cyskin, sinusoid_grid
from tacticli.sim.cyskin import probe_path_mm
from tacticli.store import read_trials, write_session

STEPS = [0, 25, 50, 75]  # the published data samples a touch at t = 0, 0.5, 1.0, 1.5 s


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> list:
    """The paper's 8 objects x 27 pairs, 5 touches each (the paper has 10), read back."""
    path = tmp_path_factory.mktemp("cyskin") / "sim.mcap"
    write_session(path, simulate_cyskin(repeats=5, seed=0))
    return read_trials(path)


def _deltas(trials, steps=None) -> np.ndarray:
    out = []
    for t in trials:
        a = t.streams["cyskin/0"]["taxels"].astype(float)
        a = a if steps is None else a[steps]
        out.append((a - a[0]).ravel())
    return np.array(out)


def leave_one_object_out(trials, task: str) -> float:
    """Scimeca's protocol: beliefs from all but one object of each class, test on those two.

    MinMax + PCA(2) on first-frame-subtracted trials, then a Gaussian per class; the mean
    accuracy over folds that hold out every object once (object i of each class in fold i).
    With the catalogue's sorted names the two held-out objects differ only in the task's
    property, so a pair that carries no information about it scores near chance.
    """
    X = _deltas(trials)
    y = np.array([t.labels[task] for t in trials])
    obj = np.array([t.object for t in trials])
    classes = sorted(set(y))
    first = sorted(set(obj[y == classes[0]]))
    second = sorted(set(obj[y == classes[1]]))
    accs = []
    for a, b in zip(first, second, strict=True):
        test = np.isin(obj, [a, b])
        scaler = MinMaxScaler().fit(X[~test])
        pca = PCA(2).fit(scaler.transform(X[~test]))
        clf = GaussianNB().fit(pca.transform(scaler.transform(X[~test])), y[~test])
        accs.append(np.mean(clf.predict(pca.transform(scaler.transform(X[test]))) == y[test]))
    return float(np.mean(accs))


def test_trials_are_raw_50hz_frames_with_labels(study):
    assert len(study) == 8 * 27 * 5
    t = study[0]
    frames = t.streams["cyskin/0"]
    assert frames["taxels"].shape == (100, 7) and frames["taxels"].dtype == np.int32
    assert np.all(np.diff(frames.device_t_ns) == 20_000_000)  # 50 Hz, 2 s from contact
    assert t.start_ns == frames.device_t_ns[0]
    assert np.all(frames.t_ns >= frames.device_t_ns)  # host receives after the device sends
    raw = np.concatenate([s.streams["cyskin/0"]["taxels"] for s in study])
    assert raw.min() >= 0 and raw.max() <= 65535
    assert 25_000 < np.median(raw) < 35_000  # the converter's rest value is kept
    pairs = {s.pair for s in study}
    assert len(pairs) == 27 and "a4@3mm" in pairs and "a0@0mm" in pairs
    assert {s.object for s in study} == {o.name for o in SCIMECA2020_OBJECTS}
    rsh = next(s for s in study if s.object == "rsh")
    assert dict(rsh.labels) == {"geometry": "round", "texture": "smooth", "stiffness": "hard"}
    assert (
        rsh.morphology.id in {"0mm", "3mm", "5mm"} and "protrusions" in rsh.morphology.description
    )


def test_default_grid_is_the_papers_nine_actions():
    grid = sinusoid_grid()
    assert [m.id for m in grid] == [f"a{k}" for k in range(9)]
    assert [(m.params["Ax"], m.params["Ay"]) for m in grid[:4]] == [
        (-2.5, -2.5), (0.0, -2.5), (2.5, -2.5), (-2.5, 0.0),
    ]  # fmt: skip
    assert all(m.duration_s == 2.0 and m.params["Az"] == 1.0 for m in grid)
    # the authors' velocity law -A w sin(w t), integrated numerically, is the probe path
    t = np.linspace(0, 2, 2001)
    path, vel = probe_path_mm(grid[8], t)
    integrated = np.concatenate([[0.0], np.cumsum((vel[1:, 0] + vel[:-1, 0]) / 2 * np.diff(t))])
    np.testing.assert_allclose(path[:, 0], integrated, atol=1e-5)
    assert path[:, 2].max() == pytest.approx(1.0 * (1 - np.cos(2.0)), rel=1e-6)  # 1.42 mm deeper


@pytest.fixture(scope="module")
def accuracy(study) -> dict[str, dict[str, float]]:
    """task -> pair -> leave-one-object-out accuracy."""
    by_pair = defaultdict(list)
    for t in study:
        by_pair[t.pair].append(t)
    return {
        task: {p: leave_one_object_out(ts, task) for p, ts in by_pair.items()}
        for task in ("geometry", "texture", "stiffness")
    }


def test_flat_filter_hides_texture_that_cones_reveal(accuracy):
    acc = accuracy["texture"]
    flat = [a for p, a in acc.items() if p.endswith("@0mm")]
    cones = [a for p, a in acc.items() if not p.endswith("@0mm")]
    # without protrusions no action separates rough from smooth
    assert max(flat) <= 0.6
    assert max(cones) >= 0.8
    # pressing straight down (a4: no lateral motion) gives cones nothing to climb over
    assert acc["a4@3mm"] < max(cones) - 0.2


@pytest.mark.parametrize("task", ["geometry", "stiffness", "texture"])
def test_every_task_has_a_best_pair_well_above_the_average(accuracy, task):
    acc = np.array(list(accuracy[task].values()))
    assert acc.max() >= 0.8
    assert acc.max() - acc.mean() >= 0.15


def test_hard_objects_load_the_taxels_more(study):
    rise = defaultdict(list)
    for t in study:
        a = t.streams["cyskin/0"]["taxels"].astype(float)
        rise[(t.object, t.morphology.id)].append((a[-1] - a[0]).sum())
    contrast = {}
    for morph in ("0mm", "3mm", "5mm"):
        ratios = [
            np.mean(rise[(hard, morph)]) / np.mean(rise[(hard[:2] + "s", morph)])
            for hard in ("rrh", "rsh", "srh", "ssh")
        ]
        assert min(ratios) > 1.1, (morph, ratios)
        contrast[morph] = np.mean(ratios)
    # filter and object compress in series: the stiffer the filter, the more stiffness shows
    assert contrast["0mm"] > contrast["3mm"] > contrast["5mm"]


def test_edges_break_the_symmetry_of_a_lateral_rub(study):
    """Moving +x by 5 mm carries the ring's +x taxel off a flat square top but barely changes
    its load on the dome; the -x taxel keeps its load on both."""
    lateral = [t for t in study if t.movement.id == "a5" and t.morphology.id == "0mm"]

    def ratio(name: str) -> float:
        d = _deltas([t for t in lateral if t.object == name]).reshape(-1, 100, 7)
        at_max = d[:, 52]  # t = 1.05 s: the rub's far point (w t = pi)
        return float(np.mean(at_max[:, 1]) - np.mean(at_max[:, 4]))

    assert ratio("ssh") < ratio("rsh") - 10  # edged: the leading taxel loses its load


def test_same_seed_same_bytes_and_subsets_agree(tmp_path):
    kw = dict(morphologies=["5mm"], movements=sinusoid_grid(Ax=[2.5], Ay=[0.0]), repeats=2)
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    write_session(a, simulate_cyskin(seed=7, **kw), metadata={"seed": 7})
    write_session(b, simulate_cyskin(seed=7, **kw), metadata={"seed": 7})
    write_session(c, simulate_cyskin(seed=8, **kw), metadata={"seed": 8})
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    # A touch does not depend on which other objects were simulated alongside it, except for
    # the session's slow baseline drift (a constant within the touch, so a rounding of 1 count).
    alone = next(simulate_cyskin(objects=[SCIMECA2020_OBJECTS[3]], seed=7, **kw))
    full = next(t for t in read_trials(a) if t.trial_id == alone.trial_id)
    x = alone.streams["cyskin/0"]["taxels"].astype(int)
    y = full.streams["cyskin/0"]["taxels"].astype(int)
    assert np.abs((x - x[0]) - (y - y[0])).max() <= 2


def test_value_ranges_and_spread_match_the_published_recordings(study, datasets: Path):
    """Sampled like the real data (4 steps, first frame subtracted), the simulated touches
    change by as much as the real ones and scatter as much from repeat to repeat."""
    import h5py

    folder = datasets / "scimeca2020" / "experiment_1"
    info = json.loads((folder / "experiment_info.json").read_text())
    morph_of = {a[0]: a[3] for a in info["actions"]}
    real = defaultdict(list)
    for f in sorted(folder.glob("*_[0-9]*_[0-4].h5")):  # half the samples keeps this fast
        obj, action, _ = f.stem.split("_")
        if True:
            with h5py.File(f) as h:
                d = h["data"][()].reshape(4, 7).astype(float)
            real[(morph_of[int(action)], obj, int(action))].append(d - d[0])
    sim = defaultdict(list)
    for t in study:
        a = t.streams["cyskin/0"]["taxels"][STEPS].astype(float)
        sim[(t.morphology.id, t.object, t.movement.id)].append(a - a[0])

    for morph in ("0mm", "3mm", "5mm"):
        r = np.array([v for k, vs in real.items() if k[0] == morph for v in vs])
        s = np.array([v for k, vs in sim.items() if k[0] == morph for v in vs])
        # typical change over the touch (step 3, taxels 1..6) within a factor of 1.5
        ratio = np.median(s[:, 3, 1:]) / np.median(r[:, 3, 1:])
        assert 1 / 1.5 < ratio < 1.5, (morph, ratio)

        # repeat-to-repeat scatter of that change within a factor of 2
        def spread(groups, morph=morph):
            return np.median(
                [np.std(np.array(v)[:, 3, 1:], axis=0) for k, v in groups.items() if k[0] == morph]
            )

        sr = spread(sim) / spread(real)
        assert 0.5 < sr < 2.0, (morph, sr)


def test_bad_parameters_are_rejected():
    with pytest.raises(InputError, match="repeats"):
        next(simulate_cyskin(repeats=0))
    with pytest.raises(InputError, match="seed"):
        next(simulate_cyskin(seed=-1))
    with pytest.raises(InputError, match="morphology"):
        parse_morphology("cone")
    with pytest.raises(InputError, match="twice"):
        next(simulate_cyskin(morphologies=["3mm", "cone3mm"]))
    assert parse_morphology("flat2mm").id == "0mm" and parse_morphology("cone5mm").id == "5mm"
