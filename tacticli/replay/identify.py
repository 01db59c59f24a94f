"""Identification replays (Xu 2013; DESIGN §6). Pure: a :class:`~tacticli.features.FeatureTable`
and seeds in, records out.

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

Seeds and intervals: :mod:`tacticli.replay` (common random numbers over seeds; 95 % percentile
bootstrap of the mean over seeds).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tacticli.beliefs import PairBeliefs
from tacticli.choices import DEFAULT_COVARIANCE
from tacticli.errors import InputError
from tacticli.explore import (
    benefit_per_second,
    choose_pair,
    expected_information_gain,
    predicted_uncertainty,
    rank,
    unbiased_benefit,
)
from tacticli.features import FeatureTable
from tacticli.replay.common import (
    Runner,
    children,
    jsonable,
    movement_name,
    sequential,
    spawn_seeds,
)
from tacticli.replay.statistics import claim_calibration, mean_interval

IDENTIFY_POLICIES = ("bayes", "random", "fixed", "infogain", "per_second")
LEARN = ("all", "wrong")


@dataclass(frozen=True)
class IdentifyData:
    """A features table prepared for identification replays.

    ``movements`` are the table's pairs and ``movement`` (N,) each row's index into them;
    ``classes`` the objects (or a task's classes) and ``object_class`` (O,) each object's class
    index; ``rows[(session, o, m)]`` row indices; ``obj`` (N,) each row's object index;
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
    covariance: str = DEFAULT_COVARIANCE
    density: str = "gaussian"
    obj: np.ndarray | None = None


def prepare_identify(
    table: FeatureTable,
    *,
    sessions: Sequence[str],
    task: str | None = None,
    covariance: str = DEFAULT_COVARIANCE,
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
        obj=obj,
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

    def draw(self, o: int, m: int, exclude: Sequence[int] = ()) -> int:
        """The next unused trial; with ``exclude`` (this presentation's rows) one not in it,
        reshuffling early if the pool holds only excluded ones."""
        key = (o, m)
        for _ in range(2):
            if not self.left.get(key):
                if key in self.left:
                    self.reused += 1
                self.left[key] = [
                    int(r) for r in self.rng.permutation(self.data.rows[(self.session, o, m)])
                ]
            left = self.left[key]
            for j in range(len(left) - 1, -1, -1):
                if left[j] not in exclude:
                    return left.pop(j)
            left.clear()
        raise AssertionError("no trial outside the presentation")  # callers check first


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


def score_movements(
    memory: _Memory,
    policy: str,
    prior: np.ndarray,
    step: int,
    durations: np.ndarray,
    rng: np.random.Generator,
    n_info_samples: int,
) -> tuple[int, np.ndarray | None]:
    """(index of the movement a policy makes next, the policy's score of every movement: U_m
    for bayes (lower is better), benefit per second, expected information gain; None for
    fixed and random); ties go to the first movement (sorted ids). The live loop
    (``tacticli.live``) makes the same choice with this."""
    names = memory.movements
    if policy == "fixed":
        return names.index(choose_pair("systematic", order=names, iteration=step)), None
    if policy == "random":
        return names.index(choose_pair("random", order=names, rng=rng)), None
    if policy == "bayes":  # Xu eq. 8 with the current posterior as P(O)
        u = predicted_uncertainty(memory.confusion, prior)
        return int(np.argmin(u)), u
    if policy == "per_second":
        b_hat = unbiased_benefit(memory.confusion, prior)
        score = benefit_per_second(b_hat, prior, durations)
        return int(np.argmax(score)), score
    gain = expected_information_gain(memory.beliefs, names, prior, rng, n_info_samples)
    return int(np.argmax(gain)), gain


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
    distinct: bool = False,
) -> tuple[int, list[int], list[int], float, int, np.ndarray]:
    """(claim class index, movement indices, rows, max posterior, reused, posteriors (S+1, K))
    of one presentation. ``distinct``: the presentation ends when the policy asks for a
    movement all of whose trials of the object it has used already (a trial's evidence counted
    twice would make the posterior overconfident)."""
    K = len(data.classes)
    lp = np.full(K, -np.log(K))
    movs: list[int] = []
    rows: list[int] = []
    trail = [lp]
    r0 = pools.reused
    while len(movs) < budget:
        m, _ = score_movements(
            memory, policy, np.exp(lp), len(movs), data.durations, rng, n_info_samples
        )
        if distinct and movs.count(m) >= len(data.rows[(pools.session, o, m)]):
            break
        r = pools.draw(o, m, rows if distinct else ())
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
    fold: int | None = None  # k-fold replays (:mod:`tacticli.replay.folds`): the test fold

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
    distinct: bool = False,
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
    mem_ss, cor_ss, test_ss, pol_test_ss, pol_cor_ss = children(seed, 5)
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
            "counts": {movement_name(m): b.counts(m).tolist() for m in data.movements},
            "weights": {
                movement_name(m): c.tolist() for m, c in zip(b.pairs_, b.weights_, strict=True)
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
                data, memory, int(o), pools, policy, prng, threshold, budget, n_info_samples,
                distinct,
            )  # fmt: skip
            truth = int(data.object_class[o])
            out.append(
                Presentation(
                    arm=arm,
                    phase=phase,
                    index=i,
                    object=data.objects[o],
                    truth=data.classes[truth],
                    claim=data.classes[claim],
                    movements=tuple(movement_name(data.movements[m]) for m in movs),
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
            {"policy": r.policy, "seed": r.seed, **({} if r.fold is None else {"fold": r.fold}),
             **p.as_dict()}
            for r in self.runs
            for p in r.presentations
        ]  # fmt: skip

    def as_dict(self, runs: bool = True) -> dict[str, Any]:
        d = self.data
        out: dict[str, Any] = {
            "protocol": "identify",
            "task": d.task or "object",
            "classes": list(d.classes),
            "movements": [movement_name(m) for m in d.movements],
            "durations_s": dict(
                zip((movement_name(m) for m in d.movements), d.durations.tolist(), strict=True)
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
                    **({} if r.fold is None else {"fold": r.fold}),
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
    and, pooled over seeds, the confusion matrix and the calibration of the final posteriors
    (:func:`tacticli.replay.statistics.claim_calibration`: the wrong-claim rate at the
    threshold with its exact (Clopper-Pearson) interval, ECE, Brier score)."""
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
            cal = _calibration(allp, data.classes)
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
                    "wrong_confident_lo": cal["wrong_claim_lo"],
                    "wrong_confident_hi": cal["wrong_claim_hi"],
                    "ece": cal["ece"],
                    "brier": cal["brier"],
                    "correction_accuracy": float(np.mean([m["accuracy"] for m in corr]))
                    if corr
                    else float("nan"),
                    "reused": pooled["reused"],
                    "confusion": pooled["confusion"],
                }
            )
    return rows


def _calibration(presentations: Sequence[Presentation], classes: Sequence[str]) -> dict[str, Any]:
    """Calibration of the presentations' final posteriors; a claim is a stop at the threshold."""
    ci = {c: i for i, c in enumerate(classes)}
    post = np.array([p.posteriors[-1] for p in presentations]).reshape(-1, len(classes))
    return claim_calibration(
        post,
        [ci[p.truth] for p in presentations],
        claimed=[p.confident for p in presentations],
    )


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
    covariance: str = DEFAULT_COVARIANCE,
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


def identify_calibration(result: IdentifyResult) -> list[tuple[str, str, dict[str, Any]]]:
    """(policy, arm, calibration) per summary row: the reliability bins of the validation
    presentations of every run (final max posterior against whether the claim was right) and
    the row's wrong-claim rate at the threshold (a claim is a stop there), ECE and Brier."""
    from tacticli.beliefs.calibration import reliability

    threshold = float(result.options.get("threshold", 0.98))
    out = []
    for s in result.summary:
        ps = [
            p
            for r in result.runs
            if r.policy == s["policy"]
            for p in r.presentations
            if p.arm == s["arm"] and p.phase == "test"
        ]
        cal = {
            "threshold": threshold,
            "claims": s["confident"],
            "wrong_claims": s["wrong_confident"],
            "wrong_claim_rate": s["wrong_confident_rate"],
            "wrong_claim_lo": s["wrong_confident_lo"],
            "wrong_claim_hi": s["wrong_confident_hi"],
            "ece": s["ece"],
            "brier": s["brier"],
            "reliability": reliability([p.max_posterior for p in ps], [p.correct for p in ps]),
        }
        out.append((s["policy"], s["arm"], cal))
    return out
