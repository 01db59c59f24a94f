"""Replays pinned on hand-made tables whose answers can be worked out by hand, and on the real
scimeca2020 data (imported, PCA-encoded) with a few seeds."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats

from tacticli.beliefs import PairBeliefs
from tacticli.errors import InputError
from tacticli.evaluate import best_pair_accuracy
from tacticli.features import FeatureTable
from tacticli.replay import (
    coopt_run,
    identify_run,
    mean_interval,
    prepare_coopt,
    prepare_identify,
    ratio_interval,
    replay_coopt,
    replay_identify,
    spawn_seeds,
)


def table(
    rows: list[tuple[str, str, str, float | list[float]]],
    labels: dict[str, str] | None = None,
    durations: dict[str, float] | None = None,
) -> FeatureTable:
    """rows: (object, movement, session, features); labels: object -> class of task 'kind'."""
    X = np.array([np.atleast_1d(np.asarray(r[3], float)) for r in rows])
    lab = {"kind": [labels[r[0]] for r in rows]} if labels else {}
    return FeatureTable(
        trial_id=[f"t{i}" for i in range(len(rows))],
        object=[r[0] for r in rows],
        movement=[r[1] for r in rows],
        morphology=["none"] * len(rows),
        X=X,
        labels=lab,
        session=[r[2] for r in rows],
        duration_s=None if durations is None else [durations[r[1]] for r in rows],
    )


# ------------------------------------------------------------------------------ co-optimisation
LABELS = {"a1": "A", "a2": "A", "b1": "B", "b2": "B"}


def coopt_table(
    n: int = 4, seed: int = 0, pairs: tuple[str, ...] = ("bad", "good")
) -> FeatureTable:
    """4 objects in 2 classes; ``good`` separates them by 10 units, every other pair not at all."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in pairs:
        for o, c in LABELS.items():
            for _ in range(n):
                centre = (0.0 if c == "A" else 10.0) if p == "good" else 0.0
                rows.append((o, p, "0", centre + rng.normal()))
    return table(rows, LABELS)


def test_bayes_picks_the_separating_pair_first():
    data = prepare_coopt(coopt_table(), "kind")
    assert data.best_pairs == ["good@none"]
    assert data.full_accuracy[data.pairs.index("good@none")] == 1.0
    for s in spawn_seeds(3, 5):
        run = coopt_run(data, "bayes", s, iterations=1)
        assert run.chosen == ("good@none",)
        assert run.found_best_at == 1
        assert run.accuracy[0] == 1.0


def test_systematic_sorted_sweep_cycles_and_skips_exhausted_pairs():
    data = prepare_coopt(coopt_table(n=3, pairs=("p0", "p1", "p2")), "kind")
    assert data.max_iterations == 3 * 2  # 3 trials per object: the initial one + 2 draws per pair
    run = coopt_run(data, "systematic", spawn_seeds(0, 1)[0], sweep="sorted")
    assert run.chosen == ("p0@none", "p1@none", "p2@none") * 2
    shuffled = coopt_run(data, "systematic", spawn_seeds(0, 1)[0], sweep="shuffled")
    first = shuffled.chosen[:3]
    assert sorted(first) == sorted(data.pairs) and shuffled.chosen[3:] == first


def test_systematic_skips_a_pair_once_it_is_exhausted():
    t = coopt_table(n=3, pairs=("p0", "p1"))
    keep = ~(
        (t.movement == "p0") & (t.trial_id == t.trial_id[np.flatnonzero(t.movement == "p0")[0]])
    )
    data = prepare_coopt(t.subset(keep), "kind")  # object a1 has only 2 trials of p0
    run = coopt_run(data, "systematic", spawn_seeds(0, 1)[0], sweep="sorted")
    assert run.chosen == ("p0@none", "p1@none", "p1@none")


@pytest.mark.parametrize("policy", ["bayes", "systematic", "random", "infogain"])
def test_draws_are_without_replacement_and_exhaust_the_table(policy):
    t = coopt_table(n=4, pairs=("p0", "p1", "good"))
    data = prepare_coopt(t, "kind", covariance="full")
    run = coopt_run(data, policy, spawn_seeds(1, 1)[0], n_info_samples=16)
    assert run.iterations == data.max_iterations == 9
    used = np.concatenate([run.initial_rows.ravel(), run.drawn.ravel()])
    assert sorted(used.tolist()) == list(range(len(t)))  # every recorded trial exactly once
    for it, p in enumerate(
        run.chosen
    ):  # each iteration adds one trial of every object, of the chosen pair
        rows = run.drawn[it]
        assert set(data.pair[rows]) == {data.pairs.index(p)}
        assert sorted(data.obj[rows]) == list(range(len(data.objects)))
    with pytest.raises(InputError, match="exhausted"):
        replay_coopt(data, policies=["bayes"], n_seeds=1, iterations=data.max_iterations + 1)


def test_kept_beliefs_are_the_class_means_of_the_gathered_trials():
    t = coopt_table(n=3, pairs=("p0", "good"))
    data = prepare_coopt(t, "kind", covariance="full")
    run = coopt_run(data, "random", spawn_seeds(2, 1)[0], keep_beliefs=True)
    assert [b["pair"] for b in run.beliefs] == list(run.chosen)
    last = {b["pair"]: b for b in run.beliefs}  # every pair exhausted: all its trials gathered
    for p, b in last.items():
        rows = t.pair == p
        for k, c in enumerate(data.classes):
            np.testing.assert_allclose(
                b["means"][k], t.X[rows & (t.labels["kind"] == c)].mean(axis=0)
            )
            # PairBeliefs' reg x the feature's pooled within-class variance
            groups = [t.X[rows & (t.labels["kind"] == c)] for c in data.classes]
            ss = sum(((g - g.mean(axis=0)) ** 2).sum() for g in groups)
            ridge = 1e-6 * ss / (rows.sum() - len(groups))
            cov = np.cov(t.X[rows & (t.labels["kind"] == c)].T) + ridge
            np.testing.assert_allclose(np.ravel(b["covariances"][k]), cov, rtol=1e-12)
    assert coopt_run(data, "random", spawn_seeds(2, 1)[0]).beliefs is None


def test_accuracy_of_an_exhausted_pair_is_the_full_data_best_pair_accuracy():
    rng = np.random.default_rng(5)
    rows = []
    for p, o in itertools.product(("p0", "p1", "p2"), LABELS):
        shift = {"p0": 1.0, "p1": 2.5, "p2": 0.3}[p] * (LABELS[o] == "B")
        rows += [(o, p, "0", [shift + rng.normal(), rng.normal()]) for _ in range(4)]
    t = table(rows, LABELS)
    ev = {s.pair: s.accuracy for s in best_pair_accuracy(t, "kind", covariance="full").scores}
    data = prepare_coopt(t, "kind", covariance="full")
    run = coopt_run(data, "systematic", spawn_seeds(0, 1)[0], sweep="sorted")
    last = {p: a for p, a in zip(run.chosen, run.accuracy, strict=True)}
    assert last == pytest.approx(ev, abs=1e-12)
    assert data.best_pairs == ["p1@none"]


def test_held_out_accuracy_matches_a_brute_force_leave_objects_out_loop():
    t = coopt_table(n=4, pairs=("p0", "good"), seed=2)
    data = prepare_coopt(t, "kind", covariance="full")
    run = coopt_run(data, "systematic", spawn_seeds(4, 1)[0], iterations=4, sweep="sorted")
    assert run.chosen == ("good@none", "p0@none") * 2
    # after iteration 4, p0 holds its initial row + 2 draws per object
    p0 = data.pairs.index("p0@none")
    gathered = np.concatenate([run.initial_rows[p0], run.drawn[1], run.drawn[3]])
    accs = []
    for ha, hb in itertools.product(("a1", "a2"), ("b1", "b2")):
        train = gathered[~np.isin(t.object[gathered], [ha, hb])]
        b = PairBeliefs(classes=["A", "B"]).fit(t.X[train], t.labels["kind"][train], "p0@none")
        test = np.flatnonzero((t.movement == "p0") & np.isin(t.object, [ha, hb]))
        accs.append(np.mean(b.predict(t.X[test], "p0@none") == t.labels["kind"][test]))
    assert run.accuracy[3] == pytest.approx(np.mean(accs), abs=1e-12)


def test_incremental_updates_give_the_same_replay_as_refitting():
    data = prepare_coopt(coopt_table(n=5, pairs=("p0", "p1", "good")), "kind", covariance="full")
    s = spawn_seeds(9, 1)[0]
    a = coopt_run(data, "bayes", s)
    b = coopt_run(data, "bayes", s, incremental=False)
    assert a.chosen == b.chosen
    np.testing.assert_allclose(a.accuracy, b.accuracy, atol=1e-12)


def test_biased_benefit_makes_bayes_revisit_other_pairs():
    data = prepare_coopt(coopt_table(n=6, pairs=("p0", "p1", "good")), "kind")
    run = coopt_run(data, "bayes", spawn_seeds(0, 1)[0])
    assert set(run.chosen) == set(data.pairs)  # eq. 10 discounts a pair each time it is sampled


def test_same_seed_same_draws_for_every_policy_and_summary_statistics():
    data = prepare_coopt(coopt_table(n=4, pairs=("p0", "p1", "p2", "good")), "kind")
    res = replay_coopt(data, policies=["bayes", "systematic", "random"], n_seeds=6, iterations=6)
    by = {(r.policy, r.seed): r for r in res.runs}
    for i in range(6):  # common random numbers: the initial belief is the same trials
        assert (by[("bayes", i)].initial_rows == by[("random", i)].initial_rows).all()
    rows = {r["policy"]: r for r in res.summary}
    sys_found = np.array([by[("systematic", i)].found_best_at or 7 for i in range(6)], float)
    bay_found = np.array([by[("bayes", i)].found_best_at or 7 for i in range(6)], float)
    assert rows["systematic"]["found_best"] == pytest.approx(sys_found.mean())
    assert rows["bayes"]["found_best"] == pytest.approx(1.0)  # the separating pair, at once
    ratio = next(
        q for q in res.ratios if q["ratio"] == "systematic/bayes" and q["metric"] == "found_best"
    )
    assert ratio["value"] == pytest.approx(sys_found.mean() / bay_found.mean())
    assert ratio["lo"] <= ratio["value"] <= ratio["hi"]
    again = replay_coopt(data, policies=["random"], n_seeds=6, iterations=6)  # same seeds, alone
    assert [r.chosen for r in again.runs] == [r.chosen for r in res.runs_of("random")]


def test_intervals_are_scipy_percentile_bootstraps():
    v = np.arange(20.0) ** 1.5
    m, lo, hi = mean_interval(v)
    ref = stats.bootstrap(
        (v,), np.mean, method="percentile", rng=np.random.default_rng(0)
    ).confidence_interval
    assert (m, lo, hi) == pytest.approx((v.mean(), ref.low, ref.high))
    assert mean_interval([3.0, 3.0]) == (3.0, 3.0, 3.0)
    r, lo, hi = ratio_interval(v + 10, v + 5)
    assert r == pytest.approx((v + 10).mean() / (v + 5).mean()) and lo < r < hi


def test_coopt_input_errors_name_the_field():
    t = coopt_table()
    with pytest.raises(InputError, match="nope"):
        prepare_coopt(t, "nope")
    no_b2 = t.subset(~((t.object == "b2") & (t.movement == "good")))
    with pytest.raises(InputError, match="no trial of object 'b2'"):
        prepare_coopt(no_b2, "kind")
    one = t.subset(t.object != "b2")
    with pytest.raises(InputError, match="at least 2 objects per class"):
        prepare_coopt(one, "kind")
    with pytest.raises(InputError, match="policy"):
        replay_coopt(t, "kind", policies=["greedy"], n_seeds=1)


# ------------------------------------------------------------------------------ identification
def xu_like(test_a: float = 1.5, test_b: float = 2.5, n_test: int = 12) -> FeatureTable:
    """Two objects, movement ``m1`` informative, ``m2`` useless.

    Memory (session 1) under m1: A = {-1, 1}, B = {3, 5}: means 0 and 4, both variance 2, so a
    trial at x has log-likelihood ratio log p_A/p_B = ((x-4)² - x²)/4 = 4 - 2x: at 1.5 it is 1.
    Under m2 both objects are {-1, 1}. Sessions 2 and 3 repeat A at ``test_a`` and B at ``test_b``.
    """
    rows = [
        ("A", "m1", "1", -1.0),
        ("A", "m1", "1", 1.0),
        ("B", "m1", "1", 3.0),
        ("B", "m1", "1", 5.0),
    ]
    rows += [(o, "m2", "1", v) for o in "AB" for v in (-1.0, 1.0)]
    for s in ("2", "3"):
        rows += [("A", "m1", s, test_a)] * n_test + [("B", "m1", s, test_b)] * n_test
        rows += [(o, "m2", s, v) for o in "AB" for v in (-1.0, 1.0) * (n_test // 2)]
    return table(rows, durations={"m1": 4.0, "m2": 15.0})


def run_xu(t: FeatureTable, policy: str = "bayes", **kw):
    data = prepare_identify(t, sessions=["1", "2", "3"], covariance="full")
    opts = {"train_session": "1", "test_session": "3", "n_train": 2, "test_presentations": 2}
    return data, identify_run(data, policy, spawn_seeds(0, 1)[0], **{**opts, **kw})


def test_threshold_stop_after_exactly_the_worked_out_number_of_movements():
    # posterior after k trials at log LR 1: e^k / (1 + e^k) >= 0.98  <=>  k >= ln 49 = 3.89
    k = math.ceil(math.log(0.98 / 0.02))
    assert k == 4
    _, run = run_xu(xu_like())
    for p in run.of("trained", "test"):
        assert p.movements == ("m1",) * k and p.correct and p.confident
        assert p.max_posterior == pytest.approx(math.exp(k) / (1 + math.exp(k)), rel=1e-5)
        assert p.seconds == 4.0 * k
    # a lower threshold: e^k/(1+e^k) >= 0.9 needs k >= ln 9 = 2.2 -> 3
    _, run = run_xu(xu_like(), threshold=0.9)
    assert {len(p.movements) for p in run.presentations} == {3}


def test_budget_stops_without_a_confident_claim():
    _, run = run_xu(xu_like(), budget=2)
    for p in run.presentations:
        assert len(p.movements) == 2 and not p.confident and p.correct


def test_fixed_order_alternates_and_random_differs():
    _, run = run_xu(xu_like(), policy="fixed")
    for p in run.presentations:  # m2 adds nothing: k = 4 informative movements take 7 steps
        assert p.movements == ("m1", "m2", "m1", "m2", "m1", "m2", "m1")
    _, rnd = run_xu(xu_like(), policy="random", budget=100)
    assert all(p.movements.count("m1") == 4 and p.movements[-1] == "m1" for p in rnd.presentations)
    assert any(p.movements.count("m2") != 3 for p in rnd.presentations)


def test_per_second_and_infogain_pick_the_informative_movement():
    for policy in ("per_second", "infogain"):
        _, run = run_xu(xu_like(), policy=policy)
        assert all(p.movements == ("m1",) * 4 for p in run.presentations)


def test_correction_adds_only_the_chosen_movements_trials():
    _, run = run_xu(xu_like(), correct_session="2", correct_presentations=3)
    corr = run.of("corrected", "correct")
    assert len(corr) == 6 and all(set(p.movements) == {"m1"} for p in corr)
    assert corr[0].movements == ("m1",) * 4  # later ones need fewer: memory sharpens as it learns
    mem = run.memory["corrected"]
    made = [sum(len(p.movements) for p in corr if p.object == o) for o in "AB"]
    assert mem["counts"]["m1"] == [2 + made[0], 2 + made[1]]
    assert mem["counts"]["m2"] == [2, 2]  # never chosen: nothing joins memory
    assert run.memory["uncorrected"]["counts"]["m1"] == [2, 2]
    # learn only from wrong answers: every answer is right here, so nothing joins
    _, run = run_xu(xu_like(), correct_session="2", correct_presentations=3, learn="wrong")
    assert run.memory["corrected"]["counts"]["m1"] == [2, 2]


def test_correction_fixes_a_drifted_object_and_forgetting_weights_old_memory():
    # in sessions 2 and 3, B has drifted past A (x = -3: log LR +10 per trial -> claims A at once)
    t = xu_like(test_b=-3.0)
    _, run = run_xu(
        t, correct_session="2", correct_presentations=3, learn="wrong", test_presentations=3
    )
    before = [p for p in run.of("uncorrected", "test") if p.truth == "B"]
    after = [p for p in run.of("corrected", "test") if p.truth == "B"]
    assert not any(p.correct for p in before) and all(
        p.confident for p in before
    )  # wrong claims >= 98 %
    assert all(len(p.movements) == 1 for p in before)
    assert all(p.correct for p in after)
    wrong = [p for p in run.of("corrected", "correct") if not p.correct]
    assert wrong and all(p.truth == "B" for p in wrong)
    _, forget = run_xu(
        t, correct_session="2", correct_presentations=1, half_life=1.0, learn="wrong"
    )
    assert forget.memory["corrected"]["weights"]["m2"] == [1.0, 1.0]  # 2 trials at weight 0.5


def test_replay_identify_summary_and_confusion():
    t = xu_like(test_b=-3.0)
    res = replay_identify(
        t,
        policies=["bayes", "fixed"],
        n_seeds=3,
        train_session="1",
        correct_session="2",
        test_session="3",
        n_train=2,
        test_presentations=2,
        correct_presentations=3,
    )
    rows = {(r["policy"], r["arm"]): r for r in res.summary}
    unc, cor = rows[("bayes", "uncorrected")], rows[("bayes", "corrected")]
    assert unc["accuracy"] == 0.5 and cor["accuracy"] == 1.0
    # 3 seeds x 2 presentations of each object, pooled; rows: truth, columns: claim
    assert unc["confusion"] == [[6, 0], [6, 0]] and cor["confusion"] == [[6, 0], [0, 6]]
    assert unc["wrong_confident"] == 6 and unc["wrong_confident_rate"] == 0.5
    assert rows[("fixed", "corrected")]["movements"] > cor["movements"]
    assert res.as_dict()["runs"][0]["phases"]["corrected/test"]["accuracy"] == 1.0


def test_identify_input_errors():
    t = xu_like()
    with pytest.raises(InputError, match="session '9'"):
        prepare_identify(t, sessions=["1", "9"])
    with pytest.raises(InputError, match="duration_s"):
        no_dur = FeatureTable(
            trial_id=t.trial_id,
            object=t.object,
            movement=t.movement,
            morphology=t.morphology,
            X=t.X,
            session=t.session,
        )
        run_xu(no_dur, policy="per_second")
    with pytest.raises(InputError, match="policy"):
        run_xu(t, policy="greedy")


# ------------------------------------------------------------------------------ real data
@pytest.fixture(scope="session")
def scimeca_table(datasets, tmp_path_factory):
    """scimeca2020 experiment_1 through the CLI: import scimeca -> encode pca."""
    from click.testing import CliRunner

    from tacticli.cli.main import cli
    from tacticli.features import read_table

    d = tmp_path_factory.mktemp("scimeca")
    r = CliRunner()
    res = r.invoke(
        cli,
        [
            "import",
            "scimeca",
            str(datasets / "scimeca2020" / "experiment_1"),
            "-o",
            str(d / "exp1.mcap"),
        ],
    )
    assert res.exit_code == 0, res.output
    res = r.invoke(
        cli, ["encode", "pca", str(d / "exp1.mcap"), "-o", str(d / "exp1.features.parquet")]
    )
    assert res.exit_code == 0, res.output
    return read_table(d / "exp1.features.parquet")


@pytest.mark.parametrize(
    ("task", "tolerance"), [("geometry", 0.02), ("texture", 0.0), ("stiffness", 0.0)]
)
def test_real_scimeca_bayes_finds_the_best_pair_before_systematic(scimeca_table, task, tolerance):
    # geometry: 7 pairs lie within 2 points of the best (two tied at 98.75 %); which of them is
    # best is decided by single trials, so the exact best is no target for any policy
    res = replay_coopt(
        scimeca_table,
        task,
        policies=["bayes", "systematic"],
        n_seeds=4,
        iterations=20,
        tolerance=tolerance,
        covariance="full",  # the paper's model: one full Gaussian per class in PCA-2D
    )
    ev = best_pair_accuracy(scimeca_table, task, covariance=res.data.covariance)
    assert set(res.data.best_pairs) == {
        s.pair for s in ev.scores if s.accuracy >= ev.best.accuracy - tolerance - 1e-9
    }
    assert ev.best.pair in res.data.best_pairs
    rows = {r["policy"]: r for r in res.summary}
    assert rows["bayes"]["found_best"] < rows["systematic"]["found_best"]
    assert len(res.data.pairs) == 27 and len(res.data.combos) == 16


@pytest.mark.parametrize(
    ("covariance", "policies"), [("auto", ("bayes", "systematic", "random")), ("full", ("bayes",))]
)
def test_trajectories_replay_the_stepwise_cooptimiser_to_the_bit(
    scimeca_table, covariance, policies
):
    """replay coopt reads accuracies and B̂ from per-pair trajectories computed level by level
    for all pairs at once; run in lockstep with a Cooptimiser that updates its own beliefs one
    iteration at a time, every choice, ranking (B̂, B, U, n, confusion), accuracy and the final
    accuracies are the same numbers."""
    from tacticli.replay.common import streams
    from tacticli.replay.coopt import coopt_trajectories, recorded_test
    from tacticli.replay.cooptimiser import Cooptimiser, coopt_draw_order
    from tacticli.replay.trajectories import ReplayedCooptimiser

    data = prepare_coopt(scimeca_table, "texture", covariance=covariance)
    seed = spawn_seeds(3, 1)[0]
    perm = coopt_draw_order(data.rows, streams(seed, 2)[0])
    traj = coopt_trajectories(data, perm)  # shared by the policies, as replay_coopt does
    P, n = len(data.pairs), len(data.objects)
    args = (data.pairs, data.classes, data.object_class, data.combos)
    depth = [min(len(r) for r in rp) for rp in data.rows]
    init = data.X[[perm[p][o][0] for p in range(P) for o in range(n)]].reshape(P, n, -1)
    for policy in policies:
        kw = dict(policy=policy, covariance=data.covariance, density=data.density, depth=depth)
        step = Cooptimiser(*args, rng=streams(seed, 2)[1], test=recorded_test(data), **kw)
        repl = ReplayedCooptimiser(*args, rng=streams(seed, 2)[1], trajectories=traj, **kw)
        np.testing.assert_array_equal(repl.start(init), step.start(init))
        while (p := step.choose()) is not None:
            assert repl.choose() == p
            for a, b in zip(repl.ranking or [], step.ranking or [], strict=True):
                assert (a.pair, a.b_hat, a.b_biased, a.u, a.n) == (
                    b.pair,
                    b.b_hat,
                    b.b_biased,
                    b.u,
                    b.n,
                )
                np.testing.assert_array_equal(a.confusion, b.confusion)
            X = data.X[[perm[p][o][step.used[p]] for o in range(n)]]
            assert repl.observe(p, X) == step.observe(p, X)
        assert repl.choose() is None and len(step.chosen) == sum(depth) - P
        for a, b in zip(repl.final(), step.final(), strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.fixture(scope="session")
def biotac_table():
    """The simulated BioTac rig (ten Xu objects, 3 days of drift), encoded like ``encode biotac``
    (in memory: ``acquire sim biotac`` and ``encode biotac`` have their own end-to-end tests)."""
    from tacticli.encode import BioTacFeatures
    from tacticli.sim.biotac import simulate_biotac

    return BioTacFeatures().fit_transform(list(simulate_biotac(trials=4, sessions=3, seed=0)))


def test_simulated_biotac_correction_pays_and_bayes_needs_fewer_movements(biotac_table):
    t = biotac_table
    days = sorted(set(t.session.tolist()))
    assert len(days) == 3 and len(t.objects) == 10
    res = replay_identify(
        t,
        policies=["bayes", "random", "fixed"],
        n_seeds=2,
        train_session=days[0],
        correct_session=days[1],
        test_session=days[2],
        density="student",
        correct_presentations=3,
        test_presentations=5,
        n_train=4,
    )
    rows = {(r["policy"], r["arm"]): r for r in res.summary}
    bayes = rows[("bayes", "corrected")]
    assert bayes["accuracy"] >= 0.97
    assert bayes["accuracy"] > rows[("bayes", "uncorrected")]["accuracy"]
    assert bayes["movements"] < rows[("random", "corrected")]["movements"]
    assert bayes["movements"] < rows[("fixed", "corrected")]["movements"]
