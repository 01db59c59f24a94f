"""``replay session``'s I/O: a live session file's trials and decisions, re-encoded and re-run
through :func:`tacticli.replay.session.replay_session`."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.errors import InputError
from tacticli.live.identify import DECISION_TOPIC
from tacticli.records import Trial


def device_timed(trial: Trial) -> Trial:
    """The trial on its device clock (as the live loop encoded it)."""
    streams = {
        k: replace(s, t_ns=s.device_t_ns) if s.device_t_ns is not None else s
        for k, s in trial.streams.items()
    }
    return replace(trial, streams=streams)


def audit_session(
    path: str | Path, beliefs_path: str | Path, *, atol: float = 1e-9
) -> tuple[int, list[str]]:
    """(decisions checked, differences) of a live session file under ``beliefs_path``."""
    from tacticli.beliefs import read_beliefs
    from tacticli.encode import encoder_from_dict
    from tacticli.replay.session import replay_session
    from tacticli.store import ReadReport, iter_file

    beliefs, meta = read_beliefs(beliefs_path)
    if not meta.get("encoder"):
        raise InputError("these beliefs carry no encoder", path=beliefs_path, field="meta.encoder")
    encoder = encoder_from_dict(meta["encoder"])
    rep = ReadReport()
    trials = [device_timed(t) for t in iter_file(path, report=rep, partial=True)]
    decisions = [doc for topic, _, doc in rep.records if topic == DECISION_TOPIC]
    done = [t for t in trials if t.complete]
    features: dict[str, Any] = {}
    if done:
        table = encoder.transform(done)
        features = {str(t): np.asarray(x) for t, x in zip(table.trial_id, table.X, strict=True)}
    if decisions and decisions[0].get("kind") == "coopt":  # an `explore coopt` session
        from tacticli.replay.cooptimiser import replay_coopt_session

        return replay_coopt_session(decisions, features, atol=atol)
    return replay_session(beliefs, decisions, features, atol=atol)
