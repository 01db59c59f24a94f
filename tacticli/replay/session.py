"""A live identification session, step by step, and its offline audit (DESIGN §6, "Live
exploration"). Pure: beliefs, feature rows and decision records in, records out.

:class:`Identifier` is the state of one presentation as ``replay identify`` runs it: a uniform
prior over the beliefs' classes; the policy scores every movement with the current posterior
(:func:`tacticli.replay.identify.score_movements`, the replay's own choice) and picks one; the
trial made is encoded and multiplies in its likelihood; stop at ``threshold`` or ``budget``
movements; the claim is the arg-max class. The live loop (:mod:`tacticli.live`) drives it with
trials from the rig; :func:`replay_session` drives it with the session's recorded trials and
checks every recorded decision: the same movement chosen, the same posterior after it (to
``atol``), the same claim.

Seeds: run ``run`` of ``--seed SEED`` takes the policy stream ``replay identify`` gives that run
in ``phase`` (``test``: the validation; ``correct``: the supervised correction), so a live
session and a replay with the same seed and the same draws make the same choices.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tacticli.beliefs import PairBeliefs
from tacticli.errors import InputError
from tacticli.replay.common import children, movement_name, spawn_seeds
from tacticli.replay.identify import IDENTIFY_POLICIES, _Memory, score_movements

PHASES = ("test", "correct")


def policy_rng(seed: int, run: int = 0, phase: str = "test") -> np.random.Generator:
    """The policy's generator of run ``run`` of ``replay identify --seed seed`` in ``phase``."""
    if phase not in PHASES:
        raise InputError(f"expected one of {PHASES}, got {phase!r}", field="phase")
    kids = children(spawn_seeds(seed, run + 1)[run], 5)  # mem, cor, test, pol_test, pol_cor
    return np.random.default_rng(kids[3] if phase == "test" else kids[4])


@dataclass(frozen=True)
class Choice:
    """The policy's pick: ``index`` into the movements, its pair, and every movement's score
    (None for fixed and random)."""

    index: int
    pair: str
    scores: np.ndarray | None


class Identifier:
    """One identification at a time under fixed beliefs (module docstring)."""

    def __init__(
        self,
        beliefs: PairBeliefs,
        *,
        policy: str = "bayes",
        rng: np.random.Generator | None = None,
        threshold: float = 0.98,
        budget: int = 10,
        durations_s: Mapping[str, float] | None = None,
        n_info_samples: int = 64,
    ) -> None:
        if policy not in IDENTIFY_POLICIES:
            raise InputError(f"expected one of {IDENTIFY_POLICIES}, got {policy!r}", field="policy")
        if not 0.0 < threshold <= 1.0:
            raise InputError(f"expected a threshold in (0, 1], got {threshold}", field="threshold")
        if budget < 1:
            raise InputError("expected a budget of at least 1", field="budget")
        self.movements = sorted(str(p) for p in beliefs.pairs_)
        self.memory = _Memory(beliefs, self.movements)
        self.classes = [str(c) for c in beliefs.classes_]
        self.policy = policy
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.threshold = threshold
        self.budget = budget
        dur = durations_s or {}
        self.durations = np.array(
            [float(dur.get(m, dur.get(movement_name(m), np.nan))) for m in self.movements]
        )
        timed = np.isfinite(self.durations) & (self.durations > 0)
        if policy == "per_second" and not np.all(timed):
            raise InputError(
                "the per_second policy needs every movement's duration_s in the beliefs' meta",
                field="durations_s",
            )
        self.n_info_samples = n_info_samples
        self.begin()

    def begin(self) -> None:
        """A new presentation: uniform prior, no movement made."""
        K = len(self.classes)
        self.log_post = np.full(K, -np.log(K))
        self.steps = 0

    @property
    def posterior(self) -> np.ndarray:
        return np.exp(self.log_post)

    @property
    def max_posterior(self) -> float:
        return float(np.exp(self.log_post.max()))

    @property
    def claim(self) -> str:
        return self.classes[int(np.argmax(self.log_post))]

    @property
    def done(self) -> bool:
        return self.steps >= self.budget or self.max_posterior >= self.threshold

    def choose(self) -> Choice:
        i, scores = score_movements(
            self.memory,
            self.policy,
            self.posterior,
            self.steps,
            self.durations,
            self.rng,
            self.n_info_samples,
        )
        return Choice(i, self.movements[i], scores)

    def observe(self, choice: Choice, x: np.ndarray) -> np.ndarray:
        """Multiply in the likelihood of the trial made for ``choice``; the new posterior."""
        x = np.asarray(x, float).reshape(1, -1)
        self.log_post = self.memory.beliefs.log_posterior(x, choice.pair, log_prior=self.log_post)[
            0
        ]
        self.steps += 1
        return self.posterior

    def skip(self) -> None:
        """A movement that failed: it counts against the budget, the posterior stays."""
        self.steps += 1

    def learn(self, X: np.ndarray, labels: Sequence[str], pairs: Sequence[str]) -> None:
        self.memory.learn(
            np.asarray(X, float),
            np.asarray(list(labels), dtype=object),
            np.asarray(list(pairs), dtype=object),
        )


def top_scores(choice: Choice, movements: Sequence[str], policy: str, n: int = 5) -> list[dict]:
    """The ranking's best ``n`` entries, best first: ``[{"pair", "score"}]``."""
    if choice.scores is None:
        return [{"pair": choice.pair, "score": None}]
    s = np.asarray(choice.scores, float)
    order = np.argsort(s, kind="stable") if policy == "bayes" else np.argsort(-s, kind="stable")
    return [{"pair": movements[i], "score": float(s[i])} for i in order[:n]]


def replay_session(
    beliefs: PairBeliefs,
    decisions: Sequence[Mapping[str, Any]],
    features: Mapping[str, np.ndarray],
    *,
    atol: float = 1e-9,
) -> tuple[int, list[str]]:
    """Re-run a live session's decisions; (decisions checked, one line per one that differs).

    ``decisions`` are the ``/tacticli/decision`` records in order; ``features`` maps a trial id
    to its encoded row. The policy, seed, run, phase, threshold and budget are the recorded
    ones. A supervised session learned from the operator's answers as it went: give the beliefs
    as they were before it (the live loop keeps them as ``<beliefs>.before-<session>``); the
    same trials join memory here at the same decisions.
    """
    if not decisions:
        raise InputError("the session holds no decisions", field="/tacticli/decision")
    first = decisions[0]
    ident = Identifier(
        beliefs,
        policy=str(first["policy"]),
        rng=policy_rng(int(first["seed"]), int(first.get("run", 0)), str(first["phase"])),
        threshold=float(first["threshold"]),
        budget=int(first["budget"]),
        durations_s=first.get("durations_s") or {},
        n_info_samples=int(first.get("n_info_samples", 64)),
    )
    problems: list[str] = []
    presentation = None
    made: list[tuple[np.ndarray, str]] = []
    if first.get("half_life"):
        ident.memory.decay(0.5 ** (1.0 / float(first["half_life"])))
    for d in decisions:
        where = f"presentation {d['presentation']} step {d['step']}"
        if d["presentation"] != presentation:
            presentation = d["presentation"]
            ident.begin()
            made = []
        choice = ident.choose()
        if choice.pair != d["pair"]:
            problems.append(f"{where}: chose {choice.pair}, the session chose {d['pair']}")
            break  # every later choice depends on this one
        if d["outcome"] != "done":
            ident.skip()
            continue
        x = features.get(d["trial_id"])
        if x is None:
            problems.append(f"{where}: trial {d['trial_id']} is not in the session")
            break
        post = ident.observe(choice, x)
        made.append((np.asarray(x, float), choice.pair))
        want = np.array([d["posterior_after"][c] for c in ident.classes])
        if not np.allclose(post, want, rtol=0, atol=atol):
            k = int(np.argmax(np.abs(post - want)))
            problems.append(
                f"{where}: posterior of {ident.classes[k]} is {post[k]:.6g}, "
                f"the session recorded {want[k]:.6g}"
            )
        claim = ident.claim if ident.done else None
        if claim != d.get("claim"):
            problems.append(f"{where}: claim {claim}, the session recorded {d.get('claim')}")
        if d.get("learned"):  # supervised: the presentation's trials joined memory
            ident.learn(np.array([m[0] for m in made]), [d["answer"]] * len(made),
                        [m[1] for m in made])  # fmt: skip
    return len(decisions), problems
