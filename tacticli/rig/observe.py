"""Watching a session as it happens: the observer API of acquisition and the live loops.

``acquire serial`` (:class:`tacticli.rig.serial.Acquisition`) and the live loops
(:mod:`tacticli.live`) call an :class:`Observer`'s methods as things happen, on their own thread,
in this order::

    on_start(info)                       once, before the first frame
      on_trial(header)                   a trial begins (its labels; no streams yet)
        on_frame(stream, t_ns, device_t_ns, fields)   each frame written to the trial
        on_tick()                        about every 0.1 s while the rig is waited for
      on_trial_end(trial_id, end_ns, complete)
      on_decision(decision)              a live loop's /tacticli/decision record, as written
    on_end(summary)                      once, also after Ctrl-C or a closed port

``on_frame`` gets exactly what the session file gets (``SessionWriter.write_frame``'s
arguments: stream key such as ``biotac/F0``, host receive time, device time mapped to host ns,
the frame's fields). A decision is a JSON-ready mapping; an observer reads the keys it knows
and ignores the rest. The keys the live view draws (:class:`tacticli.viz.live.LiveView`):
``presentation`` and ``step`` (int), ``pair`` (the movement made), ``outcome``,
``posterior_after`` (class -> probability), ``ranking`` (list of ``{"pair", "score"}``, best
first), ``claim`` (str or None) and ``answer``/``truth`` when known; any other mapping-valued
``*_after`` key with numbers (e.g. a co-optimisation's ``accuracy_after``: pair -> accuracy) is
drawn as bars as well, and ``message`` (str), when present, is the decision's log line.

Observers are called inside the loop, so they must return quickly (buffer, send in batches);
the loop's overhead budget is benchmarked with one attached (``benchmarks/bench_live.py``).
An observer that raises stops the session like any other error; the session file is kept.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from tacticli.records import Trial

__all__ = ["Observer", "SessionInfo"]


@dataclass(frozen=True)
class SessionInfo:
    """What a session is, told once at its start.

    ``kind``: ``"acquire"``, ``"identify"`` or ``"coopt"``; ``classes``: what the beliefs can
    claim (empty for a plain acquisition); ``pairs``: the movements (or morphology-action pairs)
    the policy chooses from; ``threshold``: the claim threshold (None: no claims); ``path``: the
    session MCAP being written.
    """

    kind: str
    sensor: str
    session: str
    path: str = ""
    classes: tuple[str, ...] = ()
    pairs: tuple[str, ...] = ()
    threshold: float | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


class Observer:
    """Receives a session's events (module docstring); every method does nothing by default,
    so an observer overrides only what it needs."""

    def on_start(self, info: SessionInfo) -> None:
        """The session begins."""

    def on_trial(self, header: Trial) -> None:
        """A trial begins: ``header`` carries its id, labels, pair and ``start_ns``."""

    def on_frame(self, stream: str, t_ns: int, device_t_ns: int, fields: Mapping[str, Any]) -> None:
        """One frame of the current trial, as written to the session file."""

    def on_tick(self) -> None:
        """Called about every 0.1 s while waiting for the rig (a chance to send what is
        buffered)."""

    def on_trial_end(self, trial_id: str, end_ns: int, complete: bool) -> None:
        """The trial ended (``complete`` False: cut short, kept flagged incomplete)."""

    def on_decision(self, decision: Mapping[str, Any]) -> None:
        """One decision of a live loop (the record written on ``/tacticli/decision``)."""

    def on_end(self, summary: Mapping[str, Any]) -> None:
        """The session ended (``summary``: the command's own summary, e.g. why it stopped)."""
