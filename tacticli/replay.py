"""Offline exploration replays on recorded trials (DESIGN §6): Scimeca's co-optimisation and
Xu's identification. Pure: a :class:`~tacticli.features.FeatureTable` and seeds in, records out.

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

Identification (Xu 2013) — :func:`replay_identify`
    Classes are objects (or a task's classes). Memory = ``n_train`` trials per object per movement
    of the training session. A presentation shows one object: starting from a uniform prior the
    policy picks a movement, an unused trial of the true object under that movement is drawn from
    the phase's session (a pool per object and movement, reshuffled once used up; counted as
    ``reused``), the posterior is updated, until max posterior >= ``threshold`` or ``budget``
    movements. Phases: supervised correction on ``correct_session`` (each presentation's chosen
    movements' trials join memory under the true label; ``learn="wrong"``: only after a wrong
    answer), then validation on ``test_session`` without learning. The validation also runs on the
    memory before correction (arm ``uncorrected``) with the same presentations and draws, which
    measures what the correction bought. ``half_life`` (sessions) forgets: the training memory's
    weights are multiplied by ``0.5 ** (1 / half_life)`` when the correction session begins.

    Policies: ``bayes`` (min U_m = 1 - B̂_m with the current posterior as prior, Xu eq. 8),
    ``random``, ``fixed`` (the movements in a fixed order, round after round), ``infogain``
    (max expected information gain under the current posterior), ``per_second`` (max benefit
    above an uninformative movement per second of the movement's ``duration_s``).

Seeds: run ``i`` of every policy uses child ``i`` of ``SeedSequence(seed).spawn(n_seeds)``, and
within it the trial draws and the policy's own randomness have separate child streams, so every
policy sees the same draws for the same seed (common random numbers: the ratios are paired).
A run depends only on its seed, so results are identical whatever runs them
(:mod:`tacticli.parallel` fans runs out to processes or a Dask cluster via ``runner``).

Intervals: 95 % percentile bootstrap of the mean over seeds (``scipy.stats.bootstrap``, 9999
resamples, fixed seed); ratios of means use the paired bootstrap over seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from tacticli.beliefs import PairBeliefs
from tacticli.errors import InputError
from tacticli.evaluate import best_pair_accuracy, class_objects, held_out_combinations
from tacticli.explore import (
    benefit_per_second,
    choose_pair,
    expected_information_gain,
    predicted_uncertainty,
    rank,
    unbiased_benefit,
)
from tacticli.features import FeatureTable
from tacticli.records import NO_MORPHOLOGY, split_pair

COOPT_POLICIES = ("bayes", "systematic", "random", "infogain")
IDENTIFY_POLICIES = ("bayes", "random", "fixed", "infogain", "per_second")
SWEEPS = ("shuffled", "sorted")
LEARN = ("all", "wrong")
_TIE = 1e-9  # accuracies this close to the best count as the best

Runner = Callable[[Callable[..., Any], Sequence[tuple[Any, ...]]], list[Any]]


def sequential(fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> list[Any]:
    """The default runner: ``[fn(*args) for args in tasks]``."""
    return [fn(*args) for args in tasks]


def spawn_seeds(seed: int | np.random.SeedSequence, n: int) -> list[np.random.SeedSequence]:
    """``n`` independent child seeds of ``seed`` (run ``i`` always gets child ``i``)."""
    if n < 1:
        raise InputError(f"expected at least 1 seed, got {n}", field="seeds")
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    return root.spawn(int(n))


def _children(ss: np.random.SeedSequence, n: int) -> list[np.random.SeedSequence]:
    # spawn from a copy: spawning advances n_children_spawned, and a run must not depend on
    # whether its SeedSequence was used before (e.g. by another policy in the same process)
    fresh = np.random.SeedSequence(ss.entropy, spawn_key=ss.spawn_key, pool_size=ss.pool_size)
    return fresh.spawn(n)


def _streams(ss: np.random.SeedSequence, n: int) -> list[np.random.Generator]:
    return [np.random.default_rng(c) for c in _children(ss, n)]


# ---------------------------------------------------------------------------------- intervals
def mean_interval(
    values: Any, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(mean, low, high): percentile bootstrap interval of the mean (NaNs dropped)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan"), float("nan")
    m = float(v.mean())
    if v.size == 1 or np.all(v == v[0]):
        return m, m, m
    res = stats.bootstrap(
        (v,),
        np.mean,
        confidence_level=confidence,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return m, float(res.confidence_interval.low), float(res.confidence_interval.high)


def ratio_interval(
    num: Any, den: Any, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(mean(num)/mean(den), low, high): paired percentile bootstrap over seeds."""
    a, b = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if a.shape != b.shape:
        raise InputError(
            f"paired values need equal lengths, got {a.shape} and {b.shape}", field="seeds"
        )
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    if a.size == 0 or b.mean() == 0:
        return float("nan"), float("nan"), float("nan")
    r = float(a.mean() / b.mean())
    if a.size == 1 or (np.all(a == a[0]) and np.all(b == b[0])):
        return r, r, r

    def stat(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(x, axis=axis) / np.mean(y, axis=axis)

    res = stats.bootstrap(
        (a, b),
        stat,
        paired=True,
        confidence_level=confidence,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return r, float(res.confidence_interval.low), float(res.confidence_interval.high)


def jsonable(obj: Any) -> Any:
    """``obj`` with NaN and infinities as None and numpy scalars/arrays as Python values."""
    if isinstance(obj, Mapping):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def _movement_name(pair: str) -> str:
    mov, morph = split_pair(pair)
    return mov if morph == NO_MORPHOLOGY else pair


# =========================================================================== co-optimisation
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
    covariance: str = "full"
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
    covariance: str = "full",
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
    joined the belief; ``beliefs`` per iteration (means, covariances of the chosen pair) only
    when asked."""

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


class _HeldOut:
    """Per-combination beliefs of every pair, as pseudo-pairs ``<pair>#<c>``, and the accuracy."""

    def __init__(self, data: CooptData, incremental: bool = True):
        self.data = data
        self.incremental = incremental
        C = len(data.combos)
        self.names = np.array([[f"{p}#{c}" for c in range(C)] for p in data.pairs], dtype=object)
        held = np.zeros((len(data.objects), C), bool)
        for c, combo in enumerate(data.combos):
            held[combo, c] = True
        self.train_combos = [np.flatnonzero(~held[o]) for o in range(len(data.objects))]
        # test rows of pair p: every recorded trial of the held-out objects, per combination
        self.test: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for p in range(len(data.pairs)):
            r, c = [], []
            for ci, combo in enumerate(data.combos):
                for o in combo:
                    r.append(data.rows[p][o])
                    c.append(np.full(len(data.rows[p][o]), ci))
            rr, cc = np.concatenate(r), np.concatenate(c)
            self.test.append((rr, cc, self.names[p][cc]))
        self.collected: list[int] = []
        self.beliefs: PairBeliefs | None = None

    def _expand(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = self.data
        idx, names = [], []
        for r in rows:
            cs = self.train_combos[d.obj[r]]
            idx.append(np.full(len(cs), r))
            names.append(self.names[d.pair[r]][cs])
        idx = np.concatenate(idx)
        return d.X[idx], d.y[idx], np.concatenate(names)

    def add(self, rows: np.ndarray) -> None:
        self.collected.extend(int(r) for r in rows)
        if self.incremental and self.beliefs is not None:
            self.beliefs.partial_fit(*self._expand(rows))
            return
        self.beliefs = PairBeliefs(
            covariance=self.data.covariance,
            density=self.data.density,
            classes=list(self.data.classes),
        ).fit(*self._expand(np.asarray(self.collected)))

    def accuracy(self, p: int) -> float:
        rr, cc, names = self.test[p]
        ll = self.beliefs.log_likelihood(self.data.X[rr], names)
        correct = np.asarray(self.beliefs.classes_[np.argmax(ll, axis=1)] == self.data.y[rr], float)
        per = np.bincount(cc, weights=correct) / np.bincount(cc)
        return float(per.mean())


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
) -> CooptRun:
    """One co-optimisation replay (module docstring). ``iterations`` default: until every pair is
    exhausted; ``incremental=False`` refits every belief from scratch each iteration (same
    result, for the benchmark)."""
    if policy not in COOPT_POLICIES:
        raise InputError(f"expected one of {COOPT_POLICIES}, got {policy!r}", field="policy")
    if sweep not in SWEEPS:
        raise InputError(f"expected one of {SWEEPS}, got {sweep!r}", field="sweep")
    T = data.max_iterations if iterations is None else int(iterations)
    if T < 0:
        raise InputError(f"expected iterations >= 0, got {T}", field="iterations")
    draw_rng, pol_rng = _streams(seed, 2)
    P, n_obj = len(data.pairs), len(data.objects)
    # the order in which each (pair, object)'s recorded trials are drawn, fixed up front so that
    # every policy sees the same draws for the same seed
    perm = [[draw_rng.permutation(data.rows[p][o]) for o in range(n_obj)] for p in range(P)]
    depth = np.array([min(len(r) for r in rp) for rp in data.rows])
    used = np.ones(P, int)  # the initial belief used one trial per object under every pair
    order = list(range(P))
    if policy == "systematic" and sweep == "shuffled":
        order = [int(i) for i in pol_rng.permutation(P)]
    cursor = 0

    init = np.array([perm[p][o][0] for p in range(P) for o in range(n_obj)])

    def mk() -> PairBeliefs:
        return PairBeliefs(
            covariance=data.covariance, density=data.density, classes=list(data.classes)
        )

    beliefs = mk().fit(
        data.X[init], data.y[init], np.asarray(data.pairs, dtype=object)[data.pair[init]]
    )
    collected = list(init)
    held = _HeldOut(data, incremental)
    held.add(init)
    initial = np.array([held.accuracy(p) for p in range(P)])
    best: list[float] = []
    chosen: list[str] = []
    drawn: list[np.ndarray] = []
    accs: list[float] = []
    snaps: list[dict[str, Any]] = []
    best_set = set(data.best)
    found = None
    for t in range(1, T + 1):
        avail = [p for p in range(P) if used[p] < depth[p]]
        if not avail:
            break
        if policy == "systematic":
            while used[order[cursor % P]] >= depth[order[cursor % P]]:
                cursor += 1
            p = order[cursor % P]
            cursor += 1
        elif policy == "random":
            p = data.pairs.index(
                choose_pair("random", order=[data.pairs[i] for i in avail], rng=pol_rng)
            )
        else:
            names = [data.pairs[i] for i in avail]
            if policy == "bayes":
                ranking = rank(
                    beliefs, n_sampled={data.pairs[i]: float(used[i]) for i in avail}, pairs=names
                )
            else:
                ranking = rank(beliefs, pairs=names, rng=pol_rng, n_info_samples=n_info_samples)
            p = data.pairs.index(choose_pair(policy, ranking))
        rows = np.array([perm[p][o][used[p]] for o in range(n_obj)])
        used[p] += 1
        drawn.append(rows)
        if incremental:
            beliefs.partial_fit(data.X[rows], data.y[rows], data.pairs[p])
        else:
            collected.extend(rows)
            c = np.asarray(collected)
            beliefs = mk().fit(
                data.X[c], data.y[c], np.asarray(data.pairs, dtype=object)[data.pair[c]]
            )
        held.add(rows)
        a = held.accuracy(p)
        chosen.append(data.pairs[p])
        accs.append(a)
        best.append(max(best[-1], a) if best else a)
        if found is None and p in best_set:
            found = t
        if keep_beliefs:
            snaps.append(
                {
                    "pair": data.pairs[p],
                    "means": beliefs.mean(data.pairs[p]).tolist(),
                    "covariances": beliefs.covariance_of(data.pairs[p]).tolist(),
                }
            )
    bsf = np.asarray(best)
    final_at = int(np.flatnonzero(bsf >= bsf[-1] - _TIE)[0]) + 1 if len(bsf) else 0
    return CooptRun(
        policy=policy,
        seed=seed_index,
        chosen=tuple(chosen),
        accuracy=np.asarray(accs),
        best_so_far=bsf,
        initial_accuracy=initial,
        found_best_at=found,
        final_best_at=final_at,
        initial_rows=init.reshape(P, n_obj),
        drawn=np.asarray(drawn, dtype=int).reshape(len(drawn), n_obj),
        beliefs=tuple(snaps) if keep_beliefs else None,
    )


def _coopt_task(
    data: CooptData,
    policy: str,
    seed: np.random.SeedSequence,
    index: int,
    options: Mapping[str, Any],
) -> CooptRun:
    return coopt_run(data, policy, seed, seed_index=index, **dict(options))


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
    covariance: str = "full",
    density: str = "gaussian",
    n_info_samples: int = 64,
    keep_beliefs: bool = False,
    max_combinations: int | None = None,
    tolerance: float = 0.0,
    runner: Runner | None = None,
) -> CooptResult:
    """Co-optimisation replays of every policy over ``n_seeds`` seeds, summarised.

    ``runner(fn, tasks)`` runs the independent replays (default in this process); see
    :func:`tacticli.parallel.runner`.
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
    tasks = [(data, pol, s, i, options) for pol in policies for i, s in enumerate(seeds)]
    runs = (runner or sequential)(_coopt_task, tasks)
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


# ============================================================================ identification
@dataclass(frozen=True)
class IdentifyData:
    """A features table prepared for identification replays.

    ``movements`` are the table's pairs and ``movement`` (N,) each row's index into them;
    ``classes`` the objects (or a task's classes) and ``object_class`` (O,) each object's class
    index; ``rows[(session, o, m)]`` row indices;
    ``durations`` (M,) seconds per movement (median of its trials' ``duration_s``, NaN if none).
    """

    movements: tuple[str, ...]
    classes: tuple[str, ...]
    objects: tuple[str, ...]
    object_class: np.ndarray
    X: np.ndarray
    y: np.ndarray
    movement: np.ndarray
    rows: Mapping[tuple[str, int, int], np.ndarray]
    durations: np.ndarray
    sessions: tuple[str, ...]
    task: str | None = None
    covariance: str = "full"
    density: str = "gaussian"


def prepare_identify(
    table: FeatureTable,
    *,
    sessions: Sequence[str],
    task: str | None = None,
    covariance: str = "full",
    density: str = "gaussian",
) -> IdentifyData:
    """Index ``table``: every object must have trials of every movement in each of ``sessions``."""
    src = table.source or None
    labels = table.object if task is None else table.y_for(task)
    keep = np.array([bool(v) for v in labels])
    t = table.subset(keep) if not keep.all() else table
    labels = np.asarray(labels[keep], dtype=object)
    objects = tuple(t.objects)
    seen: dict[str, str] = {}
    for o, c in zip(t.object.tolist(), labels.tolist(), strict=True):
        if seen.setdefault(o, c) != c:
            raise InputError(
                f"object {o!r} has trials of classes {seen[o]!r} and {c!r}",
                path=src,
                field=task or "object",
            )
    classes = tuple(sorted(set(seen.values())))
    if len(classes) < 2:
        raise InputError(
            f"need at least 2 classes to identify, found {list(classes)}",
            path=src,
            field=task or "object",
        )
    object_class = np.array([classes.index(seen[o]) for o in objects])
    movements = tuple(t.pairs)
    mi = {m: i for i, m in enumerate(movements)}
    oi = {o: i for i, o in enumerate(objects)}
    pair = np.array([mi[p] for p in t.pair.tolist()])
    obj = np.array([oi[o] for o in t.object.tolist()])
    known = set(t.session.tolist())
    rows: dict[tuple[str, int, int], np.ndarray] = {}
    for s in dict.fromkeys(str(x) for x in sessions):
        if s not in known:
            raise InputError(
                f"no trials of session {s!r} (sessions: {', '.join(sorted(known))})",
                path=src,
                field="session",
            )
        for o in range(len(objects)):
            for m in range(len(movements)):
                r = np.flatnonzero((t.session == s) & (obj == o) & (pair == m))
                if r.size == 0:
                    raise InputError(
                        f"session {s!r} has no trial of object {objects[o]!r} under movement "
                        f"{movements[m]!r}",
                        path=src,
                        field="session",
                    )
                rows[(s, o, m)] = r
    dur = t.duration_s
    durations = np.array(
        [
            float(np.nanmedian(dur[pair == m]))
            if np.isfinite(dur[pair == m]).any()
            else float("nan")
            for m in range(len(movements))
        ]
    )
    return IdentifyData(
        movements=movements,
        classes=classes,
        objects=objects,
        object_class=object_class,
        X=t.X,
        y=labels,
        movement=pair,
        rows=rows,
        durations=durations,
        sessions=tuple(dict.fromkeys(str(x) for x in sessions)),
        task=task,
        covariance=covariance,
        density=density,
    )


@dataclass(frozen=True)
class Presentation:
    """One identification: the true ``object`` and its class, the ``claim``, the movements made
    and the rows drawn, the final max posterior and whether it reached the threshold."""

    arm: str
    phase: str
    index: int
    object: str
    truth: str
    claim: str
    movements: tuple[str, ...]
    rows: tuple[int, ...]
    seconds: float
    max_posterior: float
    confident: bool
    reused: int = 0
    # (S + 1, K): row 0 the prior, row s the posterior after movement s
    posteriors: tuple[tuple[float, ...], ...] = ()

    @property
    def correct(self) -> bool:
        return self.claim == self.truth

    def as_dict(self) -> dict[str, Any]:
        return {
            "arm": self.arm,
            "phase": self.phase,
            "index": self.index,
            "object": self.object,
            "truth": self.truth,
            "claim": self.claim,
            "correct": self.correct,
            "n_movements": len(self.movements),
            "movements": " ".join(self.movements),
            "seconds": self.seconds,
            "max_posterior": self.max_posterior,
            "confident": self.confident,
            "reused": self.reused,
        }


class _Pools:
    """Unused trials per (object, movement) of one session, reshuffled once used up."""

    def __init__(self, data: IdentifyData, session: str, rng: np.random.Generator):
        self.data, self.session, self.rng = data, session, rng
        self.left: dict[tuple[int, int], list[int]] = {}
        self.reused = 0

    def draw(self, o: int, m: int) -> int:
        key = (o, m)
        if not self.left.get(key):
            if key in self.left:
                self.reused += 1
            self.left[key] = [
                int(r) for r in self.rng.permutation(self.data.rows[(self.session, o, m)])
            ]
        return self.left[key].pop()


class _Memory:
    """The robot's memory (beliefs) and its confusion matrices (M, K, K), which change only when
    it learns; the posterior-dependent scores are recomputed from them at every step."""

    def __init__(self, beliefs: PairBeliefs, movements: Sequence[str]):
        self.beliefs = beliefs
        self.movements = list(movements)
        self._conf: np.ndarray | None = None

    def learn(self, X: np.ndarray, y: np.ndarray, pairs: np.ndarray) -> None:
        self.beliefs.partial_fit(X, y, pairs)
        self._conf = None

    def decay(self, factor: float) -> None:
        self.beliefs.decay(factor)
        self._conf = None

    @property
    def confusion(self) -> np.ndarray:
        if self._conf is None:
            by = {r.pair: r.confusion for r in rank(self.beliefs, pairs=self.movements)}
            self._conf = np.stack([by[m] for m in self.movements])
        return self._conf


def _next_movement(
    memory: _Memory,
    policy: str,
    prior: np.ndarray,
    step: int,
    durations: np.ndarray,
    rng: np.random.Generator,
    n_info_samples: int,
) -> int:
    """Index of the movement a policy makes next; ties go to the first movement (sorted ids)."""
    names = memory.movements
    if policy == "fixed":
        return names.index(choose_pair("systematic", order=names, iteration=step))
    if policy == "random":
        return names.index(choose_pair("random", order=names, rng=rng))
    if policy == "bayes":  # Xu eq. 8 with the current posterior as P(O)
        return int(np.argmin(predicted_uncertainty(memory.confusion, prior)))
    if policy == "per_second":
        b_hat = unbiased_benefit(memory.confusion, prior)
        return int(np.argmax(benefit_per_second(b_hat, prior, durations)))
    return int(
        np.argmax(expected_information_gain(memory.beliefs, names, prior, rng, n_info_samples))
    )


def _identify_one(
    data: IdentifyData,
    memory: _Memory,
    o: int,
    pools: _Pools,
    policy: str,
    rng: np.random.Generator,
    threshold: float,
    budget: int,
    n_info_samples: int,
) -> tuple[int, list[int], list[int], float, int, np.ndarray]:
    """(claim class index, movement indices, rows, max posterior, reused, posteriors (S+1, K))
    of one presentation."""
    K = len(data.classes)
    lp = np.full(K, -np.log(K))
    movs: list[int] = []
    rows: list[int] = []
    trail = [lp]
    r0 = pools.reused
    while len(movs) < budget:
        m = _next_movement(
            memory, policy, np.exp(lp), len(movs), data.durations, rng, n_info_samples
        )
        r = pools.draw(o, m)
        lp = memory.beliefs.log_posterior(data.X[r : r + 1], data.movements[m], log_prior=lp)[0]
        movs.append(m)
        rows.append(r)
        trail.append(lp)
        if np.exp(lp.max()) >= threshold:
            break
    post = np.exp(np.array(trail))
    return int(np.argmax(lp)), movs, rows, float(np.exp(lp.max())), pools.reused - r0, post


@dataclass(frozen=True)
class IdentifyRun:
    """One identification replay: its presentations, and per arm the final memory's trial
    ``counts`` and ``weights`` per movement and class: ``{arm: {"counts": {movement: [K]}}}``."""

    policy: str
    seed: int
    presentations: tuple[Presentation, ...]
    memory: Mapping[str, Mapping[str, Mapping[str, list[float]]]] = field(default_factory=dict)

    def of(self, arm: str, phase: str) -> list[Presentation]:
        return [p for p in self.presentations if p.arm == arm and p.phase == phase]


def _presentation_order(n_objects: int, per_object: int, rng: np.random.Generator) -> np.ndarray:
    return rng.permutation(np.repeat(np.arange(n_objects), per_object))


def identify_run(
    data: IdentifyData,
    policy: str,
    seed: np.random.SeedSequence,
    *,
    train_session: str,
    test_session: str,
    correct_session: str | None = None,
    n_train: int = 5,
    correct_presentations: int = 1,
    test_presentations: int = 10,
    threshold: float = 0.98,
    budget: int = 10,
    learn: str = "all",
    half_life: float | None = None,
    compare_uncorrected: bool = True,
    n_info_samples: int = 64,
    seed_index: int = 0,
) -> IdentifyRun:
    """One identification replay: train, correct, validate (module docstring)."""
    if policy not in IDENTIFY_POLICIES:
        raise InputError(f"expected one of {IDENTIFY_POLICIES}, got {policy!r}", field="policy")
    if learn not in LEARN:
        raise InputError(f"expected one of {LEARN}, got {learn!r}", field="learn")
    if not 0.0 < threshold <= 1.0:
        raise InputError(f"expected a threshold in (0, 1], got {threshold}", field="threshold")
    if budget < 1 or n_train < 1:
        raise InputError(
            "budget and n_train must be at least 1", field="budget" if budget < 1 else "n_train"
        )
    if policy == "per_second" and not np.all(np.isfinite(data.durations) & (data.durations > 0)):
        raise InputError(
            "the per_second policy needs every movement's duration_s in the table",
            field="duration_s",
        )
    mem_ss, cor_ss, test_ss, pol_test_ss, pol_cor_ss = _children(seed, 5)
    gen = np.random.default_rng  # a Generator from a SeedSequence: same seed, same stream
    n_obj, M = len(data.objects), len(data.movements)
    names = np.asarray(data.movements, dtype=object)
    mem_rng = gen(mem_ss)
    mem = []
    for o in range(n_obj):
        for m in range(M):
            r = data.rows[(train_session, o, m)]
            mem.extend(mem_rng.permutation(r)[: min(n_train, len(r))].tolist())
    mem = np.asarray(mem)
    cls = np.asarray(data.classes, dtype=object)

    def fresh() -> _Memory:
        b = PairBeliefs(
            covariance=data.covariance, density=data.density, classes=list(data.classes)
        )
        return _Memory(b.fit(data.X[mem], data.y[mem], names[data.movement[mem]]), data.movements)

    out: list[Presentation] = []
    memory: dict[str, dict[str, dict[str, list[float]]]] = {}

    def keep(arm: str, mem: _Memory) -> None:
        b = mem.beliefs
        memory[arm] = {
            "counts": {_movement_name(m): b.counts(m).tolist() for m in data.movements},
            "weights": {
                _movement_name(m): c.tolist() for m, c in zip(b.pairs_, b.weights_, strict=True)
            },
        }

    def run_phase(
        memory: _Memory,
        arm: str,
        phase: str,
        session: str,
        per_object: int,
        rng_seq: np.random.Generator,
        prng: np.random.Generator,
        learning: bool,
    ) -> None:
        order = _presentation_order(n_obj, per_object, rng_seq)
        pools = _Pools(data, session, rng_seq)
        for i, o in enumerate(order):
            claim, movs, rows, pmax, reused, post = _identify_one(
                data, memory, int(o), pools, policy, prng, threshold, budget, n_info_samples
            )
            truth = int(data.object_class[o])
            out.append(
                Presentation(
                    arm=arm,
                    phase=phase,
                    index=i,
                    object=data.objects[o],
                    truth=data.classes[truth],
                    claim=data.classes[claim],
                    movements=tuple(_movement_name(data.movements[m]) for m in movs),
                    rows=tuple(rows),
                    seconds=float(np.sum(data.durations[movs])),
                    max_posterior=pmax,
                    confident=pmax >= threshold,
                    reused=reused,
                    posteriors=tuple(map(tuple, post.tolist())),
                )
            )
            if learning and (learn == "all" or claim != truth):
                r = np.asarray(rows)
                memory.learn(data.X[r], np.full(len(r), cls[truth], dtype=object), names[movs])

    # both arms' validations get the same presentations, draws and policy stream
    if compare_uncorrected or correct_session is None:
        arm = "uncorrected" if correct_session is not None else "trained"
        mem0 = fresh()
        run_phase(
            mem0,
            arm,
            "test",
            test_session,
            test_presentations,
            gen(test_ss),
            gen(pol_test_ss),
            learning=False,
        )
        keep(arm, mem0)
    if correct_session is not None:
        b = fresh()
        if half_life is not None:
            if not half_life > 0:
                raise InputError(f"expected half_life > 0, got {half_life}", field="half_life")
            b.decay(0.5 ** (1.0 / half_life))
        run_phase(
            b,
            "corrected",
            "correct",
            correct_session,
            correct_presentations,
            gen(cor_ss),
            gen(pol_cor_ss),
            learning=True,
        )
        run_phase(
            b,
            "corrected",
            "test",
            test_session,
            test_presentations,
            gen(test_ss),
            gen(pol_test_ss),
            learning=False,
        )
        keep("corrected", b)
    return IdentifyRun(policy=policy, seed=seed_index, presentations=tuple(out), memory=memory)


def _identify_task(
    data: IdentifyData,
    policy: str,
    seed: np.random.SeedSequence,
    index: int,
    options: Mapping[str, Any],
) -> IdentifyRun:
    return identify_run(data, policy, seed, seed_index=index, **dict(options))


def phase_metrics(presentations: Sequence[Presentation], classes: Sequence[str]) -> dict[str, Any]:
    """Accuracy, movements and seconds per identification, confident claims and how often they
    were wrong, and the confusion matrix (rows true class, columns claim) of some presentations."""
    n = len(presentations)
    K = len(classes)
    ci = {c: i for i, c in enumerate(classes)}
    conf = np.zeros((K, K), int)
    for p in presentations:
        conf[ci[p.truth], ci[p.claim]] += 1
    confident = [p for p in presentations if p.confident]
    wrong_conf = sum(not p.correct for p in confident)
    return {
        "presentations": n,
        "accuracy": float(np.mean([p.correct for p in presentations])) if n else float("nan"),
        "movements": float(np.mean([len(p.movements) for p in presentations]))
        if n
        else float("nan"),
        "seconds": float(np.mean([p.seconds for p in presentations])) if n else float("nan"),
        "confident": len(confident),
        "wrong_confident": wrong_conf,
        "wrong_confident_rate": wrong_conf / len(confident) if confident else float("nan"),
        "reused": int(sum(p.reused for p in presentations)),
        "confusion": conf.tolist(),
    }


@dataclass(frozen=True)
class IdentifyResult:
    data: IdentifyData
    policies: tuple[str, ...]
    runs: tuple[IdentifyRun, ...]
    options: Mapping[str, Any]
    seed: int
    summary: tuple[dict[str, Any], ...] = ()

    def presentation_rows(self) -> list[dict[str, Any]]:
        return [
            {"policy": r.policy, "seed": r.seed, **p.as_dict()}
            for r in self.runs
            for p in r.presentations
        ]

    def as_dict(self, runs: bool = True) -> dict[str, Any]:
        d = self.data
        out: dict[str, Any] = {
            "protocol": "identify",
            "task": d.task or "object",
            "classes": list(d.classes),
            "movements": [_movement_name(m) for m in d.movements],
            "durations_s": dict(
                zip((_movement_name(m) for m in d.movements), d.durations.tolist(), strict=True)
            ),
            "covariance": d.covariance,
            "density": d.density,
            "seed": self.seed,
            "n_seeds": len({r.seed for r in self.runs}),
            "options": dict(self.options),
            "interval": "95% percentile bootstrap of the mean over seeds",
            "summary": list(self.summary),
        }
        if runs:
            out["runs"] = [
                {
                    "policy": r.policy,
                    "seed": r.seed,
                    "phases": {
                        f"{a}/{ph}": phase_metrics(r.of(a, ph), d.classes)
                        for a, ph in dict.fromkeys((p.arm, p.phase) for p in r.presentations)
                    },
                }
                for r in self.runs
            ]
        return jsonable(out)


def summarize_identify(
    data: IdentifyData, runs: Sequence[IdentifyRun], policies: Sequence[str]
) -> list[dict[str, Any]]:
    """Rows per (policy, arm) on the validation phase: per-seed metrics averaged, 95 % intervals,
    and the confusion matrix pooled over seeds."""
    rows = []
    for pol in policies:
        rs = [r for r in runs if r.policy == pol]
        arms = list(dict.fromkeys(p.arm for r in rs for p in r.presentations if p.phase == "test"))
        for arm in arms:
            per = [phase_metrics(r.of(arm, "test"), data.classes) for r in rs]
            acc = mean_interval([m["accuracy"] for m in per])
            mov = mean_interval([m["movements"] for m in per])
            sec = mean_interval([m["seconds"] for m in per])
            allp = [p for r in rs for p in r.of(arm, "test")]
            pooled = phase_metrics(allp, data.classes)
            corr = [
                phase_metrics(r.of(arm, "correct"), data.classes)
                for r in rs
                if r.of(arm, "correct")
            ]
            rows.append(
                {
                    "policy": pol,
                    "arm": arm,
                    "seeds": len(rs),
                    "presentations": pooled["presentations"],
                    "accuracy": acc[0],
                    "accuracy_lo": acc[1],
                    "accuracy_hi": acc[2],
                    "movements": mov[0],
                    "movements_lo": mov[1],
                    "movements_hi": mov[2],
                    "seconds": sec[0],
                    "seconds_lo": sec[1],
                    "seconds_hi": sec[2],
                    "confident": pooled["confident"],
                    "wrong_confident": pooled["wrong_confident"],
                    "wrong_confident_rate": pooled["wrong_confident_rate"],
                    "correction_accuracy": float(np.mean([m["accuracy"] for m in corr]))
                    if corr
                    else float("nan"),
                    "reused": pooled["reused"],
                    "confusion": pooled["confusion"],
                }
            )
    return rows


def replay_identify(
    table: FeatureTable | IdentifyData,
    policies: Sequence[str] = ("bayes", "random"),
    n_seeds: int = 10,
    *,
    train_session: str,
    test_session: str,
    correct_session: str | None = None,
    task: str | None = None,
    seed: int = 0,
    covariance: str = "full",
    density: str = "gaussian",
    runner: Runner | None = None,
    **options: Any,
) -> IdentifyResult:
    """Identification replays of every policy over ``n_seeds`` seeds, summarised.

    ``options`` go to :func:`identify_run` (``n_train``, ``correct_presentations``,
    ``test_presentations``, ``threshold``, ``budget``, ``learn``, ``half_life``,
    ``compare_uncorrected``, ``n_info_samples``).
    """
    bad = [p for p in policies if p not in IDENTIFY_POLICIES]
    if bad or not policies:
        raise InputError(
            f"expected policies among {IDENTIFY_POLICIES}, got {list(policies)}", field="policy"
        )
    sessions = [train_session, test_session] + (
        [correct_session] if correct_session is not None else []
    )
    if isinstance(table, IdentifyData):
        data = table
    else:
        data = prepare_identify(
            table, sessions=sessions, task=task, covariance=covariance, density=density
        )
    opts = {
        "train_session": str(train_session),
        "test_session": str(test_session),
        "correct_session": None if correct_session is None else str(correct_session),
        **options,
    }
    seeds = spawn_seeds(seed, n_seeds)
    tasks = [(data, pol, s, i, opts) for pol in policies for i, s in enumerate(seeds)]
    runs = (runner or sequential)(_identify_task, tasks)
    summary = summarize_identify(data, runs, policies)
    return IdentifyResult(
        data=data,
        policies=tuple(policies),
        runs=tuple(runs),
        options=opts,
        seed=seed,
        summary=tuple(summary),
    )
