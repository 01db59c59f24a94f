"""Edges of tacticli.evaluate that mutation testing found unpinned (issue 19 part 6;
``bash tests/mutation.sh tacticli/evaluate.py``): k-fold with a non-Gaussian density against a
loop, k-fold on trials for a labelled task, what the encoding line says, capped combination
counts, the field names of the JSON scores, a user's encoder with scikit-learn's contract only,
unlabelled trials, a pair with no training trial, the notes on a table's encoder and the field
every input error names."""

from __future__ import annotations

import dataclasses
import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from tacticli.beliefs import PairBeliefs
from tacticli.encode import PairPCA
from tacticli.encode.base import trial_frames
from tacticli.errors import InputError
from tacticli.evaluate import (
    PairScore,
    assign_kfold,
    best_pair_accuracy,
    class_objects,
    held_out_combinations,
    kfold_accuracy,
    n_combinations,
)
from tacticli.features import FeatureTable
from tests.encode.conftest import cyskin_trials
from tests.test_evaluate import brute_force, synthetic_table


def test_kfold_with_student_beliefs_equals_a_loop_over_folds():
    tab = synthetic_table(np.random.default_rng(3), per_object=8)
    ev = kfold_accuracy(tab, "stiffness", folds=4, seed=1, density="student", covariance="full")
    y = np.asarray(tab.y_for("stiffness"), object)
    fold = assign_kfold(tab.pair, y, 4, 1, "stiffness")
    gauss = kfold_accuracy(tab, "stiffness", folds=4, seed=1, covariance="full")
    for s in ev.scores:
        m = tab.rows(s.pair)
        X, yy, fo = tab.X_for(s.pair), y[m], fold[m]
        accs = []
        for f in range(4):
            b = PairBeliefs(density="student", classes=["hard", "soft"])
            b.fit(X[fo != f], yy[fo != f], s.pair)
            pred = np.asarray(b.classes_)[b.predict_proba(X[fo == f], s.pair).argmax(1)]
            accs.append(float(np.mean(pred == yy[fo == f])))
        np.testing.assert_allclose(s.per_combination, accs, atol=1e-12)
    # the density reaches the beliefs: Student-t posteriors are not the Gaussian ones
    by = {s.pair: s for s in gauss.scores}
    assert any(s.calibration != by[s.pair].calibration for s in ev.scores)


def test_kfold_on_trials_reads_the_task_labels_and_names_the_encoder():
    trials = cyskin_trials(np.random.default_rng(0), n=20)
    ev = kfold_accuracy(trials, "texture", folds=5, encoder=PairPCA(n_components=2))
    assert ev.classes == ("rough", "smooth")
    assert ev.encoding == "pca fit inside each fold on its training trials"
    tab = synthetic_table(np.random.default_rng(1), per_object=6)
    assert kfold_accuracy(tab, "stiffness", folds=3).encoding == "table"
    enc = dataclasses.replace(tab, encoder={"kind": "lda", "params": {}})
    assert kfold_accuracy(enc, "stiffness", folds=3).encoding == "table (lda)"


def test_combination_counts_are_capped_by_max_combinations():
    tab = synthetic_table(np.random.default_rng(1), per_object=2)
    y = tab.y_for("stiffness")
    per_class = [sorted(set(tab.object[y == c])) for c in sorted(set(y))]
    total = len(list(itertools.product(*per_class)))  # 3 soft x 3 hard objects
    assert n_combinations(tab, "stiffness") == total == 9
    assert n_combinations(tab, "stiffness", 4) == 4
    assert n_combinations(tab, "stiffness", 100) == total
    assert n_combinations(tab, "stiffness", 4.0) == 4


def test_pair_scores_serialise_every_field_under_its_name():
    s = PairScore("a@b", 0.75, 0.1, 12.0, 48.0, (0.5, 1.0), {"n_claims": 3})
    want = {f.name: getattr(s, f.name) for f in dataclasses.fields(s)}
    assert s.as_dict() == {**want, "per_combination": [0.5, 1.0], "calibration": {"n_claims": 3}}
    bare = dataclasses.replace(s, calibration=None).as_dict()
    assert "calibration" not in bare and bare["std"] == 0.1 and bare["n_train"] == 48.0


def test_an_evaluation_serialises_its_fields_and_what_follows_from_them():
    tab = synthetic_table(np.random.default_rng(2), per_object=4)
    for ev in (
        best_pair_accuracy(tab, "stiffness", max_combinations=4, rng=np.random.default_rng(0)),
        kfold_accuracy(tab, "stiffness", folds=3),
    ):
        d = ev.as_dict()
        for f in dataclasses.fields(ev):
            if f.name in ("scores", "combinations", "objects", "classes", "notes"):
                continue
            if f.name in ("folds", "threshold") and not ev.folds:
                assert f.name not in d
                continue
            assert d[f.name] == getattr(ev, f.name), f.name
        assert d["classes"] == list(ev.classes) and d["notes"] == list(ev.notes)
        assert d["objects"] == {k: list(v) for k, v in ev.objects.items()}
        assert d["combinations"] == [list(c) for c in ev.combinations]
        assert d["n_combinations"] == len(ev.combinations)
        accs = {s.pair: s.accuracy for s in ev.scores}
        assert d["best_pair"] == max(accs, key=accs.get) and d["best_accuracy"] == max(
            accs.values()
        )
        assert d["mean_accuracy"] == np.mean(list(accs.values())) and d["chance"] == 0.5
        assert d["pairs"] == [s.as_dict() for s in ev.scores]


def test_label_problems_name_the_task():
    with pytest.raises(InputError, match=r"^stiffness: object 'a' has trials labelled both"):
        class_objects(["a", "a", "b", "c"], ["soft", "hard", "soft", "hard"], "stiffness")
    with pytest.raises(InputError, match=r"^stiffness: task 'stiffness' needs at least 2 classes"):
        class_objects(["a", "b"], ["soft", "soft"], "stiffness")
    with pytest.raises(InputError, match=r"^stiffness: class 'hard' of task 'stiffness' has one"):
        class_objects(["a", "b", "c"], ["soft", "soft", "hard"], "stiffness")


def test_held_out_scores_carry_their_spread_and_the_table_encoder():
    tab = synthetic_table(np.random.default_rng(4), per_object=4)
    enc = dataclasses.replace(tab, encoder={"kind": "lda", "params": {}})
    ev = best_pair_accuracy(enc, "stiffness")
    assert ev.encoding == "table (lda)"
    for s in ev.scores:
        assert s.std == float(np.std(s.per_combination)) and len(s.per_combination) == 9
    with pytest.raises(InputError, match=r"^encoder: a features table is already encoded"):
        best_pair_accuracy(tab, "stiffness", encoder=PairPCA(n_components=2))


class TaxelMeans:
    """A user's encoder with scikit-learn's contract only (no ``kind``, no ``prepare``): taxels
    0 and 1 averaged over the touch."""

    def get_params(self, deep: bool = True) -> dict:
        return {}

    def set_params(self, **params) -> TaxelMeans:
        return self

    def fit(self, trials) -> TaxelMeans:
        self.n_fit_ = len(trials)
        return self

    def transform(self, trials) -> SimpleNamespace:
        assert hasattr(self, "n_fit_"), "transform before fit"
        return SimpleNamespace(X=np.array([trial_frames(t)[:, :2].mean(0) for t in trials]))


def test_an_encoder_without_kind_or_prepare_gets_lists_of_trials_per_split():
    trials = cyskin_trials(
        np.random.default_rng(5), n=16, frames=20, pairs=(("a0", "0mm"), ("a1", "3mm"))
    )
    ev = best_pair_accuracy(trials, "texture", encoder=TaxelMeans(), covariance="full")
    assert ev.encoding == "TaxelMeans fit inside each split on its training trials"
    assert ev.encoding_saw_test is False
    table = FeatureTable(
        trial_id=[t.trial_id for t in trials],
        object=[t.object for t in trials],
        movement=[t.movement.id for t in trials],
        morphology=[t.morphology.id for t in trials],
        X=np.array([trial_frames(t)[:, :2].mean(0) for t in trials]),
        labels={"texture": [t.labels["texture"] for t in trials]},
    )
    by = {s.pair: s for s in ev.scores}
    assert sorted(by) == ["a0@0mm", "a1@3mm"]
    for pair, s in by.items():
        np.testing.assert_allclose(s.per_combination, brute_force(table, "texture", pair))
    kf = kfold_accuracy(trials, "texture", folds=4, encoder=TaxelMeans())
    assert kf.encoding == "TaxelMeans fit inside each fold on its training trials"


def _unlabelled(trials, task):
    return [
        dataclasses.replace(
            t, trial_id=f"{t.trial_id}-u", labels={k: v for k, v in t.labels.items() if k != task}
        )
        for t in trials
    ]


def test_trials_without_the_task_label_take_no_part():
    trials = cyskin_trials(np.random.default_rng(6), n=16, frames=20)
    more = trials + _unlabelled(trials[:6], "texture")  # of objects that have labelled trials
    for run in (
        lambda d: best_pair_accuracy(d, "texture", encoder=PairPCA(n_components=2)),
        lambda d: kfold_accuracy(d, "texture", folds=4, encoder=PairPCA(n_components=2)),
    ):
        want, got = run(trials), run(more)
        assert got.classes == want.classes == ("rough", "smooth")
        assert got.objects == want.objects
        for a, b in zip(got.scores, want.scores, strict=True):
            assert (a.pair, a.per_combination, a.n_test, a.n_train) == (
                b.pair,
                b.per_combination,
                b.n_test,
                b.n_train,
            )


def _with_rows(tab: FeatureTable, pair: str, objects: dict[str, str], n: int) -> FeatureTable:
    """``tab`` plus ``n`` rows of movement ``pair`` for each object (object -> class)."""
    rng = np.random.default_rng(0)
    extra = [(o, c) for o, c in objects.items() for _ in range(n)]
    return FeatureTable(
        trial_id=[*tab.trial_id, *(f"x{i}" for i in range(len(extra)))],
        object=[*tab.object, *(o for o, _ in extra)],
        movement=[*tab.movement, *([pair] * len(extra))],
        morphology=[*tab.morphology, *(["none"] * len(extra))],
        X=np.vstack([tab.X, rng.normal(size=(len(extra), 2))]),
        labels={"stiffness": [*tab.y_for("stiffness"), *(c for _, c in extra)]},
    )


def test_a_pair_unseen_in_training_gets_uniform_posteriors_and_no_claim():
    # 'rare' was only touched on s0: held out, it has no training trial, so its held-out trials
    # get the uniform posterior (1/2, 1/2) and no class
    tab = _with_rows(
        synthetic_table(np.random.default_rng(7), per_object=4), "rare", {"s0": "soft"}, 5
    )
    ev = best_pair_accuracy(tab, "stiffness")
    (rare,) = [s for s in ev.scores if s.pair == "rare@none"]
    assert rare.per_combination == (0.0, 0.0, 0.0)  # the 3 combinations holding s0 out
    assert rare.n_test == 5 and rare.n_train == 0
    cal = rare.calibration
    assert cal["n"] == 15 and cal["accuracy"] == 0.0 and cal["claims"] == 0
    # by hand: Brier (1/2)^2 + (1/2)^2 = 1/2; ECE |0 - 1/2| = 1/2
    assert cal["brier"] == pytest.approx(0.5) and cal["ece"] == pytest.approx(0.5)


def test_the_notes_say_what_the_tables_encoder_saw():
    tab = synthetic_table(np.random.default_rng(8), per_object=4)
    ids = tab.trial_id.tolist()
    leak = (
        "the table's lda encoding was fit on all trials, held-out ones included (re-encode "
        "inside each split: give trials and an encoder)"
    )
    supervised = "the lda encoding was supervised by 'stiffness': test labels leaked"
    unknown = "the table carries no encoder: whether its encoding saw the test trials is unknown"
    cases = [
        (
            {"kind": "lda", "params": {"task": "stiffness"}, "fit_trial_ids": ids},
            True,
            [leak, supervised],
        ),
        ({"kind": "lda", "params": {"task": "texture"}, "fit_trial_ids": ids}, True, [leak]),
        (
            {"kind": "lda", "params": {"task": "stiffness"}, "fit_trial_ids": ids[:1]},
            True,
            [leak, supervised],
        ),
        ({"kind": "lda", "params": {"task": "stiffness"}, "fit_trial_ids": ["other"]}, False, []),
        ({"kind": "lda", "params": {"task": "stiffness"}}, False, []),
        ({"kind": "biotac", "fit_trial_ids": ids}, False, []),
        (None, None, [unknown]),
    ]
    known = (
        "k-fold over trials: every object is in training and test folds alike (this measures "
        "new trials of known objects, not new objects)"
    )
    for encoder, saw, notes in cases:
        t = dataclasses.replace(tab, encoder=encoder)
        ev = best_pair_accuracy(t, "stiffness", max_combinations=1, rng=np.random.default_rng(0))
        assert (ev.encoding_saw_test, list(ev.notes)) == (saw, notes), encoder
        kf = kfold_accuracy(t, "stiffness", folds=2)
        assert (kf.encoding_saw_test, list(kf.notes)) == (saw, [*notes, known]), encoder


def test_the_evaluation_keeps_the_task_and_the_model_it_used():
    tab = synthetic_table(np.random.default_rng(9), per_object=4)
    for ev in (
        best_pair_accuracy(tab, "stiffness", covariance="diag", density="student"),
        kfold_accuracy(tab, "stiffness", folds=2, covariance="diag", density="student"),
    ):
        assert (ev.task, ev.covariance, ev.density) == ("stiffness", "diag", "student")
        assert ev.as_dict()["task"] == "stiffness"


def test_input_errors_name_their_field():
    trials = cyskin_trials(np.random.default_rng(0), n=8, frames=20)
    tab = synthetic_table(np.random.default_rng(1), per_object=2)
    cases = [
        (lambda: best_pair_accuracy(trials, "texture"), r"^encoder: trials need an encoder"),
        (lambda: kfold_accuracy(trials, "texture"), r"^encoder: trials need an encoder"),
        (
            lambda: kfold_accuracy(tab, "stiffness", encoder=PairPCA()),
            r"^encoder: a features table is already encoded: give trials to re-encode per fold$",
        ),
        (
            lambda: best_pair_accuracy([], "texture", encoder=PairPCA()),
            r"^no trials to evaluate$",
        ),
        (
            lambda: kfold_accuracy([], "texture", encoder=PairPCA()),
            r"^no trials to evaluate$",
        ),
        (
            lambda: best_pair_accuracy(trials, "colour", encoder=PairPCA()),
            r"^colour: no trial has a label for task 'colour'$",
        ),
        (
            lambda: kfold_accuracy(trials, "colour", encoder=PairPCA()),
            r"^colour: no trial has a label for task 'colour'$",
        ),
        (
            lambda: kfold_accuracy(tab, "stiffness", folds=7),
            r"^folds: class 'hard' of task 'stiffness' has 6 trial\(s\) of pair good@none; 7 "
            r"folds need at least 7 \(use fewer folds\)$",
        ),
        (
            lambda: held_out_combinations({"a": ["a1", "a2"], "b": ["b1", "b2"]}, 2),
            r"^max_combinations: drawing a subset of combinations needs a numpy Generator",
        ),
        (
            lambda: n_combinations(tab.subset(tab.y_for("stiffness") == "soft"), "stiffness"),
            r"^stiffness: task 'stiffness' needs at least 2 classes, found \['soft'\]$",
        ),
        (
            lambda: n_combinations(_unlabelled(trials, "texture"), "texture"),
            r"^texture: task 'texture' needs at least 2 classes, found \[\]$",
        ),
    ]
    for call, message in cases:
        with pytest.raises(InputError, match=message):
            call()
    assert n_combinations(trials, "texture") == 4  # o0, o1 rough; o2, o3 smooth
    assert n_combinations(trials, "texture", 3) == 3
    with pytest.raises(ValueError, match="zip"):  # objects and labels of different lengths
        class_objects(["a", "b", "c"], ["soft", "hard"], "stiffness")


def _diagonal_gaussian_accuracy(X, y, train, test) -> float:
    """Uniform prior, one diagonal Gaussian per class (ddof=1 variances), by scipy."""
    from scipy.stats import norm

    classes = sorted(set(y[train]))
    ll = [
        norm(X[train & (y == c)].mean(0), X[train & (y == c)].std(0, ddof=1)).logpdf(X[test]).sum(1)
        for c in classes
    ]
    return float(np.mean(np.array(classes)[np.argmax(ll, axis=0)] == y[test]))


def test_the_covariance_asked_for_is_the_one_fitted():
    tab = synthetic_table(np.random.default_rng(10), per_object=5)
    y = np.asarray(tab.y_for("stiffness"), object)
    ev = best_pair_accuracy(tab, "stiffness", covariance="diag")
    full = best_pair_accuracy(tab, "stiffness", covariance="full")
    kf = kfold_accuracy(tab, "stiffness", folds=5, seed=3, covariance="diag")
    kfull = kfold_accuracy(tab, "stiffness", folds=5, seed=3, covariance="full")
    fold = assign_kfold(tab.pair, y, 5, 3, "stiffness")
    differs = 0
    for p in ("good@none", "poor@none"):
        m = tab.pair == p
        X, yy, obj, fo = tab.X[m], y[m], tab.object[m], fold[m]
        want = [
            _diagonal_gaussian_accuracy(X, yy, ~np.isin(obj, c), np.isin(obj, c))
            for c in ev.combinations
        ]
        got = {s.pair: s for s in ev.scores}[p].per_combination
        np.testing.assert_allclose(got, want)
        want = [_diagonal_gaussian_accuracy(X, yy, fo != f, fo == f) for f in range(5)]
        np.testing.assert_allclose({s.pair: s for s in kf.scores}[p].per_combination, want)
        differs += {s.pair: s for s in full.scores}[p].per_combination != tuple(got)
        differs += {s.pair: s.per_combination for s in kfull.scores}[p] != tuple(want)
    assert differs  # full covariances would not pass


def test_every_combination_is_used_up_to_the_cap():
    tab = synthetic_table(np.random.default_rng(11), per_object=2)
    combos, total = held_out_combinations({"a": ["a1", "a2"], "b": ["b1", "b2"]}, 4)  # no rng
    assert total == 4 and combos == [("a1", "b1"), ("a1", "b2"), ("a2", "b1"), ("a2", "b2")]
    ev = best_pair_accuracy(tab, "stiffness", max_combinations=4, rng=np.random.default_rng(1))
    assert len(ev.combinations) == 4 == len(ev.best.per_combination)
    assert ev.n_combinations_total == 9 and len(set(ev.combinations)) == 4
    assert ev.encoding == "table" and ev.encoding_saw_test is None


def test_the_object_task_by_folds_adds_no_known_objects_note():
    tab = synthetic_table(np.random.default_rng(12), per_object=3)
    unknown = "the table carries no encoder: whether its encoding saw the test trials is unknown"
    assert kfold_accuracy(tab, "object", folds=3).notes == (unknown,)


def test_best_pair_with_student_beliefs_equals_a_loop_over_combinations():
    # the Student-t density itself is checked against the NIW predictive in test_beliefs.py
    tab = synthetic_table(np.random.default_rng(13), per_object=4)
    y = np.asarray(tab.y_for("stiffness"), object)
    ev = best_pair_accuracy(tab, "stiffness", density="student", covariance="full")
    gauss = best_pair_accuracy(tab, "stiffness", covariance="full")
    for s in ev.scores:
        m = tab.pair == s.pair
        X, yy, obj = tab.X[m], y[m], tab.object[m]
        accs = []
        for combo in ev.combinations:
            test = np.isin(obj, combo)
            b = PairBeliefs(density="student", classes=["hard", "soft"])
            b.fit(X[~test], yy[~test], s.pair)
            pred = np.asarray(b.classes_)[b.predict_proba(X[test], s.pair).argmax(1)]
            accs.append(float(np.mean(pred == yy[test])))
        np.testing.assert_allclose(s.per_combination, accs, atol=1e-12)
    by = {s.pair: s for s in gauss.scores}
    assert any(s.calibration != by[s.pair].calibration for s in ev.scores)


def test_unlabelled_trials_anywhere_are_skipped():
    labels = ["", "soft", "", "soft", "hard", "", "hard"]
    objects = ["u", "a", "v", "b", "c", "a", "d"]
    assert class_objects(objects, labels, "t") == {"hard": ("c", "d"), "soft": ("a", "b")}


class TaxelMeansOnce(TaxelMeans):
    """As TaxelMeans, with ``prepare``: an encoder that learns nothing gives its features once
    (as BioTacFeatures does), and the splits share them."""

    def prepare(self, trials) -> FeatureTable:
        return _taxel_table(trials)


def _taxel_table(trials) -> FeatureTable:
    return FeatureTable(
        trial_id=[t.trial_id for t in trials],
        object=[t.object for t in trials],
        movement=[t.movement.id for t in trials],
        morphology=[t.morphology.id for t in trials],
        X=np.array([trial_frames(t)[:, :2].mean(0) for t in trials]),
        labels={"texture": [t.labels["texture"] for t in trials]},
    )


def test_an_encoder_that_learns_nothing_is_applied_once_for_every_split():
    from tests.test_evaluate_kfold import brute_force as kfold_brute_force

    trials = cyskin_trials(
        np.random.default_rng(14), n=16, frames=20, pairs=(("a0", "0mm"), ("a1", "3mm"))
    )
    table = _taxel_table(trials)
    ev = best_pair_accuracy(trials, "texture", encoder=TaxelMeansOnce(), covariance="full")
    kf = kfold_accuracy(trials, "texture", folds=4, encoder=TaxelMeansOnce(), covariance="full")
    once = "TaxelMeansOnce (learns nothing from the trials: computed once)"
    assert ev.encoding == kf.encoding == once
    fold = assign_kfold(table.pair, np.asarray(table.y_for("texture"), object), 4, 0, "texture")
    for pair in ("a0@0mm", "a1@3mm"):
        got = {s.pair: s.per_combination for s in ev.scores}[pair]
        np.testing.assert_allclose(got, brute_force(table, "texture", pair))
        got = {s.pair: s.per_combination for s in kf.scores}[pair]
        np.testing.assert_allclose(got, kfold_brute_force(table, "texture", pair, fold, 4)[0])


def test_more_input_errors_name_their_field():
    tab = synthetic_table(np.random.default_rng(15), per_object=3)
    soft = tab.subset(tab.y_for("stiffness") == "soft")
    cases = [
        (
            lambda: kfold_accuracy(tab, "stiffness", folds=1),
            r"^folds: expected at least 2 folds, got 1$",
        ),
        (
            lambda: kfold_accuracy(tab, "stiffness", threshold=0.0),
            r"^threshold: expected a threshold in \(0, 1\], got 0\.0$",
        ),
        (
            lambda: kfold_accuracy(tab, "stiffness", threshold=1.5),
            r"^threshold: expected a threshold in \(0, 1\], got 1\.5$",
        ),
        (
            lambda: kfold_accuracy(soft, "stiffness", folds=3),
            r"^stiffness: task 'stiffness' needs at least 2 classes, found \['soft'\]$",
        ),
    ]
    for call, message in cases:
        with pytest.raises(InputError, match=message):
            call()
    assert kfold_accuracy(tab, "stiffness", folds=3, threshold=1.0).threshold == 1.0


def test_best_pair_reports_the_threshold_its_calibration_used():
    tab = synthetic_table(np.random.default_rng(16), per_object=3)
    ev = best_pair_accuracy(tab, "stiffness")
    assert ev.threshold == 0.98 == ev.as_dict()["pairs"][0]["calibration"]["threshold"]
    assert all(s.calibration["threshold"] == ev.threshold for s in ev.scores)


def test_progress_counts_one_per_combination_or_fold_and_objects_keep_their_class():
    tab = synthetic_table(np.random.default_rng(17), per_object=3)
    calls: list[int] = []
    best_pair_accuracy(tab, "stiffness", progress=calls.append)
    assert calls == [1] * 9
    calls.clear()
    kf = kfold_accuracy(tab, "stiffness", folds=3, progress=calls.append)
    assert calls == [1, 1, 1]
    assert kf.objects == {"hard": ("h0", "h1", "h2"), "soft": ("s0", "s1", "s2")}


def test_unlabelled_rows_get_fold_minus_1_and_k_fold_defaults_to_5_folds():
    y = np.array(["a", "", "b", "a", "b", "", "a", "b"], dtype=object)
    fold = assign_kfold(np.full(8, "p@none", dtype=object), y, 2, 0, "t")
    assert fold[[1, 5]].tolist() == [-1, -1]
    assert sorted(fold[y == "a"].tolist()) == [0, 0, 1] and sorted(fold[y == "b"].tolist()) == [
        0,
        0,
        1,
    ]
    tab = synthetic_table(np.random.default_rng(18), per_object=5)
    assert kfold_accuracy(tab, "object").folds == 5


def test_trials_encoded_inside_each_split_never_saw_their_test_trials():
    trials = cyskin_trials(np.random.default_rng(19), n=8, frames=20)
    ev = best_pair_accuracy(trials, "texture", encoder=PairPCA(n_components=2))
    kf = kfold_accuracy(trials, "texture", folds=2, encoder=PairPCA(n_components=2))
    assert ev.encoding == "pca fit inside each split on its training trials"
    assert ev.encoding_saw_test is False and kf.encoding_saw_test is False
