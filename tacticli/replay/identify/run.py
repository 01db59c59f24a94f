"""One identification replay (:func:`identify_run`): the phases' trial pools, the memory, the
policies' choice of movement and each presentation until the threshold or the budget."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from tacticli.beliefs import PairBeliefs
from tacticli.errors import InputError
from tacticli.explore import (
    benefit_per_second,
    choose_pair,
    expected_information_gain,
    predicted_uncertainty,
    rank,
    unbiased_benefit,
)
from tacticli.replay.common import (
    children,
    movement_name,
)
from tacticli.replay.identify.records import (
    IDENTIFY_POLICIES,
    LEARN,
    IdentifyData,
    IdentifyRun,
    Presentation,
)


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
