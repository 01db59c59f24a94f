"""Identification replays when a dataset has one session: stratified k-fold over trials
(DESIGN §6, "One session"). Pure: a :class:`~tacticli.features.FeatureTable` and seeds in,
records out.

Protocol, ``K`` folds:

- The trials of every (object, movement) are shuffled once with ``numpy.random.default_rng(seed)``
  and dealt round-robin to folds 0..K-1, so each fold holds ``n // K`` or ``n // K + 1`` trials of
  every object under every movement (stratified by object and movement). Sessions are pooled.
- Fold ``f``: the memory is the other folds' trials of every object and movement (all of them, or
  ``n_train`` drawn at random), fitted afresh; the validation presents each object
  ``test_presentations`` times (default: its fewest test trials under a movement) and draws its
  trials from fold ``f`` only, exactly as :func:`tacticli.replay.identify.identify_run` does with
  a test session (a pool per object and movement, reshuffled once used up, counted as
  ``reused``), except that a presentation never uses a trial twice: it ends when the policy asks
  for a movement whose test trials of the object it has all used (with 2 test trials per fold,
  reusing them counted the same evidence again and again: at 0.98 on phac2-hold 19.5 % of the
  claims were wrong, against none without reuse). No learning: the supervised correction needs
  a later session.
- Every fold runs every policy over the same ``n_seeds`` seeds (run ``i`` of every fold and policy
  uses child ``i`` of ``SeedSequence(seed)``). The summary pools the K x ``n_seeds`` runs of a
  policy: accuracy, movements and seconds as means over runs with 95 % bootstrap intervals; the
  confusion matrix and the calibration (wrong-claim rate at the threshold with its Clopper-Pearson
  interval, ECE, Brier score) over all presentations.

Encoding. With a features table the encoding is fixed: BioTac features learn nothing from the
trials and are sound; an encoder fitted on all trials has seen the test folds (PCA mildly; an LDA
of the same task leaks the labels). With trials and an unfitted ``encoder`` the encoder is cloned
and fitted on each fold's training trials only, then encodes every trial for that fold's replays
(frames are extracted once; an encoder that learns nothing, BioTac's, is applied once).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from tacticli.choices import DEFAULT_COVARIANCE
from tacticli.errors import InputError
from tacticli.features import FeatureTable
from tacticli.records import Trial
from tacticli.replay.common import Runner, sequential, spawn_seeds
from tacticli.replay.identify import (
    IDENTIFY_POLICIES,
    IdentifyData,
    IdentifyResult,
    IdentifyRun,
    identify_run,
    prepare_identify,
    summarize_identify,
)

TRAIN, TEST = "train-folds", "test-fold"


def pooled_identify(
    table: FeatureTable,
    *,
    task: str | None = None,
    covariance: str = DEFAULT_COVARIANCE,
    density: str = "gaussian",
) -> IdentifyData:
    """``table`` indexed for identification with every session pooled: ``rows[("*", o, m)]``."""
    data = prepare_identify(table, sessions=(), task=task, covariance=covariance, density=density)
    rows = {}
    for o, name in enumerate(data.objects):
        for m, mov in enumerate(data.movements):
            r = np.flatnonzero((data.obj == o) & (data.movement == m))
            if r.size == 0:
                raise InputError(
                    f"object {name!r} has no trial under movement {mov!r}",
                    path=table.source or None,
                    field="movement",
                )
            rows[("*", o, m)] = r
    return replace(data, rows=rows, sessions=("*",))


def assign_folds(data: IdentifyData, folds: int, seed: int) -> np.ndarray:
    """(N,) fold of every row (module docstring); -1 for rows of no (object, movement)."""
    if folds < 2:
        raise InputError(f"expected at least 2 folds, got {folds}", field="folds")
    rng = np.random.default_rng(seed)
    fold = np.full(len(data.X), -1)
    for (_, o, m), r in sorted(data.rows.items()):
        if len(r) < folds:
            raise InputError(
                f"object {data.objects[o]!r} has {len(r)} trial(s) under movement "
                f"{data.movements[m]!r}; {folds} folds need at least {folds} (use fewer folds)",
                field="folds",
            )
        fold[rng.permutation(r)] = np.arange(len(r)) % folds
    return fold


def fold_data(data: IdentifyData, fold: np.ndarray, f: int) -> IdentifyData:
    """The replay data of fold ``f``: sessions ``train-folds`` and ``test-fold``."""
    rows = {}
    for (_, o, m), r in data.rows.items():
        rows[(TRAIN, o, m)] = r[fold[r] != f]
        rows[(TEST, o, m)] = r[fold[r] == f]
    return replace(data, rows=rows, sessions=(TRAIN, TEST))


def _encoded(trials: Any, encoder: Any, task: str | None) -> tuple[FeatureTable, Any]:
    """(a table of every trial, for the layout; ``refit(train_mask) -> X`` of a fold's encoder)
    for trials and an unfitted encoder; ``refit`` None when the encoder learns nothing."""
    from sklearn.base import clone

    trials = list(trials)
    if not trials or not all(isinstance(t, Trial) for t in trials):
        raise InputError("an encoder needs trials (an MCAP file or folder)", field="encoder")
    prepared = clone(encoder).prepare(trials) if hasattr(encoder, "prepare") else trials
    if isinstance(prepared, FeatureTable):  # learns nothing: one encoding serves every fold
        return prepared, None
    table = clone(encoder).fit(prepared).transform(prepared)  # the layout only; X is per fold
    labels = table.object if task is None else table.y_for(task)
    kept = np.flatnonzero([bool(v) for v in labels])  # the rows prepare_identify keeps

    def refit(train: np.ndarray) -> np.ndarray:
        enc = clone(encoder)
        take = prepared.take if hasattr(prepared, "take") else (lambda i: [prepared[j] for j in i])
        enc.fit(take(kept[train]))
        return enc.transform(prepared).X[kept]

    return table, refit


def _fold_task(
    data: IdentifyData,
    policy: str,
    seed: np.random.SeedSequence,
    index: int,
    options: Mapping[str, Any],
    f: int,
) -> IdentifyRun:
    run = identify_run(data, policy, seed, seed_index=index, **dict(options))
    return replace(run, fold=f)


def replay_identify_folds(
    table: FeatureTable | IdentifyData,
    policies: Sequence[str] = ("bayes", "random"),
    n_seeds: int = 10,
    *,
    folds: int = 5,
    task: str | None = None,
    seed: int = 0,
    covariance: str = DEFAULT_COVARIANCE,
    density: str = "gaussian",
    n_train: int | None = None,
    test_presentations: int | None = None,
    encoder: Any | None = None,
    runner: Runner | None = None,
    **options: Any,
) -> IdentifyResult:
    """K-fold identification replays (module docstring), summarised like
    :func:`tacticli.replay.identify.replay_identify`. ``options`` go to ``identify_run``
    (``threshold``, ``budget``, ``n_info_samples``)."""
    bad = [p for p in policies if p not in IDENTIFY_POLICIES]
    if bad or not policies:
        raise InputError(
            f"expected policies among {IDENTIFY_POLICIES}, got {list(policies)}", field="policy"
        )
    for key in ("correct_session", "train_session", "test_session"):
        if options.get(key) is not None:
            raise InputError("k-fold replays pool the sessions: give sessions or folds", field=key)
        options.pop(key, None)
    refit = None
    if encoder is not None:
        table, refit = _encoded(table, encoder, task)
    data = (
        table
        if isinstance(table, IdentifyData)
        else pooled_identify(table, task=task, covariance=covariance, density=density)
    )
    fold = assign_folds(data, folds, seed)
    seeds = spawn_seeds(seed, n_seeds)
    tasks = []
    for f in range(folds):
        d = fold_data(data, fold, f)
        if refit is not None:
            d = replace(d, X=refit(fold != f))
        per = min(len(r) for (s, _, _), r in d.rows.items() if s == TEST)
        most = max(len(r) for (s, _, _), r in d.rows.items() if s == TRAIN)
        opts = {
            "train_session": TRAIN,
            "test_session": TEST,
            "n_train": most if n_train is None else n_train,
            "test_presentations": per if test_presentations is None else test_presentations,
            "compare_uncorrected": False,
            "distinct": True,
            **options,
        }
        tasks += [(d, pol, s, i, opts, f) for pol in policies for i, s in enumerate(seeds)]
    runs = (runner or sequential)(_fold_task, tasks)
    summary = summarize_identify(data, runs, policies)
    return IdentifyResult(
        data=data,
        policies=tuple(policies),
        runs=tuple(runs),
        options={
            "folds": folds,
            "n_train": n_train,
            "test_presentations": test_presentations,
            **options,
        },
        seed=seed,
        summary=tuple(summary),
    )
