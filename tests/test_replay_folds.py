"""One session is enough (issue 12 part 4): k-fold identification replays, and the calibration
metrics every summary reports."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.stats import binomtest

from tacticli.beliefs import PairBeliefs
from tacticli.cli.main import cli
from tacticli.errors import InputError
from tacticli.features import FeatureTable, write_table
from tacticli.replay import claim_calibration, replay_identify_folds
from tacticli.replay.folds import TEST, TRAIN, assign_folds, fold_data, pooled_identify


def one_session(n: int = 10, objects: int = 4, sep: float = 3.0, seed: int = 0) -> FeatureTable:
    """``objects`` objects x ``n`` trials under movements m1 (informative) and m2 (noise)."""
    rng = np.random.default_rng(seed)
    rows = []
    for o in range(objects):
        for m in ("m1", "m2"):
            for _ in range(n):
                centre = sep * o if m == "m1" else 0.0
                rows.append((f"o{o}", m, [centre + rng.normal(), rng.normal()]))
    return FeatureTable(
        trial_id=[f"t{i}" for i in range(len(rows))],
        object=[r[0] for r in rows],
        movement=[r[1] for r in rows],
        morphology=["none"] * len(rows),
        X=np.array([r[2] for r in rows]),
        session=["day1"] * len(rows),
        duration_s=[4.0 if r[1] == "m1" else 15.0 for r in rows],
    )


def test_folds_are_stratified_disjoint_and_fixed_by_the_seed():
    data = pooled_identify(one_session(n=11))
    fold = assign_folds(data, 5, seed=3)
    assert np.array_equal(fold, assign_folds(data, 5, seed=3))
    assert not np.array_equal(fold, assign_folds(data, 5, seed=4))
    for r in data.rows.values():  # 11 trials of every object and movement: 3, 2, 2, 2, 2
        assert sorted(np.bincount(fold[r], minlength=5).tolist()) == [2, 2, 2, 2, 3]
    for f in range(5):
        d = fold_data(data, fold, f)
        for (s, o, m), r in d.rows.items():
            other = d.rows[(TEST if s == TRAIN else TRAIN, o, m)]
            assert not set(r) & set(other)
            assert set(r) | set(other) == set(data.rows[("*", o, m)])
    with pytest.raises(InputError, match="5 folds need at least 5"):
        assign_folds(pooled_identify(one_session(n=4)), 5, 0)


def test_every_fold_uses_its_own_training_trials_only():
    t = one_session(n=10)
    res = replay_identify_folds(
        t, policies=["bayes"], n_seeds=2, folds=5, budget=1, threshold=1.0, covariance="full"
    )
    data = pooled_identify(t, covariance="full")
    fold = assign_folds(data, 5, seed=0)
    assert sorted({r.fold for r in res.runs}) == list(range(5))
    for run in res.runs:
        test = set(np.flatnonzero(fold == run.fold))
        drawn = [row for p in run.presentations for row in p.rows]
        assert set(drawn) <= test
        # 8 training trials of each object under each movement form the memory
        assert run.memory["trained"]["counts"]["m1"] == [8.0] * 4
        # each object presented as often as it has test trials under a movement (2)
        assert len(run.presentations) == 4 * 2
        # budget 1: the claim is the arg-max of beliefs fitted on the other folds' trials
        train = np.flatnonzero((fold != run.fold) & (fold >= 0))
        b = PairBeliefs(covariance="full", classes=list(data.classes))
        b.fit(
            data.X[train], data.y[train], np.asarray(data.movements, object)[data.movement[train]]
        )
        for p in run.presentations:
            (row,) = p.rows
            assert p.claim == b.predict(data.X[[row]], [data.movements[data.movement[row]]])[0]


def test_separable_objects_are_identified_and_noise_is_not():
    good = replay_identify_folds(one_session(sep=8.0), policies=["bayes"], n_seeds=2, folds=5)
    (row,) = good.summary
    assert row["accuracy"] == 1.0 and row["movements"] < 1.5 and row["seeds"] == 10
    noise = replay_identify_folds(
        one_session(sep=0.0), policies=["bayes"], n_seeds=2, folds=5, budget=2
    )
    assert noise.summary[0]["accuracy"] < 0.6  # chance is 0.25


@pytest.mark.parametrize(("k", "n"), [(0, 50), (3, 40), (17, 17), (5, 600)])
def test_wrong_claim_interval_is_exact_clopper_pearson(k, n):
    """One interval everywhere: claim_calibration's is beliefs.calibration's (exact)."""
    P = np.zeros((n, 2))
    P[:, 0] = 0.99
    P[:, 1] = 0.01
    y = np.array([1] * k + [0] * (n - k))  # k wrong claims of n
    cal = claim_calibration(P, y, threshold=0.98)
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    assert (cal["claims"], cal["wrong_claims"]) == (n, k)
    assert cal["wrong_claim_lo"] == pytest.approx(ci.low, abs=1e-12)
    assert cal["wrong_claim_hi"] == pytest.approx(ci.high, abs=1e-12)


def test_calibration_metrics_by_brute_force():
    rng = np.random.default_rng(0)
    P = rng.dirichlet(np.full(3, 0.3), size=200)
    y = rng.integers(0, 3, 200)
    cal = claim_calibration(P, y, threshold=0.9)
    claims = [i for i in range(200) if P[i].max() >= 0.9]
    wrong = [i for i in claims if P[i].argmax() != y[i]]
    assert (cal["claims"], cal["wrong_claims"]) == (len(claims), len(wrong))
    brier = np.mean([sum((P[i, k] - (k == y[i])) ** 2 for k in range(3)) for i in range(200)])
    assert cal["brier"] == pytest.approx(brier, abs=1e-12)
    ece = 0.0
    for b in range(10):
        lo, hi = b / 10, (b + 1) / 10
        m = [i for i in range(200) if (lo < P[i].max() <= hi) or (b == 0 and P[i].max() == 0)]
        if m:
            acc = np.mean([P[i].argmax() == y[i] for i in m])
            ece += len(m) / 200 * abs(acc - np.mean([P[i].max() for i in m]))
    assert cal["ece"] == pytest.approx(ece, abs=1e-12)


def test_cli_one_session_suggests_folds_and_folds_replay(tmp_path):
    path = tmp_path / "one.features.parquet"
    write_table(one_session(sep=8.0), path)
    r = CliRunner().invoke(cli, ["replay", "identify", str(path)])
    assert r.exit_code == 2 and "one session (day1)" in r.output and "--folds 5" in r.output
    r = CliRunner().invoke(
        cli, ["replay", "identify", str(path), "--folds", "5", "--train-session", "day1"]
    )
    assert r.exit_code == 2 and "not both" in r.output
    args = ["replay", "identify", str(path), "--folds", "5", "--seeds", "2", "--policy", "bayes"]
    r = CliRunner().invoke(cli, [*args, "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    (row,) = out["summary"]
    assert out["folds"] == 5 and row["accuracy"] == 1.0
    assert {"wrong_confident_lo", "wrong_confident_hi", "ece", "brier"} <= set(row)
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0 and "wrong >= 0.98 [95% CI]" in r.output and "5-fold" in r.output


def test_real_phac_hold_rich_features_by_five_folds(phac_features_rich):
    res = replay_identify_folds(phac_features_rich, policies=["bayes"], n_seeds=2, folds=5)
    (row,) = res.summary
    assert row["presentations"] == 2 * 60 and row["accuracy"] >= 0.9
    assert np.isfinite([row["ece"], row["brier"]]).all()


@pytest.fixture(scope="module")
def phac_features_rich(datasets):
    from tacticli.encode import BioTacFeatures
    from tacticli.importers.phac import read_phac

    trials = list(read_phac(datasets / "phac2-hold"))
    return BioTacFeatures(features="rich").fit_transform(trials)


def test_trials_refit_the_encoder_on_each_folds_training_trials(tmp_path):
    from tacticli.encode import PairPCA
    from tacticli.encode.base import rows_of
    from tacticli.store import write_session
    from tests.encode.conftest import cyskin_trials

    fits: list[set[str]] = []

    class Spy(PairPCA):
        def fit(self, data, y=None):
            fits.append(set(rows_of(data).trial_id))
            return super().fit(data, y)

    trials = cyskin_trials(np.random.default_rng(0), n=20)  # 4 objects x 5 trials, one pair
    res = replay_identify_folds(trials, policies=["bayes"], n_seeds=1, folds=5, encoder=Spy())
    every = {t.trial_id for t in trials}
    folds = fits[1:]  # the first fit only lays out the rows; its X is never used
    assert len(folds) == 5
    for run in res.runs:
        test = {trials[r].trial_id for p in run.presentations for r in p.rows}
        assert not test & folds[run.fold] and folds[run.fold] | test <= every
        assert len(folds[run.fold]) == 16  # 4 of each object's 5 trials
    assert res.summary[0]["accuracy"] > 0.9
    write_session(tmp_path / "c.mcap", trials)
    args = ["replay", "identify", str(tmp_path / "c.mcap"), "--policy", "bayes", "--seeds", "1"]
    r = CliRunner().invoke(cli, [*args, "--folds", "5", "--encoder", "pca", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["summary"][0]["accuracy"] > 0.9
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2 and "give --folds K and --encoder" in r.output


def test_a_presentation_never_counts_a_trial_twice():
    """10 trials, 5 folds: 2 test trials per object and movement. With a budget of 10 and a
    threshold never reached, the old draw reused them; now a presentation ends once it has used
    every test trial of the movements the policy asks for."""
    res = replay_identify_folds(
        one_session(sep=0.0), policies=["fixed"], n_seeds=1, folds=5, budget=10, threshold=1.0
    )
    for run in res.runs:
        for p in run.presentations:
            assert len(p.rows) == len(set(p.rows)) <= 4  # 2 movements x 2 test trials
