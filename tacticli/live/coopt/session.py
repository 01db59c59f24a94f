"""The live co-optimisation loop (:func:`explore_coopt`; the protocol is
:mod:`tacticli.live.coopt`'s) and its restart from a session file."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.errors import InputError
from tacticli.live.coopt.mounts import RigMount
from tacticli.live.coopt.records import (
    COOPT_DECISION_SCHEMA,
    ROW_KEYS,
    CooptOptions,
    CooptResult,
)
from tacticli.live.identify import DECISION_TOPIC
from tacticli.live.rig import (
    CommandChannel,
    RigLink,
    beliefs_encoder,
    movements_of,
    session_running,
    trial_from_frames,
)
from tacticli.records import Morphology, Trial, split_pair
from tacticli.rig import serial as acq
from tacticli.rig.observe import Observer, SessionInfo


def grid_pairs(
    grid: Mapping[str, Any] | None, known: Sequence[str], where: str = "grid"
) -> list[str]:
    """The pairs a grid names, among ``known`` (the encoder's): ``pairs`` (a list), or
    ``movements`` and/or ``morphologies`` (every known pair of those); None: every known pair."""
    known = sorted(str(p) for p in known)
    if grid is None:
        return known
    if not isinstance(grid, Mapping) or not set(grid) <= {"pairs", "movements", "morphologies"}:
        raise InputError(
            "expected a mapping with pairs, or movements and morphologies", path=where, field="grid"
        )

    def strs(key: str) -> list[str] | None:
        v = grid.get(key)
        if v is None:
            return None
        if not isinstance(v, list) or not v:
            raise InputError("expected a non-empty list", path=where, field=key)
        return [str(x) for x in v]

    if (ps := strs("pairs")) is not None:
        unknown = sorted(set(ps) - set(known))
        if unknown:
            raise InputError(
                f"pair(s) {unknown} are not in the beliefs' encoder", path=where, field="pairs"
            )
        return sorted(set(ps))
    movs, morphs = strs("movements"), strs("morphologies")
    out = [
        p
        for p in known
        if (movs is None or split_pair(p)[0] in movs)
        and (morphs is None or split_pair(p)[1] in morphs)
    ]
    if not out:
        raise InputError(
            "no pair of the beliefs' encoder is in the grid", path=where, field="movements"
        )
    return out


def explore_coopt(
    port: str | Any,
    output: str | Path,
    beliefs_path: str | Path,
    *,
    sensor: str,
    session: str,
    objects: Sequence[tuple[str, Mapping[str, str]]],
    task: str | None = None,
    grid: Mapping[str, Any] | None = None,
    grid_path: str = "grid",
    options: CooptOptions | None = None,
    baud: int = 921600,
    status: Callable[[str], Any] | None = None,
    on_iteration: Callable[[dict[str, Any]], Any] | None = None,
    mover: Any = None,
    mounter: Any = None,
    trigger: acq.Trigger | None = None,
    observer: Observer | None = None,
    resume: str | Path | None = None,
) -> CooptResult:
    """Co-optimise morphology and action live on the rig at ``port`` (module docstring); the
    session goes to ``output`` (MCAP: labelled trials and ``/tacticli/decision``). The encoder
    (and the task, unless given) comes from ``beliefs_path``; ``objects`` are (name, labels).
    ``resume``: the file of a session that stopped (recovered, if it was killed): its trials
    and decisions are re-run (they must re-run exactly) and copied into ``output``, and the
    session carries on from its last finished iteration to ``options.iterations``; finished
    trials no decision used yet (an iteration or initial belief cut short) are used where the
    protocol asks for that pair and object again, before the rig is."""
    from tacticli.beliefs import read_beliefs
    from tacticli.replay.cooptimiser import Cooptimiser, coopt_seed, coopt_setup
    from tacticli.store import SessionWriter

    opt = options or CooptOptions()
    beliefs, meta = read_beliefs(beliefs_path)
    encoder = beliefs_encoder(meta, beliefs_path)
    task = task or meta.get("task")
    if not task:
        raise InputError("give the task whose classes to separate", field="--task")
    setup = coopt_setup(objects, task, grid_pairs(grid, beliefs.pairs_, grid_path))
    moves = movements_of(meta, setup.pairs)
    durations = [moves[p].duration_s if moves[p].duration_s > 0 else 1.0 for p in setup.pairs]
    _, pol_rng = coopt_seed(opt.seed, opt.run)
    co = Cooptimiser(
        setup.pairs,
        setup.classes,
        setup.object_class,
        setup.combos,
        policy=opt.policy,
        rng=pol_rng,
        sweep=opt.sweep,
        n_info_samples=opt.n_info_samples,
        covariance=opt.covariance,
        density=opt.density,
        per_second=opt.per_second,
        durations_s=durations,
        morphologies=setup.morphologies,
        change_s=opt.change_s,
    )
    prior = None if resume is None else _restart(resume, encoder, opt, setup)
    pending = {} if prior is None else prior[3]
    if mounter is None:
        mounter = RigMount()
    ser = acq.open_port(port, baud) if isinstance(port, str) else port
    reader = acq.PortReader(ser, acq.make_parser("tsf"))
    src = f"serial:{port if isinstance(port, str) else getattr(port, 'port', 'port')}"
    md = {
        "sensor": sensor,
        "source": src,
        "baud": str(baud),
        "trigger": "event",
        "live": "coopt",
        "beliefs": str(beliefs_path),
        "policy": opt.policy,
        "seed": str(opt.seed),
        "task": task,
    }
    writer = SessionWriter(output, metadata=md)
    rec = acq.Acquisition(
        reader,
        writer,
        [],
        sensor=sensor,
        session=session,
        status=status,
        trigger=trigger or acq.Trigger("event"),
        source=src,
        observer=observer,
    )
    link = RigLink(rec, CommandChannel(ser), mover=mover, timeout_s=opt.timeout_s)
    result = CooptResult(path=str(output), task=task)
    P, n_obj = len(setup.pairs), len(setup.objects)
    state = {"n": 0, "presentation": 0, "mounted": None}
    options_doc: dict[str, Any] = {
        k: getattr(opt, k)
        for k in (
            "sweep",
            "n_info_samples",
            "covariance",
            "density",
            "per_second",
            "change_s",
            "iterations",
        )
    }
    options_doc["durations_s"] = durations

    def need(morph: str) -> bool:
        if morph == state["mounted"]:
            return False
        mounter.mount(morph, state["mounted"])
        state["mounted"] = morph
        result.mounts += 1
        return True

    def touch(p: int, o: int) -> tuple[dict[str, Any], np.ndarray | None]:
        """One trial of object ``o`` under pair ``p``, retried after a failure or timeout."""
        pair = setup.pairs[p]
        mov, morph = moves[pair], setup.morphologies[p]
        name = setup.objects[o]
        if pending.get((pair, name)):  # recorded before a restart and not used yet: reuse it
            tid, x = pending[(pair, name)].pop(0)
            result.trials += 1
            return {"pair": pair, "object": name, "outcome": "done", "reason": "",
                    "trial_id": tid, "reused": True}, x  # fmt: skip
        for _ in range(opt.retries + 1):
            state["n"] += 1
            trial_id = f"{session}-{state['n']:04d}"
            cmd = {
                "movement": mov.id,
                "kind": mov.kind,
                "params": dict(mov.params),
                "morphology": morph,
                "object": name,
                "presentation": state["presentation"],
            }
            spec = acq.TrialSpec(name, mov, Morphology(morph), labels=setup.labels[o])
            outcome, reason, _, frames = link.perform(
                mov, morph, cmd, spec, trial_id, state["presentation"]
            )
            state["presentation"] += 1
            recorded = bool(rec.result.trials) and rec.result.trials[-1] == trial_id
            if not recorded:
                state["n"] -= 1
            entry = {
                "pair": pair,
                "object": name,
                "outcome": outcome,
                "reason": reason,
                "trial_id": trial_id if recorded else None,
            }
            if outcome == "done":
                header = Trial(
                    trial_id,
                    sensor,
                    name,
                    mov,
                    Morphology(morph),
                    labels=dict(setup.labels[o]),
                    session=session,
                )
                x = encoder.transform([trial_from_frames(header, frames, rec.clock)]).X[0]
                result.trials += 1
                result.robot_s += mov.duration_s
                return entry, x
            if outcome == "refused":
                return entry, None
        return entry, None

    def record(doc: dict[str, Any]) -> None:
        writer.write_record(
            DECISION_TOPIC, "tacticli.CooptDecision", COOPT_DECISION_SCHEMA, time.time_ns(), doc
        )
        if observer is not None:  # the live view: iterations on its movement timeline
            observer.on_decision({**doc, "step": doc["iteration"]})

    if observer is not None:
        observer.on_start(
            SessionInfo("coopt", sensor, session, path=str(output), classes=setup.classes,
                        pairs=setup.pairs, extra={"policy": opt.policy, "task": task,
                                                  "iterations": opt.iterations})
        )  # fmt: skip
    base = {
        "kind": "coopt",
        "session": session,
        "policy": opt.policy,
        "seed": opt.seed,
        "run": opt.run,
    }
    with session_running(reader, writer, ser, result, close_port=isinstance(port, str)):
        if prior is not None:  # a restarted session: what it had done is copied over
            old_trials, old, co_prior, _ = prior
            for tr in old_trials:
                writer.write_trial(tr)
            for d in old:
                record(d)
            last = old[-1] if old else {}
            state.update(n=len(old_trials), presentation=len(old_trials),
                         mounted=last.get("mounted"))  # fmt: skip
            if co_prior is not None:
                co = co_prior
        stop: dict[str, Any] | None = None  # a touch that ended the session in the initial belief
        if prior is None or prior[2] is None:
            # the initial belief: every pair once per object, one mount per morphology
            X0: list[list[np.ndarray | None]] = [[None] * n_obj for _ in range(P)]
            entries: list[dict[str, Any]] = []
            for m in dict.fromkeys(setup.morphologies):
                need(m)
                for p in (i for i in range(P) if setup.morphologies[i] == m):
                    for o in range(n_obj):
                        entry, x = touch(p, o)
                        entries.append(entry)
                        if x is None:
                            stop = entry
                            break
                        X0[p][o] = x
                    if stop:
                        break
                if stop:
                    break
            if stop is not None:
                result.stopped = stop["outcome"]
                result.reason = (
                    f"initial belief: {stop['pair']} on {stop['object']}: {stop['reason']}"
                )
                record(
                    {
                        **base,
                        "iteration": 0,
                        "pair": None,
                        "trials": entries,
                        "outcome": stop["outcome"],
                        "accuracy": None,
                        "mounted": state["mounted"],
                        "changed": False,
                        "mounts": result.mounts,
                    }
                )
            else:
                initial = co.start(np.array(X0, dtype=float))
                result.initial_accuracy = dict(zip(setup.pairs, initial.tolist(), strict=True))
                record(
                    {
                        **base,
                        "iteration": 0,
                        "task": task,
                        "pairs": list(setup.pairs),
                        "objects": dict(
                            zip(
                                setup.objects,
                                [setup.classes[c] for c in setup.object_class],
                                strict=True,
                            )
                        ),
                        "options": options_doc,
                        "pair": None,
                        "trials": entries,
                        "outcome": "done",
                        "accuracy": None,
                        "initial_accuracy": result.initial_accuracy,
                        "accuracy_after": result.initial_accuracy,
                        "message": f"initial belief: {len(entries)} touches, "
                        f"{result.mounts} mounts",
                        "mounted": state["mounted"],
                        "changed": False,
                        "mounts": result.mounts,
                    }
                )
            t = 0
        else:
            result.mounts = int(old[-1].get("mounts") or 0)
            result.initial_accuracy = dict(old[0]["initial_accuracy"])
            result.trials += sum(e["outcome"] == "done" for d in old for e in d["trials"])
            done = [d for d in old if d["iteration"] and d["outcome"] == "done"]
            for d in done:
                result.rows.append({k: d.get(k) for k in ROW_KEYS})
            if done:
                result.best_pair = done[-1]["best_pair"]
                result.best_accuracy = done[-1]["best_accuracy"]
            t = len(done)
        while stop is None and t < opt.iterations:
            p = co.choose()
            if p is None:
                result.stopped, result.reason = "exhausted", "every pair is exhausted"
                break
            pair = setup.pairs[p]
            ranking = [
                {"pair": r.pair, "score": r.b_biased if opt.policy == "bayes" else r.info_gain}
                for r in (co.ranking or [])[:5]
            ]
            cost = co.iteration_s(p)
            changed = need(setup.morphologies[p])
            entries, xs = [], []
            for o in range(n_obj):
                entry, x = touch(p, o)
                entries.append(entry)
                if x is None:
                    break
                xs.append(x)
            doc = {
                **base,
                "iteration": t + 1,
                "pair": pair,
                "ranking": ranking,
                "mounted": state["mounted"],
                "changed": changed,
                "mounts": result.mounts,
                "trials": entries,
                "n_sampled": int(co.used[p]),
                "iteration_s": cost,
            }
            if len(xs) < n_obj:
                bad = entries[-1]
                doc.update(outcome=bad["outcome"], accuracy=None)
                record(doc)
                if bad["outcome"] == "refused":
                    co.exhausted.add(p)  # no trial left of this pair: it is not offered again
                    continue
                result.stopped, result.reason = bad["outcome"], bad["reason"]
                break
            t += 1
            a = co.observe(p, np.array(xs))
            now, best_p = co.final()
            result.best_pair, result.best_accuracy = setup.pairs[best_p], float(now[best_p])
            result.final_accuracy = dict(zip(setup.pairs, now.tolist(), strict=True))
            doc.update(
                outcome="done",
                accuracy=a,
                best_so_far=co.best_so_far[-1],
                best_pair=result.best_pair,
                best_accuracy=result.best_accuracy,
                accuracy_after=result.final_accuracy,
                message=f"iteration {t}: {pair} accuracy {a:.4f}"
                + (" (mounted " + setup.morphologies[p] + ")" if changed else "")
                + f"; best now {result.best_pair} {result.best_accuracy:.4f}",
            )
            record(doc)
            row = {"iteration": t, **{k: doc[k] for k in ROW_KEYS if k != "iteration"}}
            result.rows.append(row)
            if on_iteration is not None:
                on_iteration(row)
    if observer is not None:
        observer.on_end(result.summary())
    return result


def _restart(
    path: str | Path, encoder: Any, opt: CooptOptions, setup: Any
) -> tuple[list[Trial], list[dict[str, Any]], Any, dict[tuple[str, str], list[Any]]]:
    """(finished trials, decisions, the Cooptimiser as they left it or None before the initial
    belief was complete, and the finished trials no decision used yet: (pair, object) ->
    [(trial id, features)] in recorded order) of a session file."""
    from tacticli.live.audit import device_timed
    from tacticli.replay.cooptimiser import rerun_coopt_session
    from tacticli.store import ReadReport, iter_file

    rep = ReadReport()
    trials = [t for t in iter_file(path, report=rep, partial=True) if t.complete]
    old = [d for topic, _, d in rep.records if topic == DECISION_TOPIC and d.get("kind") == "coopt"]
    table = encoder.transform([device_timed(t) for t in trials]) if trials else None
    features = {} if table is None else dict(zip(table.trial_id.tolist(), table.X, strict=True))
    used = {e["trial_id"] for d in old for e in d.get("trials", ())}
    pending: dict[tuple[str, str], list[Any]] = {}
    for t in trials:
        if t.trial_id not in used:
            pending.setdefault((t.pair, t.object), []).append((t.trial_id, features[t.trial_id]))
    if not old or not old[0].get("pairs"):  # stopped inside the initial belief
        return trials, old, None, pending
    first = old[0]
    for key, mine in (("policy", opt.policy), ("seed", opt.seed), ("run", opt.run)):
        if first.get(key) != mine:
            raise InputError(f"the session ran with {key} {first.get(key)!r}, not {mine!r}; "
                             "give the same", path=path, field=f"--{key}")  # fmt: skip
    if tuple(first["pairs"]) != setup.pairs or list(first["objects"]) != list(setup.objects):
        raise InputError("the session explored other pairs or objects (--grid, --objects)",
                         path=path, field="pairs")  # fmt: skip
    _, problems, co, _ = rerun_coopt_session(old, features)
    if problems or co is None:
        raise InputError(f"the session does not re-run: {problems[0]}", path=path,
                         field=DECISION_TOPIC)  # fmt: skip
    return trials, old, co, pending
