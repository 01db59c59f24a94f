"""Live identification (Xu 2013 online) over a serial port with a TSF command channel.

Per presentation: the :class:`~tacticli.replay.session.Identifier` (the same policy code as
``replay identify``) picks a movement; the host sends "perform movement" (PROTOCOL.md, type
0x30, with the presentation's index) and records the trial the bridge streams exactly as
``acquire serial --trigger event`` does (the same :class:`~tacticli.rig.serial.Acquisition`:
frames written as they arrive, flushed about once a second); the trial is encoded with the
encoder saved in the beliefs, from its frames on the device clock (the times ``publish_time``
keeps), and the posterior updated; until the threshold or the budget; then the claim. Every
step is one JSON record on ``/tacticli/decision`` (:data:`DECISION_SCHEMA`).

A movement the bridge refuses or reports failed, or that sees no ``done`` within its duration
plus ``timeout_s`` (then ``abort`` is sent and the trial kept, flagged incomplete), is recorded
as such and counts against the budget; a presentation ends early when the policy asks again for
a movement the rig refused (its posterior has not changed, so it would ask for ever). A
presentation in which the rig refuses every movement (the world has no object left to present)
ends the session, as does one in which every movement timed out; its decisions stay recorded.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.live.rig import (  # noqa: F401  (re-exported: their home before the split)
    CommandChannel,
    Operator,
    Quit,
    RigLink,
    RobotCommand,
    _json,
    beliefs_encoder,
    drain,
    movements_of,
    session_running,
    trial_from_frames,
)
from tacticli.records import NO_MORPHOLOGY, Morphology, Trial, split_pair
from tacticli.replay.session import Identifier, policy_rng, top_scores
from tacticli.rig import serial as acq
from tacticli.rig.observe import Observer, SessionInfo

DECISION_TOPIC = "/tacticli/decision"
DECISION_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "tacticli.Decision",
    "description": "One movement of a live identification: what the policy chose and why, "
    "what the rig did, and the posterior before and after.",
    "type": "object",
    "required": [
        "session",
        "presentation",
        "step",
        "policy",
        "seed",
        "run",
        "phase",
        "threshold",
        "budget",
        "pair",
        "movement",
        "ranking",
        "posterior_before",
        "posterior_after",
        "outcome",
        "trial_id",
        "claim",
    ],
    "properties": {
        "session": {"type": "string"},
        "presentation": {"type": "integer", "minimum": 0},
        "step": {"type": "integer", "minimum": 0},
        "policy": {"enum": ["bayes", "random", "fixed", "infogain", "per_second"]},
        "seed": {"type": "integer"},
        "run": {"type": "integer", "minimum": 0},
        "phase": {"enum": ["test", "correct"]},
        "threshold": {"type": "number"},
        "budget": {"type": "integer", "minimum": 1},
        "n_info_samples": {"type": "integer"},
        "half_life": {"type": ["number", "null"]},
        "durations_s": {"type": "object", "additionalProperties": {"type": ["number", "null"]}},
        "pair": {"type": "string"},
        "movement": {"type": "object"},
        "ranking": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["pair", "score"],
                "properties": {"pair": {"type": "string"}, "score": {"type": ["number", "null"]}},
            },
        },
        "posterior_before": {"type": "object", "additionalProperties": {"type": "number"}},
        "posterior_after": {"type": "object", "additionalProperties": {"type": "number"}},
        "outcome": {"enum": ["done", "failed", "refused", "timeout"]},
        "reason": {"type": "string"},
        "rig": {"type": ["object", "null"]},
        "trial_id": {"type": ["string", "null"]},
        "claim": {"type": ["string", "null"]},
        "confident": {"type": "boolean"},
        "answer": {"type": ["string", "null"]},
        "learned": {"type": "boolean"},
        "overhead_ms": {"type": "number"},
    },
}


@dataclass(frozen=True)
class LiveOptions:
    """How a live identification runs (``replay identify``'s names and defaults)."""

    policy: str = "bayes"
    threshold: float = 0.98
    budget: int = 10
    seed: int = 0
    run: int = 0
    phase: str = "test"
    n_info_samples: int = 64
    presentations: int | None = None
    timeout_s: float = 10.0
    learn: str = "all"
    half_life: float | None = None


@dataclass
class LiveResult:
    """What a live session did: one row per presentation, and why it stopped."""

    path: str
    presentations: list[dict[str, Any]] = field(default_factory=list)
    stopped: str = "done"
    reason: str = ""
    trials: int = 0
    overhead_ms: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        p = self.presentations
        known = [r for r in p if r.get("truth") is not None]
        return {
            "path": self.path,
            "presentations": len(p),
            "trials": self.trials,
            "movements": float(np.mean([r["n_movements"] for r in p])) if p else None,
            "accuracy": float(np.mean([r["claim"] == r["truth"] for r in known]))
            if known
            else None,
            "confident": sum(r["confident"] for r in p),
            "wrong_confident": sum(r["confident"] and r["claim"] != r["truth"] for r in known),
            "stopped": self.stopped,
            "reason": self.reason,
            "overhead_ms_median": float(np.median(self.overhead_ms)) if self.overhead_ms else None,
        }


class Supervisor:
    """After each claim, asks the operator for the truth: Enter if the claim is right, or the
    true class. End of input: no answer (nothing learned)."""

    def __init__(self, stdin: Any, out: Callable[[str], Any]) -> None:
        self.stdin = stdin
        self.out = out

    def ask(self, claim: str, p: float, classes: Sequence[str], presentation: int) -> str | None:
        while True:
            self.out(
                f"[presentation {presentation}] claim: {claim} (p={p:.4f}) — "
                "Enter if right, or the true class > "
            )
            line = self.stdin.readline()
            if not line:
                return None
            answer = line.strip()
            if answer == "":
                return claim
            if answer in classes:
                return answer
            self.out(f"unknown class {answer!r}; expected one of {', '.join(classes)}\n")


def explore_identify(
    port: str | Any,
    output: str | Path,
    beliefs_path: str | Path,
    *,
    sensor: str,
    session: str,
    options: LiveOptions | None = None,
    baud: int = 921600,
    status: Callable[[str], Any] | None = None,
    on_presentation: Callable[[dict[str, Any]], Any] | None = None,
    mover: Any = None,
    trigger: acq.Trigger | None = None,
    supervisor: Any = None,
    observer: Observer | None = None,
) -> LiveResult:
    """Identify objects live on the rig at ``port`` (module docstring); the session goes to
    ``output`` (MCAP: trials and ``/tacticli/decision``). ``mover`` (a :class:`RobotCommand` or
    an :class:`Operator`) makes the movements instead of the command channel; trials are then
    cut by ``trigger`` (default: the rig's trial events). ``supervisor`` (a :class:`Supervisor`)
    asks for the truth after each claim; the presentation's trials then join the memory
    (``options.learn``: every time, or only when the claim was wrong), journalled and saved
    (:mod:`tacticli.live.memory`); the beliefs as they were before the session are kept as
    ``<beliefs>.before-<session>`` for ``replay session``. ``observer`` (the live view,
    :mod:`tacticli.rig.observe`) sees every frame, trial and decision as it happens."""
    from tacticli.beliefs import read_beliefs
    from tacticli.store import SessionWriter

    opt = options or LiveOptions()
    memory = None
    if supervisor is not None:
        from tacticli.beliefs import write_beliefs
        from tacticli.live.memory import open_memory

        memory, _ = open_memory(beliefs_path)
        p = Path(beliefs_path)
        write_beliefs(p.with_name(f"{p.name}.before-{session}{p.suffix}"), memory.beliefs,
                      **memory.meta)  # fmt: skip
        beliefs, meta = memory.beliefs, memory.meta
    else:
        beliefs, meta = read_beliefs(beliefs_path)
    encoder = beliefs_encoder(meta, beliefs_path)
    durations = dict(meta.get("durations_s") or {})
    task = meta.get("task")
    ident = Identifier(
        beliefs,
        policy=opt.policy,
        rng=policy_rng(opt.seed, opt.run, opt.phase),
        threshold=opt.threshold,
        budget=opt.budget,
        durations_s=durations,
        n_info_samples=opt.n_info_samples,
    )
    moves = movements_of(meta, ident.movements)
    if memory is not None and opt.half_life is not None:
        memory.decay(0.5 ** (1.0 / opt.half_life), learn=ident.memory.decay)
    ser = acq.open_port(port, baud) if isinstance(port, str) else port
    reader = acq.PortReader(ser, acq.make_parser("tsf"))
    md = {
        "sensor": sensor,
        "source": f"serial:{port if isinstance(port, str) else getattr(port, 'port', 'port')}",
        "baud": str(baud),
        "trigger": "event",
        "live": "identify",
        "beliefs": str(beliefs_path),
        "policy": opt.policy,
        "seed": str(opt.seed),
    }
    writer = SessionWriter(output, metadata=md)
    rec = acq.Acquisition(reader, writer, [], sensor=sensor, session=session, status=status,
                          trigger=trigger or acq.Trigger("event"), source=md["source"],
                          observer=observer)  # fmt: skip
    chan = CommandChannel(ser)
    result = LiveResult(path=str(output))
    link = RigLink(rec, chan, mover=mover, timeout_s=opt.timeout_s)
    if observer is not None:
        observer.on_start(
            SessionInfo("identify", sensor, session, path=str(output), classes=tuple(ident.classes),
                        pairs=tuple(ident.movements), threshold=opt.threshold,
                        extra={"policy": opt.policy, "budget": opt.budget})
        )  # fmt: skip
    n_trial = 0
    cls = ident.classes
    with session_running(reader, writer, ser, result, close_port=isinstance(port, str)):
        presentation = 0
        t_last = None  # when the last trial's frames were in (the loop's overhead starts)
        while opt.presentations is None or presentation < opt.presentations:
            ident.begin()
            row: dict[str, Any] = {
                "presentation": presentation,
                "movements": [],
                "outcomes": [],
                "truth": None,
            }
            refused: set[str] = set()
            made: list[tuple[str, np.ndarray, str]] = []
            while not ident.done:
                before = ident.posterior
                choice = ident.choose()
                mov = moves[choice.pair]
                _, morph = split_pair(choice.pair)
                cmd = {
                    "movement": mov.id,
                    "kind": mov.kind,
                    "params": dict(mov.params),
                    "morphology": morph,
                    "presentation": presentation,
                }
                overhead = None if t_last is None else (time.perf_counter() - t_last) * 1e3
                n_trial += 1
                trial_id = f"{session}-{n_trial:03d}"
                spec = acq.TrialSpec("unknown", mov, Morphology(morph or NO_MORPHOLOGY))
                outcome, reason, rig, frames = link.perform(mov, morph, cmd, spec, trial_id,
                                                            presentation)  # fmt: skip
                recorded = bool(rec.result.trials) and rec.result.trials[-1] == trial_id
                if not recorded:
                    n_trial -= 1
                t_last = time.perf_counter()
                if outcome == "done":
                    header = Trial(trial_id, sensor, "unknown", mov, Morphology(morph),
                                   session=session)  # fmt: skip
                    trial = trial_from_frames(header, frames, rec.clock)
                    x = encoder.transform([trial]).X[0]
                    after = ident.observe(choice, x)
                    result.trials += 1
                else:
                    ident.skip()
                    after = ident.posterior
                claim = ident.claim if ident.done else None
                if outcome == "done":
                    made.append((trial_id, x, choice.pair))
                answer, learned = None, False
                if claim is not None and supervisor is not None:
                    answer = supervisor.ask(claim, ident.max_posterior, cls, presentation)
                    learned = bool(
                        answer is not None and made and (opt.learn == "all" or answer != claim)
                    )
                decision = {
                    "session": session,
                    "presentation": presentation,
                    "step": ident.steps - 1,
                    "policy": opt.policy,
                    "seed": opt.seed,
                    "run": opt.run,
                    "phase": opt.phase,
                    "threshold": opt.threshold,
                    "budget": opt.budget,
                    "n_info_samples": opt.n_info_samples,
                    "half_life": opt.half_life if memory is not None else None,
                    "durations_s": {k: _num(v) for k, v in durations.items()},
                    "pair": choice.pair,
                    "movement": mov.to_dict(),
                    "ranking": top_scores(choice, ident.movements, opt.policy),
                    "posterior_before": dict(zip(cls, before.tolist(), strict=True)),
                    "posterior_after": dict(zip(cls, after.tolist(), strict=True)),
                    "outcome": outcome,
                    "reason": reason,
                    "rig": rig,
                    "trial_id": trial_id if recorded else None,
                    "claim": claim,
                    "confident": bool(claim is not None and ident.max_posterior >= opt.threshold),
                    "answer": answer,
                    "learned": learned,
                }
                if overhead is not None:
                    decision["overhead_ms"] = overhead
                    result.overhead_ms.append(overhead)
                writer.write_record(
                    DECISION_TOPIC, "tacticli.Decision", DECISION_SCHEMA, time.time_ns(), decision
                )
                if observer is not None:
                    observer.on_decision(decision)
                if learned:
                    assert memory is not None
                    entry = {"session": session, "presentation": presentation, "label": answer,
                             "trials": [m[0] for m in made], "pairs": [m[2] for m in made],
                             "X": [np.asarray(m[1], float).tolist() for m in made]}  # fmt: skip
                    memory.add(entry, learn=ident.learn)
                if answer is not None:
                    row["truth"] = answer
                row["movements"].append(choice.pair)
                row["outcomes"].append(outcome)
                if rig and row["truth"] is None:
                    row["truth"] = _truth(rig, task)
                if outcome == "refused":
                    if choice.pair in refused:
                        break  # asked again for what it refused: it would refuse for ever
                    refused.add(choice.pair)
            if all(o == "refused" for o in row["outcomes"]):
                # the rig refused every movement: the world has nothing (more) to present
                result.stopped, result.reason = "refused", reason
                break
            if all(o == "timeout" for o in row["outcomes"]):
                result.stopped, result.reason = "no answer", "every movement timed out"
                break
            row.update(
                claim=ident.claim,
                n_movements=len(row["movements"]),
                max_posterior=ident.max_posterior,
                confident=ident.max_posterior >= opt.threshold,
            )
            result.presentations.append(row)
            if on_presentation is not None:
                on_presentation(row)
            presentation += 1
    if observer is not None:
        observer.on_end(result.summary())
    return result


def _truth(rig: Mapping[str, Any], task: str | None) -> str | None:
    """What the rig says it presented, as a class of the beliefs' task."""
    if task and task != "object":
        labels = rig.get("labels")
        return str(labels[task]) if isinstance(labels, dict) and task in labels else None
    obj = rig.get("object")
    return None if obj is None else str(obj)


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and np.isfinite(v) else None
