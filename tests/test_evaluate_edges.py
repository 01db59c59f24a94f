"""Edges of tacticli.evaluate that mutation testing found unpinned (issue 19 part 6;
``bash tests/mutation.sh tacticli/evaluate.py``): k-fold with a non-Gaussian density against a
loop, k-fold on trials for a labelled task, what the encoding line says, capped combination
counts, and the field names of the JSON scores."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from tacticli.beliefs import PairBeliefs
from tacticli.encode import PairPCA
from tacticli.errors import InputError
from tacticli.evaluate import (
    PairScore,
    assign_kfold,
    best_pair_accuracy,
    class_objects,
    kfold_accuracy,
    n_combinations,
)
from tests.encode.conftest import cyskin_trials
from tests.test_evaluate import synthetic_table


def test_kfold_with_student_beliefs_equals_a_loop_over_folds():
    tab = synthetic_table(np.random.default_rng(3), per_object=8)
    ev = kfold_accuracy(tab, "stiffness", folds=4, seed=1, density="student")
    y = np.asarray(tab.y_for("stiffness"), object)
    fold = assign_kfold(tab.pair, y, 4, 1, "stiffness")
    gauss = kfold_accuracy(tab, "stiffness", folds=4, seed=1)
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
