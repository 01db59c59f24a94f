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

from tacticli.replay.identify.records import (
    IDENTIFY_POLICIES,
    LEARN,
    IdentifyData,
    IdentifyRun,
    Presentation,
    prepare_identify,
)
from tacticli.replay.identify.run import (  # noqa: F401
    _identify_one,
    _identify_task,
    _Memory,
    _Pools,
    _presentation_order,
    identify_run,
    score_movements,
)
from tacticli.replay.identify.summary import (  # noqa: F401
    IdentifyResult,
    _calibration,
    identify_calibration,
    phase_metrics,
    replay_identify,
    summarize_identify,
)

__all__ = [
    "IDENTIFY_POLICIES",
    "LEARN",
    "IdentifyData",
    "IdentifyResult",
    "IdentifyRun",
    "Presentation",
    "identify_calibration",
    "identify_run",
    "phase_metrics",
    "prepare_identify",
    "replay_identify",
    "score_movements",
    "summarize_identify",
]
