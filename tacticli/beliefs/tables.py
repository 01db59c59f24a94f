"""Beliefs on features tables: fitting, classifying, and session weights for forgetting."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from tacticli.beliefs._grouping import _split_by
from tacticli.beliefs.calibration import calibration_summary
from tacticli.beliefs.model import PairBeliefs
from tacticli.errors import InputError


def session_weights(
    sessions: Any, half_life: float, order: Sequence[Any] | None = None
) -> np.ndarray:
    """(N,) weights ``0.5 ** (age / half_life)`` for trials labelled with ``sessions`` (N,).

    Age counts sessions back from the newest (age 0 = newest, weight 1). ``order`` lists the
    sessions oldest to newest; by default sorted, numerically if every label is a number.
    """
    s = np.asarray(sessions).astype(str)
    if not half_life > 0:
        raise InputError(f"expected half_life > 0, got {half_life!r}", field="half_life")
    if order is None:
        labels = list(dict.fromkeys(s.tolist()))
        try:
            labels.sort(key=float)
        except ValueError:
            labels.sort()
    else:
        labels = [str(o) for o in order]
    rank = {lab: i for i, lab in enumerate(labels)}
    missing = sorted(set(s.tolist()) - set(rank))
    if missing:
        raise InputError(f"sessions {missing} are not in order", field="order")
    age = (len(labels) - 1) - np.asarray([rank[v] for v in s.tolist()], dtype=float)
    return 0.5 ** (age / half_life)


def fit_table(
    table: Any, task: str, *, half_life: float | None = None, **params: Any
) -> PairBeliefs:
    """Beliefs for ``task`` fitted on a features table (:class:`tacticli.features.FeatureTable`).

    Rows without a label for ``task`` are skipped. ``half_life`` (sessions) weights trials by
    :func:`session_weights`; ``params`` go to :class:`PairBeliefs`.
    """
    y = np.asarray(table.y_for(task)).astype(str)
    keep = y != ""
    if not keep.any():
        raise InputError(
            f"no trial has a label for task {task!r}", path=table.source or None, field=task
        )
    found = sorted(set(y[keep].tolist()))
    if len(found) < 2:  # as `evaluate` refuses it: one class has nothing to separate
        raise InputError(
            f"task {task!r} needs at least 2 classes, found {found}",
            path=table.source or None,
            field=task,
        )
    w = None
    if half_life is not None:
        w = session_weights(np.asarray(table.session)[keep], half_life)
    pair = np.asarray(table.pair).astype(str)[keep]
    try:
        return PairBeliefs(**params).fit(np.asarray(table.X)[keep], y[keep], pair, sample_weight=w)
    except InputError as exc:
        if exc.path is not None or not table.source:
            raise
        raise InputError(str(exc), path=table.source) from None


def classify_table(
    beliefs: PairBeliefs, table: Any, task: str | None = None, *, per_object: bool = False
) -> dict[str, Any]:
    """Posterior class of every trial of a features table, or of every object (``per_object``:
    the log-likelihoods of all the object's trials add up, as in Xu's sequential identification).

    Returns JSON-ready ``{"classes", "rows": [{id, pairs, true, predicted, p, posterior}],
    "accuracy", "calibration"}`` (posteriors with each pair's calibration temperature;
    ``calibration``: :func:`~tacticli.beliefs.calibration.calibration_summary` of the labelled
    rows) (``posterior`` over ``classes``, ``p`` its largest entry); ``true`` and
    ``accuracy`` come from the table's ``task`` column when it has one.
    """
    beliefs._check_fitted()
    pair = np.asarray(table.pair).astype(str)
    unknown = sorted(set(pair.tolist()) - set(beliefs.pairs_.tolist()))
    if unknown:
        raise InputError(
            f"the beliefs know no pair(s) {unknown} (they have {beliefs.pairs_.tolist()})",
            path=getattr(table, "source", None) or None,
            field="pair",
        )
    X = np.asarray(table.X)
    if X.shape[1] != beliefs.n_features_in_:  # a table narrower/wider than the fit one: pad/crop
        W = np.full((len(X), beliefs.n_features_in_), np.nan)
        c = min(X.shape[1], beliefs.n_features_in_)
        W[:, :c] = X[:, :c]
        X = W
    with np.errstate(over="ignore", invalid="ignore"):
        ll = beliefs.log_likelihood(X, pair, calibrated=True)
    lost = np.flatnonzero(~np.isfinite(ll.max(axis=1)) | np.isnan(ll).any(axis=1))
    if lost.size:  # no posterior to give: never a NaN beside a predicted class
        i = int(lost[0])
        raise InputError(
            f"trial {np.asarray(table.trial_id)[i]!s}: its features are too far from every class "
            f"of pair {str(pair[i])!r} for a posterior (every density underflows; {lost.size} such "
            "trial(s))",
            path=getattr(table, "source", None) or None,
            field="X",
        )
    true = None
    if task is not None and (task in getattr(table, "labels", {}) or task == "object"):
        true = np.asarray(table.y_for(task)).astype(str)  # the task object: each row's object
    if per_object:
        groups = _split_by(np.asarray(table.object).astype(str))
        ids = [g for g, _ in groups]
        ll = np.stack([ll[r].sum(axis=0) for _, r in groups])
        pairs_of = [sorted(set(pair[r].tolist())) for _, r in groups]
        if true is not None:
            true = np.asarray([_single(true[r]) for _, r in groups])
    else:
        ids = np.asarray(table.trial_id).astype(str).tolist()
        pairs_of = [[p] for p in pair.tolist()]
    from scipy.special import logsumexp  # on use: scipy.special is slow to import

    lp = ll - logsumexp(ll, axis=1, keepdims=True)
    post = np.exp(lp)
    best = np.argmax(lp, axis=1)
    classes = beliefs.classes_.astype(str)
    rows = [
        {
            "id": ids[i],
            "pairs": pairs_of[i],
            "true": None if true is None or true[i] == "" else str(true[i]),
            "predicted": str(classes[best[i]]),
            "p": float(post[i, best[i]]),
            "posterior": post[i].tolist(),
        }
        for i in range(len(ids))
    ]
    scored = [i for i, r in enumerate(rows) if r["true"] is not None]
    acc = (
        None
        if not scored
        else float(np.mean([rows[i]["true"] == rows[i]["predicted"] for i in scored]))
    )
    cal = None
    if scored:
        known = [i for i in scored if rows[i]["true"] in set(classes.tolist())]
        index = {c: k for k, c in enumerate(classes.tolist())}
        sp = post[scored]
        ok = np.asarray([rows[i]["true"] == rows[i]["predicted"] for i in scored])
        cal = calibration_summary(
            sp.max(axis=1),
            ok,
            posterior=post[known] if len(known) == len(scored) else None,
            truth=[index[rows[i]["true"]] for i in known] if len(known) == len(scored) else None,
        )
    return {"classes": classes.tolist(), "rows": rows, "accuracy": acc, "calibration": cal}


def _single(values: np.ndarray) -> str:
    vals = {v for v in values.tolist() if v != ""}
    return vals.pop() if len(vals) == 1 else ""
