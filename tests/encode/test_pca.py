from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tacticli.cli.main import cli
from tacticli.encode import PairPCA, encoder_from_dict
from tacticli.encode.base import trial_frames
from tacticli.errors import InputError, NotFittedError
from tacticli.features import read_table, write_table
from tacticli.records import Movement, Stream, Trial
from tacticli.store import write_session
from tests.encode.conftest import cyskin_trials


def svd_pca(train: np.ndarray, test: np.ndarray, k: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Scimeca eq. 1-4 by hand: first frame off, flatten, min-max by train, numpy SVD."""

    def flat(F):
        F = F - F[:, :1]
        return F.reshape(len(F), -1)

    Xtr, Xte = flat(train), flat(test)
    lo, hi = Xtr.min(0), Xtr.max(0)
    span = np.where(hi > lo, hi - lo, 1.0)
    Str, Ste = (Xtr - lo) / span, (Xte - lo) / span
    mu = Str.mean(0)
    _, s, vt = np.linalg.svd(Str - mu, full_matrices=False)
    return (Str - mu) @ vt[:k].T, (Ste - mu) @ vt[:k].T, s


def same_up_to_sign(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> None:
    signs = np.sign(np.sum(a * b, axis=0))
    np.testing.assert_allclose(a, b * signs, atol=atol, rtol=1e-7)


def _trials(frames: np.ndarray, pair=("a0", "3mm")) -> list[Trial]:
    return cyskin_trials_from(frames, pair)


def cyskin_trials_from(frames: np.ndarray, pair=("a0", "3mm")) -> list[Trial]:
    from tacticli.records import Morphology

    return [
        Trial(
            trial_id=f"t{i}",
            sensor="cyskin",
            object=f"o{i % 3}",
            movement=Movement(pair[0], "sinusoid"),
            morphology=Morphology(pair[1]),
            streams={
                "cyskin/0": Stream(np.arange(len(f), dtype=np.int64) * 20_000_000, {"taxels": f})
            },
        )
        for i, f in enumerate(frames)
    ]


def test_matches_numpy_svd_on_simulated_50hz_cyskin():
    rng = np.random.default_rng(1)
    trials = cyskin_trials(rng, n=16, frames=100)
    frames = np.stack([trial_frames(t) for t in trials])
    assert frames.shape == (16, 100, 7)
    tab = PairPCA().fit_transform(trials)
    ref, _, _ = svd_pca(frames, frames)
    same_up_to_sign(tab.X_for("a0@3mm"), ref)
    assert tab.names_for("a0@3mm") == ["pc1", "pc2"]


@settings(max_examples=25, deadline=None)
@given(
    # taxel values are ADC counts: integers
    arrays(
        np.int32,
        st.tuples(st.integers(6, 12), st.integers(2, 5), st.integers(1, 4)),
        elements=st.integers(-2000, 2000),
    ),
    st.integers(1, 2),
)
def test_pca_property_matches_svd(frames, k):
    frames = frames.astype(float)
    _, _, s = svd_pca(frames, frames, k)
    # components are only defined up to sign when their singular values are distinct
    assume(len(s) > k and s[0] > 1e-6 and np.all(np.diff(s[: k + 1]) < -1e-6 * s[0]))
    tab = PairPCA(n_components=k).fit_transform(cyskin_trials_from(frames))
    ref, _, _ = svd_pca(frames, frames, k)
    same_up_to_sign(tab.X_for("a0@3mm"), ref, atol=1e-6 * max(1.0, np.abs(ref).max()))


def test_min_max_scaling_uses_training_statistics_only():
    rng = np.random.default_rng(2)
    train = cyskin_trials(rng, n=12)
    test = cyskin_trials(rng, n=6)
    # test touches press three times harder: scaled values fall outside [0, 1]
    test = [
        Trial(
            **{
                **t.__dict__,
                "streams": {
                    "cyskin/0": Stream(
                        t.streams["cyskin/0"].t_ns, {"taxels": t.streams["cyskin/0"]["taxels"] * 3}
                    )
                },
            }
        )
        for t in test
    ]
    enc = PairPCA().fit(train)
    fitted = {
        k: np.array(v, copy=True)
        for k, v in enc.maps_["a0@3mm"].info.items()
        if k in ("data_min", "data_max")
    }
    Ftr = np.stack([trial_frames(t) for t in train])
    Fte = np.stack([trial_frames(t) for t in test])
    ref_tr, ref_te, _ = svd_pca(Ftr, Fte)
    got_te = enc.transform(test).X_for("a0@3mm")
    signs = np.sign(np.sum(enc.transform(train).X_for("a0@3mm") * ref_tr, axis=0))
    np.testing.assert_allclose(got_te, ref_te * signs, rtol=1e-7, atol=1e-9)
    flat = (Ftr - Ftr[:, :1]).reshape(len(Ftr), -1)
    np.testing.assert_array_equal(fitted["data_min"], flat.min(0))
    np.testing.assert_array_equal(fitted["data_max"], flat.max(0))
    # the harder test touches fall outside the training range: had transform refitted the
    # scaler on them, their largest scaled value would be 1
    flat_te = (Fte - Fte[:, :1]).reshape(len(Fte), -1)
    span = np.where(flat.max(0) > flat.min(0), flat.max(0) - flat.min(0), 1.0)
    assert ((flat_te - flat.min(0)) / span).max() > 1.5
    # transforming test trials leaves the fitted statistics unchanged
    info = enc.maps_["a0@3mm"].info
    np.testing.assert_array_equal(info["data_min"], fitted["data_min"])
    np.testing.assert_array_equal(info["data_max"], fitted["data_max"])


def test_lengths_truncate_pad_and_resample():
    rng = np.random.default_rng(3)
    trials = cyskin_trials(rng, n=8, lengths=[100, 98, 103, 99])
    enc = PairPCA().fit(trials)
    assert enc.maps_["a0@3mm"].n_frames == 98
    assert enc.maps_["a0@3mm"].matrix.shape == (98 * 7, 2)
    short = cyskin_trials(
        rng, n=2, lengths=[90]
    )  # shorter than any training trial: last frame held
    assert enc.transform(short).X_for("a0@3mm").shape == (2, 2)
    assert PairPCA(length="resample").fit(trials).maps_["a0@3mm"].n_frames == 99
    assert PairPCA(length=50).fit(trials).maps_["a0@3mm"].n_frames == 50


def test_one_pca_per_pair_and_baseline_option():
    rng = np.random.default_rng(4)
    trials = cyskin_trials(rng, n=10, pairs=(("a0", "0mm"), ("a1", "5mm")))
    tab = PairPCA().fit_transform(trials)
    assert tab.pairs == ["a0@0mm", "a1@5mm"]
    frames = np.stack([trial_frames(t) for t in trials if t.pair == "a1@5mm"])
    ref, _, _ = svd_pca(frames, frames)
    same_up_to_sign(tab.X_for("a1@5mm"), ref)
    # without the baseline the per-touch offsets enter the encoding
    raw = PairPCA(baseline="none").fit_transform(trials).X_for("a1@5mm")
    assert not np.allclose(np.abs(raw), np.abs(tab.X_for("a1@5mm")))


def test_unfitted_and_bad_inputs():
    with pytest.raises(NotFittedError, match="not fitted"):
        PairPCA().transform(cyskin_trials(np.random.default_rng(0), n=4))
    with pytest.raises(InputError, match="components"):
        PairPCA(n_components=20).fit(cyskin_trials(np.random.default_rng(0), n=4))
    rng = np.random.default_rng(5)
    enc = PairPCA().fit(cyskin_trials(rng, n=6))
    with pytest.raises(InputError, match="not among the pairs"):
        enc.transform(cyskin_trials(rng, n=4, pairs=(("a9", "0mm"),)))


def test_real_scimeca_27_pairs_match_svd_and_round_trip(scimeca_trials, tmp_path):
    enc = PairPCA()
    tab = enc.fit_transform(scimeca_trials)
    assert len(tab) == 2160 and len(tab.pairs) == 27
    assert all(tab.n_features(p) == 2 for p in tab.pairs)
    pair = "a4@3mm"
    frames = np.stack([trial_frames(t) for t in scimeca_trials if t.pair == pair])
    assert frames.shape == (80, 4, 7)
    ref, _, s = svd_pca(frames, frames)
    same_up_to_sign(tab.X_for(pair), ref, atol=1e-8)
    evr = enc.maps_[pair].info["explained_variance_ratio"]
    np.testing.assert_allclose(evr, (s**2 / np.sum(s**2))[:2], rtol=1e-9)
    # saved with the table, the encoder encodes new trials exactly the same way
    path = write_table(tab, tmp_path / "s.features.parquet")
    again = encoder_from_dict(read_table(path).encoder)
    subset = scimeca_trials[::7]
    np.testing.assert_allclose(
        again.transform(subset).X, enc.transform(subset).X, rtol=1e-12, atol=1e-12
    )


def test_cli_encode_pca_and_using(tmp_path):
    rng = np.random.default_rng(6)
    trials = cyskin_trials(rng, n=12, pairs=(("a0", "0mm"), ("a1", "3mm")))
    write_session(tmp_path / "s.mcap", trials)
    write_session(tmp_path / "new.mcap", cyskin_trials(rng, n=4, pairs=(("a1", "3mm"),)))
    runner = CliRunner()
    out = tmp_path / "s.features.parquet"
    res = runner.invoke(
        cli,
        ["encode", "pca", str(tmp_path / "s.mcap"), "-o", str(out), "--components", "2", "--json"],
    )
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["trials"] == 24 and [p["pair"] for p in summary["pairs"]] == ["a0@0mm", "a1@3mm"]
    assert all(0 < p["explained_var"] <= 1 for p in summary["pairs"])
    tab = read_table(out)
    np.testing.assert_allclose(tab.X, PairPCA().fit_transform(trials).X, atol=1e-9)
    new = tmp_path / "new.features.csv"
    res = runner.invoke(
        cli, ["encode", "pca", str(tmp_path / "new.mcap"), "-o", str(new), "--using", str(out)]
    )
    assert res.exit_code == 0, res.output
    from tacticli.store import read_trials

    expected = encoder_from_dict(tab.encoder).transform(read_trials(tmp_path / "new.mcap")).X
    np.testing.assert_allclose(read_table(new).X, expected, rtol=1e-12)
    res = runner.invoke(cli, ["encode", "pca", str(tmp_path / "none.mcap"), "-o", str(new)])
    assert res.exit_code != 0 and "none.mcap" in res.output


def test_matches_numpy_svd_on_the_simulated_cyskin_rig():
    from tacticli.sim.cyskin import simulate_cyskin, sinusoid_grid

    trials = list(simulate_cyskin(movements=list(sinusoid_grid())[:1], repeats=3, seed=1))
    tab = PairPCA().fit_transform(trials)
    assert len(tab.pairs) == 3  # one movement under the 0, 3 and 5 mm filters
    for pair in tab.pairs:
        frames = np.stack([trial_frames(t) for t in trials if t.pair == pair])
        assert frames.shape == (24, 100, 7)  # 8 objects x 3 touches of 2 s at 50 Hz
        ref, _, _ = svd_pca(frames, frames)
        same_up_to_sign(tab.X_for(pair), ref, atol=1e-8)


def test_pca_is_scikit_learns_min_max_then_pca_with_its_signs(scimeca_trials):
    """The numpy fit equals scikit-learn's MinMaxScaler + PCA(svd_solver="full") (the encoder
    no longer imports scikit-learn): components with scikit-learn's signs, explained variance,
    scaling statistics, on every real Scimeca pair and on data with a constant column."""
    from sklearn.decomposition import PCA
    from sklearn.preprocessing import MinMaxScaler

    rng = np.random.default_rng(7)
    sim = rng.normal(size=(9, 3, 7)) * [1, 10, 1e3, 1, 1, 1, 1]
    sim[:, :, 4] = 5.0  # a taxel that never moves: its span is 0, its scale stays 1
    cases = [("sim", cyskin_trials_from(sim), 3), ("scimeca", scimeca_trials, 2)]
    for name, trials, k in cases:
        enc = PairPCA(n_components=k).fit(trials)
        for pair, m in enc.maps_.items():
            frames = [trial_frames(t) for t in trials if t.pair == pair]
            X = np.stack(frames)
            X = (X - X[:, :1]).reshape(len(X), -1)
            scaler = MinMaxScaler().fit(X)
            pca = PCA(n_components=k, svd_solver="full").fit(scaler.transform(X))
            Z = pca.transform(scaler.transform(X))
            np.testing.assert_allclose(m.apply(X), Z, atol=1e-10, err_msg=f"{name} {pair}")
            np.testing.assert_allclose(
                m.info["explained_variance_ratio"], pca.explained_variance_ratio_, rtol=1e-10
            )
            assert m.info["data_min"] == scaler.data_min_.tolist()
            assert m.info["data_max"] == scaler.data_max_.tolist()


def test_pca_refuses_values_that_are_not_finite():
    frames = np.random.default_rng(3).normal(size=(6, 3, 7))
    frames[2, 1, 3] = np.nan
    with pytest.raises(InputError, match=r"pair a0@3mm: .*not finite"):
        PairPCA().fit(cyskin_trials_from(frames))


def test_encoders_keep_scikit_learns_parameter_contract_without_importing_it():
    from sklearn.base import clone

    from tacticli.encode import BioTacFeatures, PairStandardizer

    for enc in (
        PairPCA(n_components=3, baseline="none"),
        PairStandardizer(length=5),
        BioTacFeatures(electrodes=(7, 8)),
    ):
        params = enc.get_params()
        assert list(params) == sorted(params)
        twin = clone(enc)
        assert type(twin) is type(enc) and twin.get_params() == params and twin is not enc
    assert repr(PairPCA(n_components=3)) == "PairPCA(n_components=3)"
    assert PairPCA().set_params(n_components=4).n_components == 4
    with pytest.raises(InputError, match="no parameter 'components'"):
        PairPCA().set_params(components=4)
    code = (
        "import sys, numpy as np\n"
        "from tacticli.encode import PairPCA\n"
        "from tacticli.records import Morphology, Movement, Stream, Trial\n"
        "t = np.arange(3, dtype=np.int64) * 20_000_000\n"
        "rng = np.random.default_rng(0)\n"
        "trials = [Trial(trial_id=f't{i}', sensor='cyskin', object='o', movement=Movement('a0'),"
        " morphology=Morphology('0mm'),"
        " streams={'cyskin/0': Stream(t, {'taxels': rng.normal(size=(3, 7))})})"
        " for i in range(5)]\n"
        "PairPCA().fit_transform(trials)\n"
        "print(sorted(m for m in ('sklearn', 'scipy', 'pandas') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"
