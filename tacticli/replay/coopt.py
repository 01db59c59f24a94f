"""Co-optimisation replays (DESIGN §6). Pure: a :class:`~tacticli.features.FeatureTable` and
seeds in, records out.

Co-optimisation (Scimeca 2020, Fig. 7) — :func:`replay_coopt`
    Classes are the values of one task (e.g. texture: rough / smooth). The initial belief holds one
    trial per object under every pair. Each iteration the policy picks a pair and one more trial
    per object of that pair joins the belief, drawn without replacement from the recorded trials
    (a pair is *exhausted*, and no longer offered, once an object has no unused trial left).
    Beliefs are updated incrementally (``PairBeliefs.partial_fit``), never refit.

    Policies: ``bayes`` (max biased benefit B, eq. 10, with n = times the pair has been sampled,
    the initial touch included, so the first choice is max B̂), ``systematic`` (a sweep over
    the pairs in a fixed order, skipping exhausted ones; ``sweep="shuffled"`` draws that order once
    per seed, ``"sorted"`` uses pair-id order), ``random`` (uniform over pairs not exhausted),
    ``infogain`` (max Monte Carlo mutual information of one trial; it has no exploration bonus, so
    it keeps a pair until exhausted).

    Held-out accuracy: the Table I protocol of :mod:`tacticli.evaluate` restricted to the evidence
    gathered so far. For every held-out combination (one object per class) the pair's belief built
    from the gathered trials of the *other* objects classifies *every* recorded trial of the
    held-out objects; the accuracy is the mean over combinations. Once a pair is exhausted its
    accuracy equals ``best_pair_accuracy`` on the full table (the tests check this), so the
    *best pair* — the pair(s) with the highest full-data accuracy from :mod:`tacticli.evaluate`,
    ties all count — is the pair the replay would rate highest with all the data. The per-
    combination beliefs are kept as pseudo-pairs ``<pair>#<combination>`` in one second
    ``PairBeliefs`` and updated incrementally as well; only the chosen pair's accuracy changes in
    an iteration.

    Per iteration: the chosen pair, its held-out accuracy after the update, and the best-so-far
    accuracy (Fig. 7's "highest running accuracy": the running maximum of the chosen pairs'
    accuracies over iterations 1..t). The initial belief's accuracies of all pairs are reported
    (``initial_accuracy``) but not counted: from one trial per object their maximum over 27 pairs
    is mostly noise, and it would make the final best a matter of luck at iteration 0. Per run:
    ``found_best_at`` = the first iteration whose chosen pair is a best pair (None if never; the
    summary counts it as ``iterations + 1``), ``final_best_at`` = the first iteration at which the
    best-so-far accuracy reaches its final value.

Seeds and intervals: :mod:`tacticli.replay` (common random numbers over seeds; 95 % percentile
bootstrap of the mean over seeds, ratios of means by the paired bootstrap).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tacticli.choices import DEFAULT_COVARIANCE
from tacticli.errors import InputError
from tacticli.evaluate import best_pair_accuracy, class_objects, held_out_combinations
from tacticli.features import FeatureTable
from tacticli.replay.common import Runner, jsonable, sequential, spawn_seeds, streams
from tacticli.replay.cooptimiser import (
    COOPT_POLICIES,
    HELD_OUT,
    SWEEPS,  # noqa: F401  (re-exported: its home before the split)
    Cooptimiser,
    coopt_draw_order,
)
from tacticli.replay.statistics import mean_interval, ratio_interval
from tacticli.replay.trajectories import PairTrajectories, ReplayedCooptimiser

_TIE = 1e-9  # accuracies this close to the best count as the best


@dataclass(frozen=True)
class CooptData:
    """A features table prepared for co-optimisation replays of one task.

    ``X`` (N, D), ``y`` (N,) class labels, ``pair`` (N,) and ``obj`` (N,) indices into ``pairs``
    and ``objects``; ``rows[p][o]`` the row indices of object o under pair p; ``combos`` (C, K)
    object indices held out together (one per class, :mod:`tacticli.evaluate` order);
    ``full_accuracy`` (P,) the full-data best-pair accuracy of each pair; ``best`` the indices of
    the best pairs (ties included).
    """

    task: str
    pairs: tuple[str, ...]
    classes: tuple[str, ...]
    objects: tuple[str, ...]
    object_class: np.ndarray
    X: np.ndarray
    y: np.ndarray
    pair: np.ndarray
    obj: np.ndarray
    rows: tuple[tuple[np.ndarray, ...], ...]
    combos: np.ndarray
    full_accuracy: np.ndarray
    best: tuple[int, ...]
    covariance: str = DEFAULT_COVARIANCE
    density: str = "gaussian"
    source: str = ""
    tolerance: float = 0.0

    @property
    def max_iterations(self) -> int:
        """Iterations until every pair is exhausted."""
        return int(sum(min(len(r) for r in rp) - 1 for rp in self.rows))

    @property
    def best_pairs(self) -> list[str]:
        return [self.pairs[i] for i in self.best]


def prepare_coopt(
    table: FeatureTable,
    task: str,
    *,
    covariance: str = DEFAULT_COVARIANCE,
    density: str = "gaussian",
    max_combinations: int | None = None,
    seed: int = 0,
    tolerance: float = 0.0,
) -> CooptData:
    """Check and index ``table`` for :func:`coopt_run`; computes the full-data accuracies.

    ``max_combinations`` caps the held-out combinations (a subset drawn with ``seed``), as in
    :func:`tacticli.evaluate.best_pair_accuracy`, which defines the best pair. Pairs whose
    full-data accuracy is within ``tolerance`` of the highest count as best pairs too (default 0:
    only exact ties).
    """
    if not 0.0 <= tolerance < 1.0:
        raise InputError(f"expected a tolerance in [0, 1), got {tolerance}", field="tolerance")
    y_all = table.y_for(task)
    keep = np.array([bool(v) for v in y_all])
    if not keep.any():
        raise InputError(
            f"no trial has a label for task {task!r}", path=table.source or None, field=task
        )
    t = table.subset(keep) if not keep.all() else table
    by_class = class_objects(t.object.tolist(), t.y_for(task).tolist(), task)
    classes = tuple(by_class)
    objects = tuple(sorted(o for objs in by_class.values() for o in objs))
    oi = {o: i for i, o in enumerate(objects)}
    object_class = np.array(
        [classes.index(next(c for c, v in by_class.items() if o in v)) for o in objects]
    )
    pairs = tuple(t.pairs)
    pi = {p: i for i, p in enumerate(pairs)}
    pair = np.array([pi[p] for p in t.pair.tolist()])
    obj = np.array([oi[o] for o in t.object.tolist()])
    rows = []
    for p in range(len(pairs)):
        rp = []
        for o in range(len(objects)):
            r = np.flatnonzero((pair == p) & (obj == o))
            if r.size == 0:
                raise InputError(
                    f"pair {pairs[p]!r} has no trial of object {objects[o]!r}: co-optimisation "
                    "needs every object under every pair",
                    path=t.source or None,
                    field="pair",
                )
            rp.append(r)
        rows.append(tuple(rp))
    rng = np.random.default_rng(seed) if max_combinations is not None else None
    combos, _ = held_out_combinations(by_class, max_combinations, rng)
    combo_idx = np.array([[oi[o] for o in c] for c in combos], dtype=int)
    ev = best_pair_accuracy(
        t,
        task,
        covariance=covariance,
        density=density,
        max_combinations=max_combinations,
        rng=np.random.default_rng(seed) if max_combinations is not None else None,
    )
    acc = {s.pair: s.accuracy for s in ev.scores}
    full = np.array([acc[p] for p in pairs])
    best = tuple(int(i) for i in np.flatnonzero(full >= full.max() - tolerance - _TIE))
    return CooptData(
        task=task,
        pairs=pairs,
        classes=classes,
        objects=objects,
        object_class=object_class,
        X=t.X,
        y=np.asarray(t.y_for(task), dtype=object),
        pair=pair,
        obj=obj,
        rows=tuple(rows),
        combos=combo_idx,
        full_accuracy=full,
        best=best,
        covariance=covariance,
        density=density,
        source=t.source,
        tolerance=float(tolerance),
    )


@dataclass(frozen=True)
class CooptRun:
    """One replay. ``chosen`` (T,) pair ids of iterations 1..T; ``accuracy`` (T,) held-out
    accuracy of the chosen pair after its update; ``best_so_far`` (T,) its running maximum;
    ``initial_accuracy`` (P,); ``initial_rows`` (P, O) and ``drawn`` (T, O) the table rows that
    joined the belief; ``beliefs`` per iteration (means, covariances of the chosen pair) and
    ``final_accuracy`` (P,) / ``final_best`` (:meth:`Cooptimiser.final`) only when asked."""

    policy: str
    seed: int
    chosen: tuple[str, ...]
    accuracy: np.ndarray
    best_so_far: np.ndarray
    initial_accuracy: np.ndarray
    found_best_at: int | None
    final_best_at: int
    initial_rows: np.ndarray | None = None
    drawn: np.ndarray | None = None
    beliefs: tuple[dict[str, Any], ...] | None = None
    final_accuracy: np.ndarray | None = None
    final_best: str | None = None

    @property
    def iterations(self) -> int:
        return len(self.chosen)

    def as_dict(self, iterations: bool = True) -> dict[str, Any]:
        """JSON-safe dict; ``iterations=False`` leaves out the per-iteration arrays."""
        out: dict[str, Any] = {
            "policy": self.policy,
            "seed": self.seed,
            "iterations": self.iterations,
            "found_best_at": self.found_best_at,
            "final_best_at": self.final_best_at,
            "final_best_accuracy": float(self.best_so_far[-1]) if self.iterations else None,
            "initial_accuracy": self.initial_accuracy.tolist(),
        }
        if iterations:
            out["chosen"] = list(self.chosen)
            out["accuracy"] = self.accuracy.tolist()
            out["best_so_far"] = self.best_so_far.tolist()
        if self.beliefs is not None:
            out["beliefs"] = list(self.beliefs)
        return out


def recorded_test(data: CooptData) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per pair: every recorded trial of the held-out objects of every combination (features,
    class labels, combination index): the replay's held-out test set."""
    out = []
    for p in range(len(data.pairs)):
        r, c = [], []
        for ci, combo in enumerate(data.combos):
            for o in combo:
                r.append(data.rows[p][o])
                c.append(np.full(len(data.rows[p][o]), ci))
        rr = np.concatenate(r)
        out.append((data.X[rr], data.y[rr], np.concatenate(c)))
    return out


def coopt_run(
    data: CooptData,
    policy: str,
    seed: np.random.SeedSequence,
    *,
    iterations: int | None = None,
    sweep: str = "shuffled",
    n_info_samples: int = 64,
    keep_beliefs: bool = False,
    incremental: bool = True,
    seed_index: int = 0,
    held_out: str = "recorded",
    final: bool = False,
    stepwise: bool = False,
    trajectories: PairTrajectories | None = None,
) -> CooptRun:
    """One co-optimisation replay (module docstring). ``iterations`` default: until every pair is
    exhausted; ``incremental=False`` refits every belief from scratch each iteration (same
    result, for the benchmark); ``held_out="gathered"`` tests each pair on the trials gathered
    so far only, as a live session must (default: on every recorded trial); ``final``: also
    every pair's accuracy at the end and the best pair (:meth:`Cooptimiser.final`).

    The bayes, systematic and random policies on the recorded test read every pair's
    accuracies and scores from its trajectory (:mod:`tacticli.replay.trajectories`;
    ``trajectories``: those of this seed, to share them between policies), the same numbers
    as a :class:`Cooptimiser` updated step by step gives; ``stepwise=True`` (and infogain,
    ``incremental=False``, ``held_out="gathered"``, ``keep_beliefs``) takes that path."""
    if held_out not in HELD_OUT:
        raise InputError(f"expected one of {HELD_OUT}, got {held_out!r}", field="held_out")
    T = data.max_iterations if iterations is None else int(iterations)
    if T < 0:
        raise InputError(f"expected iterations >= 0, got {T}", field="iterations")
    draw_rng, pol_rng = streams(seed, 2)
    P, n_obj = len(data.pairs), len(data.objects)
    perm = coopt_draw_order(data.rows, draw_rng)
    args = (data.pairs, data.classes, data.object_class, data.combos)
    options = dict(policy=policy, rng=pol_rng, sweep=sweep, n_info_samples=n_info_samples,
                   covariance=data.covariance, density=data.density,
                   depth=[min(len(r) for r in rp) for rp in data.rows])  # fmt: skip
    if not stepwise and replayable(policy, incremental, held_out, keep_beliefs):
        traj = trajectories if trajectories is not None else coopt_trajectories(data, perm)
        opt: Cooptimiser = ReplayedCooptimiser(*args, trajectories=traj, **options)
    else:
        test = recorded_test(data) if held_out == "recorded" else None
        opt = Cooptimiser(*args, incremental=incremental, test=test, **options)
    init = np.array([perm[p][o][0] for p in range(P) for o in range(n_obj)])
    initial = opt.start(data.X[init].reshape(P, n_obj, -1))
    drawn: list[np.ndarray] = []
    snaps: list[dict[str, Any]] = []
    best_set = set(data.best)
    found = None
    for t in range(1, T + 1):
        p = opt.choose()
        if p is None:
            break
        rows = np.array([perm[p][o][opt.used[p]] for o in range(n_obj)])
        drawn.append(rows)
        opt.observe(p, data.X[rows])
        if found is None and p in best_set:
            found = t
        if keep_beliefs:
            snaps.append(
                {
                    "pair": data.pairs[p],
                    "means": opt.beliefs.mean(data.pairs[p]).tolist(),
                    "covariances": opt.beliefs.covariance_of(data.pairs[p]).tolist(),
                }
            )
    bsf = np.asarray(opt.best_so_far)
    fin, fin_best = opt.final() if final else (None, None)
    final_at = int(np.flatnonzero(bsf >= bsf[-1] - _TIE)[0]) + 1 if len(bsf) else 0
    return CooptRun(
        policy=policy,
        seed=seed_index,
        chosen=tuple(data.pairs[p] for p in opt.chosen),
        accuracy=np.asarray(opt.accuracy),
        best_so_far=bsf,
        initial_accuracy=initial,
        found_best_at=found,
        final_best_at=final_at,
        initial_rows=init.reshape(P, n_obj),
        drawn=np.asarray(drawn, dtype=int).reshape(len(drawn), n_obj),
        beliefs=tuple(snaps) if keep_beliefs else None,
        final_accuracy=fin,
        final_best=None if fin_best is None else data.pairs[fin_best],
    )


def replayable(policy: str, incremental: bool, held_out: str, keep_beliefs: bool) -> bool:
    """Whether :func:`coopt_run` can replay these settings from per-pair trajectories."""
    return policy != "infogain" and incremental and held_out == "recorded" and not keep_beliefs


def coopt_trajectories(data: CooptData, draws: list[list[np.ndarray]]) -> PairTrajectories:
    """Every pair's trajectory under ``draws`` (:func:`coopt_draw_order` of a seed)."""
    return PairTrajectories(
        data.pairs, data.classes, data.object_class, data.combos, data.X, draws,
        recorded_test(data), covariance=data.covariance, density=data.density,
    )  # fmt: skip


def _coopt_task(
    data: CooptData,
    policies: Sequence[str],
    seed: np.random.SeedSequence,
    index: int,
    options: Mapping[str, Any],
) -> list[CooptRun]:
    """The runs of every policy on one seed; they share the seed's trajectories."""
    opts = dict(options)
    traj = None
    if any(replayable(p, True, "recorded", opts.get("keep_beliefs", False)) for p in policies):
        traj = coopt_trajectories(data, coopt_draw_order(data.rows, streams(seed, 2)[0]))
    return [
        coopt_run(data, pol, seed, seed_index=index, trajectories=traj, **opts) for pol in policies
    ]


@dataclass(frozen=True)
class CooptResult:
    """All runs of one task, and their summary (rows per policy, then ratio rows)."""

    data: CooptData
    policies: tuple[str, ...]
    runs: tuple[CooptRun, ...]
    options: Mapping[str, Any]
    seed: int
    summary: tuple[dict[str, Any], ...] = ()
    ratios: tuple[dict[str, Any], ...] = ()

    def runs_of(self, policy: str) -> list[CooptRun]:
        return [r for r in self.runs if r.policy == policy]

    def iteration_rows(self) -> list[dict[str, Any]]:
        """Long table: one row per (policy, seed, iteration >= 1)."""
        out = []
        for r in self.runs:
            for t, (p, a) in enumerate(zip(r.chosen, r.accuracy, strict=True), start=1):
                out.append(
                    {
                        "task": self.data.task,
                        "policy": r.policy,
                        "seed": r.seed,
                        "iteration": t,
                        "pair": p,
                        "accuracy": float(a),
                        "best_so_far": float(r.best_so_far[t - 1]),
                    }
                )
        return out

    def as_dict(self, runs: bool = True) -> dict[str, Any]:
        d = self.data
        out: dict[str, Any] = {
            "protocol": "coopt",
            "task": d.task,
            "classes": list(d.classes),
            "objects": list(d.objects),
            "pairs": list(d.pairs),
            "n_combinations": len(d.combos),
            "full_accuracy": dict(zip(d.pairs, d.full_accuracy.tolist(), strict=True)),
            "best_pairs": d.best_pairs,
            "best_accuracy": float(d.full_accuracy.max()),
            "best_tolerance": d.tolerance,
            "covariance": d.covariance,
            "density": d.density,
            "seed": self.seed,
            "n_seeds": len({r.seed for r in self.runs}),
            "options": dict(self.options),
            "interval": "95% percentile bootstrap of the mean over seeds (ratios: paired)",
            "summary": list(self.summary),
            "ratios": list(self.ratios),
        }
        if runs:
            # per-iteration values live in iteration_rows(); the runs keep their scalars
            out["runs"] = [r.as_dict(iterations=False) for r in self.runs]
        return jsonable(out)


def summarize_coopt(
    data: CooptData, runs: Sequence[CooptRun], policies: Sequence[str]
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Rows per policy (found-best and final-best iterations, accuracy; mean and 95 % interval)
    and ratio rows (every other policy / bayes, paired by seed)."""
    rows, per = [], {}
    for pol in policies:
        rs = sorted((r for r in runs if r.policy == pol), key=lambda r: r.seed)
        if not rs:
            continue
        T = max(r.iterations for r in rs)
        found = np.array(
            [r.found_best_at if r.found_best_at is not None else T + 1 for r in rs], float
        )
        final = np.array([r.final_best_at for r in rs], float)
        acc = np.array([r.best_so_far[-1] for r in rs])
        per[pol] = (found, final)
        f, fl, fh = mean_interval(found)
        g, gl, gh = mean_interval(final)
        a, al, ah = mean_interval(acc)
        rows.append(
            {
                "task": data.task,
                "policy": pol,
                "seeds": len(rs),
                "iterations": T,
                "found_best": f,
                "found_lo": fl,
                "found_hi": fh,
                "found_rate": float(np.mean([r.found_best_at is not None for r in rs])),
                "final_best": g,
                "final_lo": gl,
                "final_hi": gh,
                "final_accuracy": a,
                "accuracy_lo": al,
                "accuracy_hi": ah,
            }
        )
    ratios = []
    if "bayes" in per:
        for pol in policies:
            if pol == "bayes" or pol not in per:
                continue
            for metric, k in (("found_best", 0), ("final_best", 1)):
                num, den = per[pol][k], per["bayes"][k]
                n = min(len(num), len(den))
                r, lo, hi = ratio_interval(num[:n], den[:n])
                ratios.append(
                    {
                        "task": data.task,
                        "ratio": f"{pol}/bayes",
                        "metric": metric,
                        "value": r,
                        "lo": lo,
                        "hi": hi,
                    }
                )
    return rows, ratios


def check_iterations(data: CooptData, iterations: int | None) -> None:
    """Raise InputError unless ``iterations`` fit before every pair of ``data`` is exhausted."""
    if data.max_iterations < 1:  # the initial belief took every trial: nothing to replay
        raise InputError(
            "every object needs at least 2 trials of every pair (one forms the initial belief, "
            "the others are what the policies choose from)",
            path=data.source or None,
            field="iterations",
        )
    if iterations is not None and iterations > data.max_iterations:
        raise InputError(
            f"at most {data.max_iterations} iterations before every pair is exhausted, "
            f"asked {iterations}",
            path=data.source or None,
            field="iterations",
        )


def replay_coopt(
    table: FeatureTable | CooptData,
    task: str | None = None,
    policies: Sequence[str] = ("bayes", "systematic"),
    n_seeds: int = 50,
    *,
    seed: int = 0,
    iterations: int | None = None,
    sweep: str = "shuffled",
    covariance: str = DEFAULT_COVARIANCE,
    density: str = "gaussian",
    n_info_samples: int = 64,
    keep_beliefs: bool = False,
    max_combinations: int | None = None,
    tolerance: float = 0.0,
    runner: Runner | None = None,
) -> CooptResult:
    """Co-optimisation replays of every policy over ``n_seeds`` seeds, summarised.

    ``runner(fn, tasks)`` runs the independent replays (default in this process); see
    :func:`tacticli.parallel.runner`. A task is one seed; its result is the list of that seed's
    runs, one per policy (they share the seed's trajectories).
    """
    bad = [p for p in policies if p not in COOPT_POLICIES]
    if bad or not policies:
        raise InputError(
            f"expected policies among {COOPT_POLICIES}, got {list(policies)}", field="policy"
        )
    if isinstance(table, CooptData):
        data = table
    else:
        if task is None:
            raise InputError("give the task whose classes to separate", field="task")
        data = prepare_coopt(
            table,
            task,
            covariance=covariance,
            density=density,
            max_combinations=max_combinations,
            seed=seed,
            tolerance=tolerance,
        )
    check_iterations(data, iterations)
    options = {
        "iterations": iterations,
        "sweep": sweep,
        "n_info_samples": n_info_samples,
        "keep_beliefs": keep_beliefs,
    }
    seeds = spawn_seeds(seed, n_seeds)
    tasks = [(data, tuple(policies), s, i, options) for i, s in enumerate(seeds)]
    per_seed = (runner or sequential)(_coopt_task, tasks)
    runs = [per_seed[i][j] for j in range(len(policies)) for i in range(n_seeds)]
    summary, ratios = summarize_coopt(data, runs, policies)
    return CooptResult(
        data=data,
        policies=tuple(policies),
        runs=tuple(runs),
        options=options,
        seed=seed,
        summary=tuple(summary),
        ratios=tuple(ratios),
    )
