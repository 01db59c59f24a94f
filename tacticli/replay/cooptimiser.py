"""The state of one co-optimisation as it runs (Scimeca 2020; the protocol is
:mod:`tacticli.replay.coopt`'s). Pure: feature rows in, accuracies and choices out.

:class:`Cooptimiser` holds the beliefs of every pair, the held-out beliefs of every held-out
combination (``_HeldOut``), how often each pair was sampled and the policy's choice;
``replay coopt`` (:func:`tacticli.replay.coopt.coopt_run`) drives it with table rows, the live
loop (:mod:`tacticli.live.coopt`) with the trials the rig makes, and
:func:`replay_coopt_session` with a live session's own trials (its audit). The same calls in the
same order give the same numbers to the last bit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tacticli.beliefs import PairBeliefs
from tacticli.choices import DEFAULT_COVARIANCE
from tacticli.errors import InputError
from tacticli.evaluate import class_objects, held_out_combinations
from tacticli.explore import RankedPair, biased_benefit, choose_pair, rank
from tacticli.records import split_pair
from tacticli.replay.common import spawn_seeds, streams

COOPT_POLICIES = ("bayes", "systematic", "random", "infogain")
SWEEPS = ("shuffled", "sorted")
HELD_OUT = ("recorded", "gathered")


class _HeldOut:
    """Per-combination beliefs of every pair, as pseudo-pairs ``<pair>#<c>``, and the accuracy.

    ``test`` (per pair: the rows, combination indices and test features of every recorded trial
    of the held-out objects) is the replay's oracle test set (``held_out="recorded"``); without
    it each pair is tested on the trials gathered so far (``"gathered"``: all a live loop has)."""

    def __init__(
        self,
        pairs: Sequence[str],
        classes: Sequence[str],
        n_objects: int,
        combos: np.ndarray,
        *,
        covariance: str = DEFAULT_COVARIANCE,
        density: str = "gaussian",
        incremental: bool = True,
        test: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
    ):
        self.classes = list(classes)
        self.covariance, self.density = covariance, density
        self.incremental = incremental
        C = len(combos)
        self.names = np.array([[f"{p}#{c}" for c in range(C)] for p in pairs], dtype=object)
        held = np.zeros((n_objects, C), bool)
        for c, combo in enumerate(combos):
            held[combo, c] = True
        self.held = held
        self.train_combos = [np.flatnonzero(~held[o]) for o in range(n_objects)]
        self.test = test
        self.collected: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        # gathered trials per (pair, object), for held_out="gathered"
        self.gathered: dict[tuple[int, int], list[tuple[np.ndarray, Any]]] = {}
        self.beliefs: PairBeliefs | None = None
        self._accuracy: dict[int, float] = {}  # a pair's accuracy changes only when it is added to

    def _expand(
        self, X: np.ndarray, y: np.ndarray, pair: np.ndarray, obj: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        idx, names = [], []
        for r in range(len(X)):
            cs = self.train_combos[obj[r]]
            idx.append(np.full(len(cs), r))
            names.append(self.names[pair[r]][cs])
        idx = np.concatenate(idx)
        return X[idx], y[idx], np.concatenate(names)

    def add(self, X: np.ndarray, y: np.ndarray, pair: np.ndarray, obj: np.ndarray) -> None:
        """New trials: features (n, D), class labels, pair and object indices (n,)."""
        self.collected.append((X, y, pair, obj))
        for q in set(pair.tolist()):
            self._accuracy.pop(int(q), None)
        for r in range(len(X)):
            self.gathered.setdefault((int(pair[r]), int(obj[r])), []).append((X[r], y[r]))
        if self.incremental and self.beliefs is not None:
            self.beliefs.partial_fit(*self._expand(X, y, pair, obj))
            return
        every = [np.concatenate(a) for a in zip(*self.collected, strict=True)]
        self.beliefs = PairBeliefs(
            covariance=self.covariance, density=self.density, classes=self.classes
        ).fit(*self._expand(*every))

    def accuracy(self, p: int) -> float:
        if p not in self._accuracy:
            self._accuracy[p] = self._compute(p)
        return self._accuracy[p]

    def _compute(self, p: int) -> float:
        if self.test is not None:
            X, y, cc = self.test[p]
        else:
            rows, cs = [], []
            for c in range(self.held.shape[1]):
                for o in np.flatnonzero(self.held[:, c]):
                    got = self.gathered.get((p, int(o)), [])
                    rows += got
                    cs += [c] * len(got)
            X = np.array([r[0] for r in rows])
            y = np.array([r[1] for r in rows], dtype=object)
            cc = np.asarray(cs, dtype=int)
        ll = self.beliefs.log_likelihood(X, self.names[p][cc])
        return combination_accuracy(self.beliefs.classes_, ll, y, cc, self.held.shape[1])


def combination_accuracy(
    classes: np.ndarray, ll: np.ndarray, y: np.ndarray, cc: np.ndarray, n_combinations: int
) -> float:
    """Mean over held-out combinations of the accuracy of the most likely class: ``ll`` (N, K)
    log-likelihoods of trials of true classes ``y`` (N,) under the beliefs of their
    combinations ``cc`` (N,) (combinations without a trial left out)."""
    correct = np.asarray(classes[np.argmax(ll, axis=1)] == y, float)
    counts = np.bincount(cc, minlength=n_combinations)
    per = np.bincount(cc, weights=correct, minlength=len(counts))[counts > 0]
    return float((per / counts[counts > 0]).mean())


class Cooptimiser:
    """One co-optimisation as it runs (pure; the module docstring's protocol): the beliefs of
    every pair, the held-out beliefs of every combination, how often each pair was sampled and
    the policy's choice. :func:`coopt_run` drives it with table rows, the live loop
    (:mod:`tacticli.live.coopt`) with the trials the rig makes; the same calls in the same
    order give the same numbers to the last bit.

    ``objects`` are in the order of ``object_class`` (each object's class index into
    ``classes``) and of the rows given to :meth:`start` and :meth:`observe`; ``combos`` (C, K)
    object indices held out together. ``depth`` (P,) the trials per object a pair has (a pair
    is exhausted once sampled that often; default: never). ``per_second`` (bayes only): pick
    the max biased benefit per second of robot time, an iteration costing ``n_objects ×
    durations_s[pair]`` plus ``change_s`` when the pair's morphology is not the one mounted
    (``morphologies`` (P,); the last one :meth:`observe` saw is mounted).
    """

    def __init__(
        self,
        pairs: Sequence[str],
        classes: Sequence[str],
        object_class: Sequence[int],
        combos: np.ndarray,
        *,
        policy: str = "bayes",
        rng: np.random.Generator | None = None,
        sweep: str = "shuffled",
        n_info_samples: int = 64,
        covariance: str = DEFAULT_COVARIANCE,
        density: str = "gaussian",
        incremental: bool = True,
        test: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
        depth: Sequence[int] | None = None,
        per_second: bool = False,
        durations_s: Sequence[float] | None = None,
        morphologies: Sequence[str] | None = None,
        change_s: float = 0.0,
    ) -> None:
        if policy not in COOPT_POLICIES:
            raise InputError(f"expected one of {COOPT_POLICIES}, got {policy!r}", field="policy")
        if sweep not in SWEEPS:
            raise InputError(f"expected one of {SWEEPS}, got {sweep!r}", field="sweep")
        if per_second and policy != "bayes":
            raise InputError("per second weighs the bayes policy only", field="per_second")
        self.pairs = tuple(pairs)
        self.classes = tuple(classes)
        self.object_class = np.asarray(object_class, int)
        self.policy, self.sweep, self.n_info_samples = policy, sweep, n_info_samples
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.covariance, self.density, self.incremental = covariance, density, incremental
        P = len(self.pairs)
        self.depth = np.full(P, np.iinfo(np.int64).max) if depth is None else np.asarray(depth)
        self.used = np.zeros(P, int)
        self.exhausted: set[int] = set()
        self.per_second = per_second
        self.durations = np.ones(P) if durations_s is None else np.asarray(durations_s, float)
        self.morphologies = tuple(morphologies) if morphologies is not None else ("",) * P
        self.change_s = float(change_s)
        self.mounted: str | None = None
        self.order = list(range(P))
        if policy == "systematic" and sweep == "shuffled":
            self.order = [int(i) for i in self.rng.permutation(P)]
        self.cursor = 0
        self.held = _HeldOut(self.pairs, self.classes, len(self.object_class), combos,
                             covariance=covariance, density=density, incremental=incremental,
                             test=test)  # fmt: skip
        self.beliefs: PairBeliefs | None = None
        self.collected: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.chosen: list[int] = []
        self.accuracy: list[float] = []
        self.best_so_far: list[float] = []
        self.ranking: list[Any] | None = None
        # per pair: its B̂ (ranked alone, n = 1) since its beliefs last changed; only the pair
        # an iteration updates is scored again (every B̂ depends on its own pair's beliefs only)
        self._scored: dict[int, RankedPair] = {}

    @property
    def n_objects(self) -> int:
        return len(self.object_class)

    def _labels(self, n_pairs: int) -> np.ndarray:
        y = np.asarray(self.classes, dtype=object)[self.object_class]
        return np.tile(y, n_pairs)

    def _new(self) -> PairBeliefs:
        return PairBeliefs(
            covariance=self.covariance, density=self.density, classes=list(self.classes)
        )

    def start(self, X: np.ndarray) -> np.ndarray:
        """The initial belief from ``X`` (P, O, D): one trial per object under every pair, in
        pair then object order; returns every pair's held-out accuracy (P,)."""
        P, n = len(self.pairs), self.n_objects
        self._scored.clear()
        self._initial(np.asarray(X, float).reshape(P * n, -1))
        self.used += 1
        if self.morphologies[-1]:  # the initial round visits the morphologies in turn
            self.mounted = list(dict.fromkeys(self.morphologies))[-1]
        return np.array([self._accuracy_now(p) for p in range(P)])

    def _initial(self, X: np.ndarray) -> None:
        """Fit the beliefs and the held-out beliefs to the initial trials ``X`` (P x O, D)."""
        P, n = len(self.pairs), self.n_objects
        pair = np.repeat(np.arange(P), n)
        obj = np.tile(np.arange(n), P)
        y = self._labels(P)
        self.beliefs = self._new().fit(X, y, np.asarray(self.pairs, dtype=object)[pair])
        self.collected.append((X, y, pair))
        self.held.add(X, y, pair, obj)

    def _accuracy_now(self, p: int) -> float:
        """Pair ``p``'s held-out accuracy with the trials it has now."""
        return self.held.accuracy(p)

    def _score(self, names: list[str]) -> list[RankedPair]:
        """B̂, U and the confusion of the pairs ``names`` as they are now (n = 1)."""
        return rank(self.beliefs, pairs=names)

    def available(self) -> list[int]:
        return [p for p in range(len(self.pairs)) if self.used[p] < self.depth[p]
                and p not in self.exhausted]  # fmt: skip

    def iteration_s(self, p: int) -> float:
        """Robot seconds of an iteration under pair ``p`` from the morphology now mounted."""
        change = self.mounted is not None and self.morphologies[p] != self.mounted
        return self.n_objects * float(self.durations[p]) + self.change_s * change

    def choose(self) -> int | None:
        """The pair index the policy picks next (None: every pair is exhausted); the ranking
        behind it (bayes, infogain) is left in ``ranking``."""
        avail = self.available()
        self.ranking = None
        if not avail:
            return None
        P = len(self.pairs)
        if self.policy == "systematic":
            while self.order[self.cursor % P] not in avail:
                self.cursor += 1
            p = self.order[self.cursor % P]
            self.cursor += 1
            return p
        names = [self.pairs[i] for i in avail]
        if self.policy == "random":
            return self.pairs.index(choose_pair("random", order=names, rng=self.rng))
        if self.policy == "bayes":
            self.ranking = self._bayes_ranking(avail)
            if self.per_second:
                # biased benefit (>= 0) per second: max B / t
                s = np.array([r.b_biased / self.iteration_s(self.pairs.index(r.pair))
                              for r in self.ranking])  # fmt: skip
                return self.pairs.index(self.ranking[int(np.argmax(s))].pair)
        else:
            self.ranking = rank(self.beliefs, pairs=names, rng=self.rng,
                                n_info_samples=self.n_info_samples)  # fmt: skip
        return self.pairs.index(choose_pair(self.policy, self.ranking))

    def _bayes_ranking(self, avail: list[int]) -> list[RankedPair]:
        """What ``rank(beliefs, n_sampled=used, pairs=avail)`` returns, the same numbers, with
        B̂ recomputed only for the pairs whose beliefs changed since they were last scored."""
        stale = [self.pairs[i] for i in avail if i not in self._scored]
        if stale:
            for r in self._score(stale):
                self._scored[self.pairs.index(r.pair)] = r
        names = [self.pairs[i] for i in avail]
        b_hat = np.asarray([self._scored[i].b_hat for i in avail])
        n = np.asarray([float(self.used[i]) for i in avail])
        b_biased = biased_benefit(b_hat, n)
        # rank's order: best biased benefit first, then B̂, then the pair's name
        order = np.lexsort((np.asarray(names), -b_hat, -b_biased)).tolist()
        bb, nn = b_biased.tolist(), n.tolist()
        out = []
        for i in order:
            r = self._scored[avail[i]]
            out.append(RankedPair(r.pair, r.b_hat, bb[i], r.u, nn[i], r.confusion))
        return out

    def observe(self, p: int, X: np.ndarray) -> float:
        """One iteration's trials under pair ``p``, (O, D) in object order: the beliefs are
        updated; returns the pair's held-out accuracy after the update."""
        X = np.asarray(X, float)
        y = self._labels(1)
        pair = np.full(self.n_objects, p)
        obj = np.arange(self.n_objects)
        self.used[p] += 1
        self._scored.pop(p, None)
        self._update(p, X, y, pair, obj)
        a = self._accuracy_now(p)
        self.chosen.append(p)
        self.accuracy.append(a)
        self.best_so_far.append(max(self.best_so_far[-1], a) if self.best_so_far else a)
        if self.morphologies[p]:
            self.mounted = self.morphologies[p]
        return a

    def _update(
        self, p: int, X: np.ndarray, y: np.ndarray, pair: np.ndarray, obj: np.ndarray
    ) -> None:
        """Add one iteration's trials of pair ``p`` to the beliefs and the held-out beliefs."""
        if self.incremental:
            self.beliefs.partial_fit(X, y, self.pairs[p])
        else:
            self.collected.append((X, y, pair))
            Xc, yc, pc = (np.concatenate(a) for a in zip(*self.collected, strict=True))
            self._scored.clear()
            self.beliefs = self._new().fit(Xc, yc, np.asarray(self.pairs, dtype=object)[pc])
        self.held.add(X, y, pair, obj)

    def final(self) -> tuple[np.ndarray, int | None]:
        """Every pair's held-out accuracy now (P,), with all the evidence gathered, and the
        best pair: the highest among the pairs the policy chose (they have more than the
        initial touch; the first in pair order on a tie), None before any iteration.

        This, not the running maximum ``best_so_far`` (Fig. 7's curve, a maximum over noisy
        estimates taken when each pair had few trials, so biased upwards), is the best pair a
        session reports."""
        acc = np.array([self._accuracy_now(p) for p in range(len(self.pairs))])
        chosen = sorted(set(self.chosen))
        if not chosen:
            return acc, None
        return acc, chosen[int(np.argmax(acc[chosen]))]


def coopt_draw_order(
    rows: Sequence[Sequence[np.ndarray]], rng: np.random.Generator
) -> list[list[np.ndarray]]:
    """The order in which each (pair, object)'s recorded trials are drawn: one permutation per
    pair then object, fixed up front so that every policy sees the same draws for the same
    seed (the emulator draws the same, :func:`tacticli.rig.emulate.coopt_draws`)."""
    return [[rng.permutation(r) for r in rp] for rp in rows]


def coopt_seed(seed: int, run: int = 0) -> tuple[np.random.Generator, np.random.Generator]:
    """(draw, policy) generators of run ``run`` of ``replay coopt --seed SEED``."""
    return streams(spawn_seeds(seed, run + 1)[run], 2)


@dataclass(frozen=True)
class CooptSetup:
    """What a session explores: ``pairs`` (sorted), each pair's morphology, ``objects``
    (sorted) with their class, the classes and the held-out combinations (C, K) object
    indices, in :func:`tacticli.replay.coopt.prepare_coopt`'s order."""

    task: str
    pairs: tuple[str, ...]
    morphologies: tuple[str, ...]
    objects: tuple[str, ...]
    labels: tuple[Mapping[str, str], ...]
    classes: tuple[str, ...]
    object_class: np.ndarray
    combos: np.ndarray


def coopt_setup(
    objects: Sequence[tuple[str, Mapping[str, str]]], task: str, pairs: Sequence[str]
) -> CooptSetup:
    """``objects`` (name, labels) and the grid's ``pairs`` as a :class:`CooptSetup`."""
    objs = sorted(objects, key=lambda o: o[0])
    names = [o[0] for o in objs]
    if len(set(names)) != len(names):
        raise InputError("an object is named twice", field="objects")

    def cls(o: tuple[str, Mapping[str, str]]) -> str:
        if task == "object":
            return o[0]
        if task not in o[1]:
            raise InputError(f"object {o[0]!r} has no {task!r} label", field="--objects")
        return str(o[1][task])

    ys = [cls(o) for o in objs]
    by_class = class_objects(names, ys, task)
    if len(by_class) < 2:
        raise InputError(f"the objects have one {task} class; expected two or more", field=task)
    if any(len(v) < 2 for v in by_class.values()):
        raise InputError(
            "every class needs two or more objects (one is held out while the others train)",
            field="--objects",
        )
    classes = tuple(by_class)
    combos, _ = held_out_combinations(by_class)
    ps = tuple(sorted(pairs))
    return CooptSetup(
        task=task,
        pairs=ps,
        morphologies=tuple(split_pair(p)[1] for p in ps),
        objects=tuple(names),
        labels=tuple(dict(o[1]) for o in objs),
        classes=classes,
        object_class=np.array([classes.index(y) for y in ys]),
        combos=np.array([[names.index(o) for o in c] for c in combos], dtype=int),
    )


def replay_coopt_session(
    decisions: Sequence[Mapping[str, Any]],
    features: Mapping[str, np.ndarray],
    *,
    atol: float = 1e-9,
) -> tuple[int, list[str]]:
    """Re-run a live co-optimisation (``explore coopt``) from its own trials: ``decisions``
    its ``/tacticli/decision`` records in order, ``features`` trial id -> encoded row. Checks
    every iteration's chosen pair, the pair's held-out accuracy after the update (to
    ``atol``), the best pair and the initial accuracies; returns (decisions checked, one line
    per difference)."""
    checked, problems, _, _ = rerun_coopt_session(decisions, features, atol=atol)
    return checked, problems


def rerun_coopt_session(
    decisions: Sequence[Mapping[str, Any]],
    features: Mapping[str, np.ndarray],
    *,
    atol: float = 1e-9,
) -> tuple[int, list[str], Cooptimiser | None, CooptSetup | None]:
    """:func:`replay_coopt_session`, also returning the :class:`Cooptimiser` as the session
    left it and its :class:`CooptSetup` (a restarted session continues from them)."""
    problems: list[str] = []
    first = next((d for d in decisions if d.get("iteration") == 0 and d.get("pairs")), None)
    if first is None:
        msg = "no initial belief recorded (iteration 0 with its pairs): nothing to re-run"
        return 0, [msg], None, None
    opts = dict(first.get("options") or {})
    objs = dict(first["objects"])
    task = str(first.get("task") or "class")
    setup = coopt_setup([(o, {task: c}) for o, c in objs.items()], task, first["pairs"])
    _, pol = coopt_seed(int(first["seed"]), int(first["run"]))
    co = Cooptimiser(
        setup.pairs, setup.classes, setup.object_class, setup.combos, policy=first["policy"],
        rng=pol, sweep=opts.get("sweep", "shuffled"),
        n_info_samples=int(opts.get("n_info_samples", 64)),
        covariance=opts.get("covariance", "full"), density=opts.get("density", "gaussian"),
        per_second=bool(opts.get("per_second", False)), durations_s=opts.get("durations_s"),
        morphologies=setup.morphologies, change_s=float(opts.get("change_s", 0.0)),
    )  # fmt: skip

    def rows(d: Mapping[str, Any]) -> dict[tuple[str, str], np.ndarray]:
        out = {}
        for e in d["trials"]:
            if e["outcome"] == "done":
                if e["trial_id"] not in features:
                    problems.append(f"iteration {d['iteration']}: trial {e['trial_id']} is "
                                    "not in the file")  # fmt: skip
                    continue
                out[(e["pair"], e["object"])] = features[e["trial_id"]]
        return out

    def close(a: Any, b: Any) -> bool:
        return a is not None and b is not None and abs(float(a) - float(b)) <= atol

    got = rows(first)
    try:
        X0 = [[got[(p, o)] for o in setup.objects] for p in setup.pairs]
    except KeyError as exc:
        return 1, [*problems, f"iteration 0: no trial of {exc.args[0]}"], None, setup
    init = co.start(np.array(X0, dtype=float))
    for p, a in zip(setup.pairs, init.tolist(), strict=True):
        if not close(first.get("initial_accuracy", {}).get(p), a):
            problems.append(f"iteration 0: initial accuracy of {p} is {a}, recorded "
                            f"{first.get('initial_accuracy', {}).get(p)}")  # fmt: skip
    checked = 1
    for d in decisions:
        if d is first or d.get("kind") != "coopt" or not d.get("iteration"):
            continue
        checked += 1
        it = d["iteration"]
        p = co.choose()
        want = None if p is None else setup.pairs[p]
        if want != d["pair"]:
            problems.append(f"iteration {it}: the policy chooses {want}, recorded {d['pair']}")
            break  # what follows depends on this choice
        if d["outcome"] == "refused":
            co.exhausted.add(p)
            continue
        if d["outcome"] != "done":
            continue
        got = rows(d)
        try:
            a = co.observe(p, np.array([got[(want, o)] for o in setup.objects]))
        except KeyError:
            problems.append(f"iteration {it}: a trial of {want} is missing")
            break
        if not close(d.get("accuracy"), a):
            problems.append(f"iteration {it}: accuracy of {want} is {a}, recorded "
                            f"{d.get('accuracy')}")  # fmt: skip
        _, best = co.final()
        if best is not None and setup.pairs[best] != d.get("best_pair"):
            problems.append(f"iteration {it}: best pair is {setup.pairs[best]}, recorded "
                            f"{d.get('best_pair')}")  # fmt: skip
    return checked, problems, co, setup
