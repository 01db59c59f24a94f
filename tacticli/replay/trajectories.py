"""Replays of one seed's draws from per-pair trajectories (the speed of ``replay coopt``).

In a co-optimisation replay (:mod:`tacticli.replay.coopt`) a pair's beliefs, its held-out
beliefs and so its held-out accuracy and its B̂ depend on that pair's own trials only, and the
draws fix in advance which trials those are (:func:`~tacticli.replay.cooptimiser.
coopt_draw_order`, the same for every policy of a seed). What a policy decides is only the
order in which pairs get their next trial. So the state of every pair after its m-th trial per
object, the *trajectory*, can be computed once per seed for all policies, and level by level:
level m adds the m-th trial of every pair that has one in one ``partial_fit`` (and one for the
held-out beliefs), then derives, scores and tests all those pairs at once.

:class:`PairTrajectories` does that, a level when a policy first needs it;
:class:`ReplayedCooptimiser` is the :class:`~tacticli.replay.cooptimiser.Cooptimiser` that
reads its accuracies and scores from there instead of updating beliefs of its own. Every
number is the one the step-by-step replay computes: sums per (pair, class) add the same rows
in the same order (:func:`tacticli.beliefs.statistics.add_rows`), and the densities, the
log-likelihoods and the ranking treat every pair on its own (tests/test_replay.py compares the
two replays to the bit).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from tacticli.beliefs import PairBeliefs
from tacticli.explore import RankedPair, rank
from tacticli.replay.cooptimiser import Cooptimiser, _HeldOut, combination_accuracy


class PairTrajectories:
    """Every pair's held-out accuracy and scores (:class:`~tacticli.explore.RankedPair`, n = 1)
    after m trials per object, for one seed's draws.

    ``pairs``, ``classes``, ``object_class``, ``combos`` as for
    :class:`~tacticli.replay.cooptimiser.Cooptimiser`; ``X`` (N, D) the table's rows;
    ``draws[p][o]`` the rows of pair p and object o in the order they are drawn; ``test`` per
    pair (features, labels, combination indices) of the held-out trials
    (:func:`~tacticli.replay.coopt.recorded_test`). Levels are computed on demand, all pairs
    at once.
    """

    def __init__(
        self,
        pairs: Sequence[str],
        classes: Sequence[str],
        object_class: Sequence[int],
        combos: np.ndarray,
        X: np.ndarray,
        draws: Sequence[Sequence[np.ndarray]],
        test: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
        *,
        covariance: str,
        density: str = "gaussian",
    ) -> None:
        self.pairs = tuple(pairs)
        self.classes = tuple(classes)
        self.X = X
        self.draws = draws
        self.test = test
        self.covariance, self.density = covariance, density
        self.labels = np.asarray(self.classes, dtype=object)[np.asarray(object_class, int)]
        self.n_objects = len(self.labels)
        self.depth = np.array([min(len(r) for r in rp) for rp in draws])
        self.held = _HeldOut(self.pairs, self.classes, self.n_objects, combos,
                             covariance=covariance, density=density, test=test)  # fmt: skip
        self.beliefs: PairBeliefs | None = None
        P, top = len(self.pairs), int(self.depth.max(initial=0))
        self._accuracy = np.full((P, top + 1), np.nan)
        self._scored: list[dict[int, RankedPair]] = [{} for _ in range(P)]
        self.level = 0

    def accuracy(self, p: int, m: int) -> float:
        """Pair ``p``'s held-out accuracy with ``m`` trials per object."""
        self._reach(m)
        return float(self._accuracy[p, m])

    def scored(self, p: int, m: int) -> RankedPair:
        """Pair ``p``'s :func:`~tacticli.explore.rank` entry (n = 1) with ``m`` trials per
        object."""
        self._reach(m)
        return self._scored[p][m]

    def _reach(self, m: int) -> None:
        if m > int(self.depth.max(initial=0)) or m < 1:
            raise ValueError(f"no pair has {m} trials per object")
        while self.level < m:
            self._advance()

    def _advance(self) -> None:
        """Level m = level + 1: the m-th trial per object of every pair that has one."""
        m = self.level + 1
        n = self.n_objects
        U = np.flatnonzero(self.depth >= m)
        rows = np.array([self.draws[p][o][m - 1] for p in U.tolist() for o in range(n)])
        X = np.asarray(self.X[rows], float)
        y = np.tile(self.labels, len(U))
        pair = np.repeat(U, n)
        names = np.asarray(self.pairs, dtype=object)[pair]
        if self.beliefs is None:
            self.beliefs = PairBeliefs(
                covariance=self.covariance, density=self.density, classes=list(self.classes)
            ).fit(X, y, names)
        else:
            self.beliefs.partial_fit(X, y, names)
        self.held.add(X, y, pair, np.tile(np.arange(n), len(U)))
        self._accuracy[U, m] = self._accuracies(U)
        at = {q: i for i, q in enumerate(self.pairs)}
        for r in rank(self.beliefs, pairs=[self.pairs[p] for p in U.tolist()]):
            self._scored[at[r.pair]][m] = r
        self.level = m

    def _accuracies(self, U: np.ndarray) -> list[float]:
        """Held-out accuracies of pairs ``U``: one log-likelihood call over all their tests."""
        held = self.held
        tests = [self.test[p] for p in U.tolist()]
        X = np.concatenate([t[0] for t in tests])
        names = np.concatenate([held.names[p][t[2]] for p, t in zip(U, tests, strict=True)])
        ll = held.beliefs.log_likelihood(X, names)
        ends = np.cumsum([len(t[0]) for t in tests]).tolist()
        C = held.held.shape[1]
        out, lo = [], 0
        for (_, y, cc), hi in zip(tests, ends, strict=True):
            out.append(combination_accuracy(held.beliefs.classes_, ll[lo:hi], y, cc, C))
            lo = hi
        return out


class ReplayedCooptimiser(Cooptimiser):
    """A :class:`~tacticli.replay.cooptimiser.Cooptimiser` whose pairs follow ``trajectories``
    (:class:`PairTrajectories` of the same pairs, classes, combinations and draws): the same
    choices, accuracies and rankings, with no beliefs of its own (``beliefs`` stays None, so
    the infogain policy, which samples from them, cannot be replayed this way)."""

    def __init__(self, *args: Any, trajectories: PairTrajectories, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.policy == "infogain":
            raise ValueError("the infogain policy samples from the beliefs themselves")
        self.trajectories = trajectories

    def _initial(self, X: np.ndarray) -> None:
        pass

    def _update(
        self, p: int, X: np.ndarray, y: np.ndarray, pair: np.ndarray, obj: np.ndarray
    ) -> None:
        pass

    def _accuracy_now(self, p: int) -> float:
        return self.trajectories.accuracy(p, int(self.used[p]))

    def _score(self, names: list[str]) -> list[RankedPair]:
        idx = [self.pairs.index(q) for q in names]
        return [self.trajectories.scored(p, int(self.used[p])) for p in idx]
