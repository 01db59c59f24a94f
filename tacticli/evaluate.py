"""Best-pair accuracy (DESIGN §6; Scimeca et al. 2020, Table I) and k-fold accuracy over trials.

Protocol, per task and per (movement, morphology) pair:

1. Every object belongs to one class of the task (objects whose trials lack the label are left
   out). A *held-out combination* picks one object of each class; all combinations are
   enumerated (8 objects in 2 classes of 4: 4 x 4 = 16), or ``max_combinations`` of them drawn
   without replacement with the given ``numpy.random.Generator``.
2. For each combination the pair's beliefs (:class:`tacticli.beliefs.PairBeliefs`, one Gaussian
   per class, uniform prior) are fit on the trials of the other objects and classify every trial
   of the held-out objects (the most probable class).
3. A pair's accuracy is the mean over combinations of the fraction of held-out trials classified
   correctly; the best pair has the highest accuracy (ties: the first by name); the mean is over
   pairs (Table I's "Avg. Test Acc.").

Encoding. With trials and an ``encoder`` (e.g. ``PairPCA()``), the encoder is cloned and fit on
each combination's training trials only, then applied to its held-out trials: the faithful
protocol (min-max scaling and components from training trials). With a features table the
encoding is whatever made the table; if its saved encoder was fit on trials that are held out
here, the result says so (``encoding_saw_test``): unsupervised, that is a mild optimism; for a
supervised encoder of the same task (LDA) the test labels leaked.

K-fold over trials (:func:`kfold_accuracy`; DESIGN §6 "One session"), for the task ``object``
(holding objects out is meaningless when the classes are the objects) or any task on request:

1. The trials of every (pair, class) are shuffled once with ``numpy.random.default_rng(seed)``
   and dealt round-robin to folds 0..K-1 (stratified by pair and class).
2. Fold f: beliefs (and, with trials, a clone of the encoder) are fitted on the other folds'
   trials and give every trial of fold f its posterior (uniform prior) and claim (the arg-max).
3. A pair's accuracy is the mean over folds; its calibration pools the K folds' posteriors: the
   wrong-claim rate of the claims at max posterior >= ``threshold`` with its 95 %
   Clopper-Pearson interval, the expected calibration error and the Brier score
   (:mod:`tacticli.replay.statistics`).
   For a task other than ``object`` every object is in training and test folds alike: this
   measures recognising new trials of known objects, not generalising to new objects.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from tacticli.beliefs import DEFAULT_COVARIANCE, PairBeliefs
from tacticli.errors import InputError
from tacticli.features import FeatureTable
from tacticli.records import Trial

PROTOCOL = (
    "best-pair accuracy (DESIGN §6, Scimeca Table I): per task and pair, train on all but one "
    "object of each class, test on the held-out objects' trials; every held-out combination "
    "(one object per class), accuracy averaged over combinations"
)


@dataclass(frozen=True)
class PairScore:
    """One pair's result: ``accuracy`` mean over combinations, ``std`` across them,
    ``n_test`` / ``n_train`` trials per combination (mean), ``per_combination`` accuracies,
    ``calibration`` of the held-out posteriors pooled over combinations
    (:func:`tacticli.beliefs.calibration.calibration_summary`)."""

    pair: str
    accuracy: float
    std: float
    n_test: float
    n_train: float
    per_combination: tuple[float, ...]
    calibration: Mapping[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        out = {
            "pair": self.pair,
            "accuracy": self.accuracy,
            "std": self.std,
            "n_test": self.n_test,
            "n_train": self.n_train,
            "per_combination": list(self.per_combination),
        }
        if self.calibration is not None:
            out["calibration"] = dict(self.calibration)
        return out


@dataclass(frozen=True)
class Evaluation:
    """Result for one task; ``scores`` best first."""

    task: str
    classes: tuple[str, ...]
    objects: Mapping[str, tuple[str, ...]]
    combinations: tuple[tuple[str, ...], ...]
    n_combinations_total: int
    scores: tuple[PairScore, ...]
    encoding: str
    encoding_saw_test: bool | None
    covariance: str
    density: str
    notes: tuple[str, ...] = field(default_factory=tuple)
    protocol: str = PROTOCOL
    folds: int | None = None
    threshold: float | None = None

    @property
    def best(self) -> PairScore:
        return self.scores[0]

    @property
    def mean_accuracy(self) -> float:
        return float(np.mean([s.accuracy for s in self.scores]))

    @property
    def chance(self) -> float:
        return 1.0 / len(self.classes)

    def as_dict(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "protocol": self.protocol,
            **({"folds": self.folds, "threshold": self.threshold} if self.folds else {}),
            "classes": list(self.classes),
            "objects": {k: list(v) for k, v in self.objects.items()},
            "n_combinations": len(self.combinations),
            "n_combinations_total": self.n_combinations_total,
            "combinations": [list(c) for c in self.combinations],
            "best_pair": self.best.pair,
            "best_accuracy": self.best.accuracy,
            "mean_accuracy": self.mean_accuracy,
            "chance": self.chance,
            "encoding": self.encoding,
            "encoding_saw_test": self.encoding_saw_test,
            "covariance": self.covariance,
            "density": self.density,
            "notes": list(self.notes),
            "pairs": [s.as_dict() for s in self.scores],
        }


def clone(estimator: Any) -> Any:
    """``sklearn.base.clone``, imported on first use: ``evaluate --help`` and the replay
    commands import this module, and scikit-learn costs them 1.5-2 s of CPU."""
    from sklearn.base import clone as sk_clone

    return sk_clone(estimator)


def class_objects(
    objects: Sequence[str], labels: Sequence[str], task: str
) -> dict[str, tuple[str, ...]]:
    """class -> its objects (sorted); every object must have one class."""
    seen: dict[str, str] = {}
    for o, y in zip(objects, labels, strict=True):
        if not y:
            continue
        if seen.setdefault(o, y) != y:
            raise InputError(
                f"object {o!r} has trials labelled both {seen[o]!r} and {y!r}", field=task
            )
    by_class: dict[str, list[str]] = {}
    for o, y in sorted(seen.items()):
        by_class.setdefault(y, []).append(o)
    if len(by_class) < 2:
        raise InputError(
            f"task {task!r} needs at least 2 classes, found {sorted(by_class)}", field=task
        )
    single = [c for c, objs in by_class.items() if len(objs) < 2]
    if single:
        raise InputError(
            f"class {single[0]!r} of task {task!r} has one object ({by_class[single[0]][0]}): "
            "holding one object per class out needs at least 2 objects per class",
            field=task,
        )
    return {c: tuple(v) for c, v in sorted(by_class.items())}


def held_out_combinations(
    by_class: Mapping[str, Sequence[str]],
    max_combinations: int | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[list[tuple[str, ...]], int]:
    """(chosen combinations, total): one object of each class, in class order."""
    allc = list(itertools.product(*(by_class[c] for c in sorted(by_class))))
    if max_combinations is None or max_combinations >= len(allc):
        return allc, len(allc)
    if rng is None:
        raise InputError(
            "drawing a subset of combinations needs a numpy Generator (seed)",
            field="max_combinations",
        )
    pick = np.sort(rng.choice(len(allc), size=int(max_combinations), replace=False))
    return [allc[i] for i in pick], len(allc)


def task_objects(data: FeatureTable | Sequence[Trial], task: str) -> dict[str, tuple[str, ...]]:
    """class -> objects of ``task`` in a table or in trials (see :func:`class_objects`)."""
    if isinstance(data, FeatureTable):
        return class_objects(data.object.tolist(), data.y_for(task).tolist(), task)
    return class_objects([t.object for t in data], [t.labels.get(task, "") for t in data], task)


def n_combinations(
    data: FeatureTable | Sequence[Trial], task: str, max_combinations: int | None = None
) -> int:
    """How many held-out combinations :func:`best_pair_accuracy` will evaluate."""
    total = int(np.prod([len(v) for v in task_objects(data, task).values()]))
    return total if max_combinations is None else min(total, int(max_combinations))


def _saw_test(table: FeatureTable, task: str) -> tuple[bool | None, list[str]]:
    enc = table.encoder
    if not enc:
        return None, [
            "the table carries no encoder: whether its encoding saw the test trials is unknown"
        ]
    if enc.get("kind") == "biotac":
        return False, []
    fit_ids = set(enc.get("fit_trial_ids", []))
    saw = bool(fit_ids & set(table.trial_id.tolist()))
    notes = []
    if saw:
        notes.append(
            f"the table's {enc.get('kind')} encoding was fit on all trials, held-out ones included "
            "(re-encode inside each split: give trials and an encoder)"
        )
        if enc.get("params", {}).get("task") == task:
            notes.append(
                f"the {enc.get('kind')} encoding was supervised by {task!r}: test labels leaked"
            )
    return saw, notes


def _calibration(held: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> dict[str, Any]:
    """Calibration of a pair's held-out posteriors, pooled over combinations."""
    from tacticli.beliefs.calibration import calibration_summary

    if not held:
        return calibration_summary([], [])
    post, truth, correct = (np.concatenate(v) for v in zip(*held, strict=True))
    return calibration_summary(post.max(axis=1), correct, posterior=post, truth=truth)


def _take(data: Any, idx: np.ndarray) -> Any:
    return data.take(idx) if hasattr(data, "take") else [data[i] for i in idx]


def best_pair_accuracy(
    data: FeatureTable | Sequence[Trial],
    task: str,
    *,
    encoder: Any | None = None,
    covariance: str = DEFAULT_COVARIANCE,
    density: str = "gaussian",
    max_combinations: int | None = None,
    rng: np.random.Generator | None = None,
    progress: Callable[[int], None] | None = None,
) -> Evaluation:
    """Evaluate every pair on ``task`` (module docstring). ``data`` is a FeatureTable, or trials
    with an ``encoder`` prototype (an unfitted scikit-learn-style encoder) to re-encode inside each
    split. ``progress(1)`` is called once per combination."""
    if isinstance(data, FeatureTable):
        if encoder is not None:
            raise InputError(
                "a features table is already encoded: give trials to re-encode per split",
                field="encoder",
            )
        table = data
        objects, pairs = table.object, table.pair
        y = table.y_for(task)
        saw, notes = _saw_test(table, task)
        encoding = f"table ({table.encoder.get('kind')})" if table.encoder else "table"
    else:
        trials = list(data)
        if encoder is None:
            raise InputError("trials need an encoder to be evaluated (e.g. pca)", field="encoder")
        if not trials:
            raise InputError("no trials to evaluate")
        objects = np.array([t.object for t in trials], dtype=object)
        pairs = np.array([t.pair for t in trials], dtype=object)
        y = np.array([t.labels.get(task, "") for t in trials], dtype=object)
        if not any(y):
            raise InputError(f"no trial has a label for task {task!r}", field=task)
        saw, notes = False, []
        kind = getattr(encoder, "kind", type(encoder).__name__)
        # frames (or, for an encoder that learns nothing, the features) are extracted once
        prepared = clone(encoder).prepare(trials) if hasattr(encoder, "prepare") else trials
        if isinstance(prepared, FeatureTable):
            table, encoding = prepared, f"{kind} (learns nothing from the trials: computed once)"
        else:
            table, encoding = None, f"{kind} fit inside each split on its training trials"
    by_class = class_objects(objects.tolist(), y.tolist(), task)
    classes = tuple(by_class)
    combos, total = held_out_combinations(by_class, max_combinations, rng)
    labelled = np.array([bool(v) for v in y])
    pair_names = sorted(set(pairs[labelled].tolist()))
    acc: dict[str, list[float]] = {p: [] for p in pair_names}
    n_test: dict[str, list[int]] = {p: [] for p in pair_names}
    n_train: dict[str, list[int]] = {p: [] for p in pair_names}
    held: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {p: [] for p in pair_names}
    # many small fits: single-threaded BLAS is faster (see tacticli.encode.base)
    with threadpool_limits(limits=1, user_api="blas"):
        for combo in combos:
            test = labelled & np.isin(objects, combo)
            train = labelled & ~np.isin(objects, combo)
            if table is not None:
                Xtr, Xte = table.X[train], table.X[test]
            else:
                enc = clone(encoder)
                tr = _take(prepared, np.flatnonzero(train))
                Xtr = enc.fit(tr).transform(tr).X
                Xte = enc.transform(_take(prepared, np.flatnonzero(test))).X
            beliefs = PairBeliefs(covariance=covariance, density=density, classes=list(classes))
            beliefs.fit(Xtr, y[train], pairs[train])
            ptest = pairs[test]
            known = np.isin(ptest, beliefs.pairs_)
            pred = np.full(len(ptest), "", dtype=object)
            post = np.full((len(ptest), len(classes)), 1.0 / len(classes))
            if known.any():
                post[known] = beliefs.predict_proba(Xte[known], ptest[known])
                pred[known] = beliefs.classes_[np.argmax(post[known], axis=1)]
            correct = pred == y[test]
            truth = np.searchsorted(beliefs.classes_, y[test].astype(str))
            for p in pair_names:
                m = ptest == p
                if m.any():
                    held[p].append((post[m], truth[m], correct[m]))
                    acc[p].append(float(correct[m].mean()))
                    n_test[p].append(int(m.sum()))
                    n_train[p].append(int(np.sum(pairs[train] == p)))
            if progress is not None:
                progress(1)
    scores = [
        PairScore(
            pair=p,
            accuracy=float(np.mean(acc[p])),
            std=float(np.std(acc[p])),
            n_test=float(np.mean(n_test[p])),
            n_train=float(np.mean(n_train[p])),
            per_combination=tuple(acc[p]),
            calibration=_calibration(held[p]),
        )
        for p in pair_names
        if acc[p]
    ]
    if not scores:
        raise InputError(f"no pair has held-out trials for task {task!r}", field=task)
    scores.sort(key=lambda s: (-s.accuracy, s.pair))
    return Evaluation(
        task=task,
        classes=classes,
        objects=by_class,
        combinations=tuple(combos),
        n_combinations_total=total,
        scores=tuple(scores),
        encoding=encoding,
        encoding_saw_test=saw,
        covariance=covariance,
        density=density,
        notes=tuple(notes),
        threshold=0.98,  # the claim threshold of the pairs' calibration
    )


KFOLD_PROTOCOL = (
    "k-fold over trials (DESIGN §6, one session): the trials of every pair and class dealt to K "
    "stratified folds; each fold's beliefs (and encoder) fitted on the other folds; accuracy "
    "averaged over folds, calibration pooled"
)


def assign_kfold(pairs: np.ndarray, y: np.ndarray, folds: int, seed: int, task: str) -> np.ndarray:
    """(N,) fold of every labelled row, -1 for unlabelled ones (module docstring)."""
    if folds < 2:
        raise InputError(f"expected at least 2 folds, got {folds}", field="folds")
    rng = np.random.default_rng(seed)
    fold = np.full(len(y), -1)
    labelled = np.array([bool(v) for v in y])
    for p in sorted(set(pairs[labelled].tolist())):
        for c in sorted(set(y[labelled & (pairs == p)].tolist())):
            r = np.flatnonzero(labelled & (pairs == p) & (y == c))
            if len(r) < folds:
                raise InputError(
                    f"class {c!r} of task {task!r} has {len(r)} trial(s) of pair {p}; {folds} "
                    f"folds need at least {folds} (use fewer folds)",
                    field="folds",
                )
            fold[rng.permutation(r)] = np.arange(len(r)) % folds
    return fold


def kfold_accuracy(
    data: FeatureTable | Sequence[Trial],
    task: str,
    *,
    folds: int = 5,
    encoder: Any | None = None,
    covariance: str = DEFAULT_COVARIANCE,
    density: str = "gaussian",
    seed: int = 0,
    threshold: float = 0.98,
    progress: Callable[[int], None] | None = None,
) -> Evaluation:
    """Every pair on ``task`` by stratified k-fold over trials (module docstring). ``data`` and
    ``encoder`` as in :func:`best_pair_accuracy`; ``progress(1)`` once per fold."""
    # the statistics live with the replays' (replay imports this module: import here)
    from tacticli.replay.statistics import claim_calibration

    if not 0.0 < threshold <= 1.0:
        raise InputError(f"expected a threshold in (0, 1], got {threshold}", field="threshold")
    if isinstance(data, FeatureTable):
        if encoder is not None:
            raise InputError(
                "a features table is already encoded: give trials to re-encode per fold",
                field="encoder",
            )
        table, prepared = data, None
        objects, pairs, y = table.object, table.pair, np.asarray(table.y_for(task), dtype=object)
        saw, notes = _saw_test(table, task)
        encoding = f"table ({table.encoder.get('kind')})" if table.encoder else "table"
    else:
        trials = list(data)
        if encoder is None:
            raise InputError("trials need an encoder to be evaluated (e.g. pca)", field="encoder")
        if not trials:
            raise InputError("no trials to evaluate")
        objects = np.array([t.object for t in trials], dtype=object)
        pairs = np.array([t.pair for t in trials], dtype=object)
        y = np.array(
            [t.object if task == "object" else t.labels.get(task, "") for t in trials],
            dtype=object,
        )
        saw, notes = False, []
        kind = getattr(encoder, "kind", type(encoder).__name__)
        prepared = clone(encoder).prepare(trials) if hasattr(encoder, "prepare") else trials
        if isinstance(prepared, FeatureTable):
            table, prepared = prepared, None
            encoding = f"{kind} (learns nothing from the trials: computed once)"
        else:
            table, encoding = None, f"{kind} fit inside each fold on its training trials"
    if not any(y):
        raise InputError(f"no trial has a label for task {task!r}", field=task)
    fold = assign_kfold(pairs, y, folds, seed, task)
    labelled = fold >= 0
    classes = tuple(sorted(set(y[labelled].tolist())))
    if len(classes) < 2:
        raise InputError(
            f"task {task!r} needs at least 2 classes, found {list(classes)}", field=task
        )
    ci = {c: i for i, c in enumerate(classes)}
    pair_names = sorted(set(pairs[labelled].tolist()))
    post = np.zeros((len(y), len(classes)))
    n_train: dict[str, list[int]] = {p: [] for p in pair_names}
    with threadpool_limits(limits=1, user_api="blas"):
        for f in range(folds):
            train, test = labelled & (fold != f), fold == f
            if table is not None:
                Xtr, Xte = table.X[train], table.X[test]
            else:
                enc = clone(encoder)
                tr = _take(prepared, np.flatnonzero(train))
                Xtr = enc.fit(tr).transform(tr).X
                Xte = enc.transform(_take(prepared, np.flatnonzero(test))).X
            beliefs = PairBeliefs(covariance=covariance, density=density, classes=list(classes))
            beliefs.fit(Xtr, y[train], pairs[train])
            idx = np.flatnonzero(test)
            order = [list(beliefs.classes_).index(c) for c in classes]
            for p in pair_names:
                m = pairs[idx] == p
                post[idx[m]] = beliefs.predict_proba(Xte[m], p)[:, order]
                n_train[p].append(int(np.sum(pairs[train] == p)))
            if progress is not None:
                progress(1)
    truth = np.array([ci.get(v, -1) for v in y])
    scores = []
    for p in pair_names:
        rows = np.flatnonzero(labelled & (pairs == p))
        correct = post[rows].argmax(axis=1) == truth[rows]
        per = [float(correct[fold[rows] == f].mean()) for f in range(folds)]
        scores.append(
            PairScore(
                pair=p,
                accuracy=float(np.mean(per)),
                std=float(np.std(per)),
                n_test=len(rows) / folds,
                n_train=float(np.mean(n_train[p])),
                per_combination=tuple(per),
                calibration=claim_calibration(post[rows], truth[rows], threshold),
            )
        )
    scores.sort(key=lambda s: (-s.accuracy, s.pair))
    by_class: dict[str, list[str]] = {}
    for o, c in sorted(set(zip(objects[labelled].tolist(), y[labelled].tolist(), strict=True))):
        by_class.setdefault(c, []).append(o)
    if task != "object":
        notes = [
            *notes,
            "k-fold over trials: every object is in training and test folds alike (this "
            "measures new trials of known objects, not new objects)",
        ]
    return Evaluation(
        task=task,
        classes=classes,
        objects={c: tuple(v) for c, v in by_class.items()},
        combinations=(),
        n_combinations_total=0,
        scores=tuple(scores),
        encoding=encoding,
        encoding_saw_test=saw,
        covariance=covariance,
        density=density,
        notes=tuple(notes),
        protocol=KFOLD_PROTOCOL,
        folds=folds,
        threshold=threshold,
    )
