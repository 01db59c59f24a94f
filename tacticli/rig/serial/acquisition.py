"""Cutting a frame stream into labelled trials as they arrive, by duration, contact or the rig's
events (:class:`Trigger`, :class:`Acquisition`), and ``acquire serial`` itself
(:func:`acquire_serial`); the module docstring of :mod:`tacticli.rig.serial` states how."""

from __future__ import annotations

import contextlib
import queue
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.errors import InputError
from tacticli.records import Trial
from tacticli.rig import tsf
from tacticli.rig.observe import Observer, SessionInfo
from tacticli.rig.serial.plan import RATES_HZ, SENSORS, Prompter, TrialSpec
from tacticli.rig.serial.port import PortReader, _End, make_parser, open_port

TRIGGERS = ("duration", "contact", "event")
_DATA_TYPES = (tsf.BIOTAC, tsf.BIOTAC_RAW_SPI, tsf.BIOTAC_SP, tsf.CYSKIN, tsf.DISPLACEMENT)
_BIOTAC_TYPES = (tsf.BIOTAC, tsf.BIOTAC_RAW_SPI, tsf.BIOTAC_SP)


@dataclass(frozen=True)
class Trigger:
    """How trials start and end (see the module docstring)."""

    mode: str = "duration"
    duration_s: float = 2.0
    k_sigma: float = 5.0
    baseline_frames: int = 25
    min_sigma: float = 1.0
    pre_s: float = 0.2
    sensor: int | None = None

    def __post_init__(self) -> None:
        if self.mode not in TRIGGERS:
            raise InputError(f"expected one of {', '.join(TRIGGERS)}", field="trigger")
        if not self.duration_s > 0:
            raise InputError("expected a positive trial duration", field="duration")
        if self.baseline_frames < 2:
            raise InputError("expected at least 2 baseline frames", field="baseline_frames")


def stream_name(frame_type: int, sensor: int) -> str:
    """Store stream key of a frame: ``biotac/F<i>``, ``cyskin/<i>``, ``robot/displacement``.

    The names the importers and simulated rigs use, so a replayed session reads back alike.
    """
    if frame_type in _BIOTAC_TYPES:
        return f"biotac/F{sensor}"
    if frame_type == tsf.CYSKIN:
        return f"cyskin/{sensor}"
    return "robot/displacement" if sensor == 0 else f"robot/displacement{sensor}"


@dataclass
class AcquireResult:
    """What an acquisition wrote and saw."""

    path: str
    trials: list[str] = field(default_factory=list)
    discarded: list[str] = field(default_factory=list)
    frames_written: int = 0
    frames_idle: int = 0
    mismatched: int = 0
    events: int = 0
    stopped: str = "done"
    parser: dict[str, int] = field(default_factory=dict)
    elapsed_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "trials": len(self.trials),
            "trial_ids": list(self.trials),
            "discarded": list(self.discarded),
            "frames_written": self.frames_written,
            "frames_idle": self.frames_idle,
            "mismatched": self.mismatched,
            "events": self.events,
            "stopped": self.stopped,
            "elapsed_s": round(self.elapsed_s, 3),
            **self.parser,
        }


class Acquisition:
    """Cuts a frame stream into labelled trials and writes them (see the module docstring).

    ``specs`` yields the trial labels in order; ``writer`` is a ``SessionWriter`` (or anything
    with its streaming API). ``prompter`` (optional) asks before each trial. ``status`` gets a
    one-line live summary about twice a second.
    """

    def __init__(
        self,
        reader: PortReader,
        writer: Any,
        specs: Sequence[TrialSpec],
        *,
        sensor: str,
        session: str,
        trigger: Trigger | None = None,
        prompter: Prompter | None = None,
        status: Callable[[str], Any] | None = None,
        disp_unit: str = "mm",
        source: str = "",
        flush_s: float = 1.0,
        observer: Observer | None = None,
    ) -> None:
        self.reader = reader
        self.writer = writer
        self.specs = list(specs)
        self.sensor = sensor
        self.session = session
        self.trigger = trigger or Trigger()
        self.prompter = prompter
        self.status = status
        self.disp_key = f"disp_{disp_unit}"
        self.source = source
        self.flush_s = flush_s
        self.observer = observer  # the live view (tacticli.rig.observe): trials and frames
        self.clock = reader.parser.clock
        self.result = AcquireResult(path=str(getattr(writer, "path", "")))
        self._backlog: deque[tsf.Frame] = deque()
        self._trig_types = (tsf.CYSKIN,) if sensor == "cyskin" else _BIOTAC_TYPES
        self._rest: dict[int, np.ndarray] = {}
        # per stream, the channels (and widths) of the open trial: a frame with others is
        # counted in ``mismatched`` and skipped, since a stream's rows must share one shape
        self._layouts: dict[str, tuple[tuple[str, int], ...]] = {}
        self._release: float | None = None
        self._n_written = 0
        self._names: dict[tuple[int, int], str] = {}
        self._current = ""
        self._last_flush = time.monotonic()
        self._last_status = 0.0
        self._last_frames = 0
        # The live loop's hooks: command-channel frames (never trial data) go to ``on_reply``,
        # ``on_tick`` runs about every 0.1 s while waiting, and ``collect`` (a list) receives
        # every written frame; either hook may raise to cut the trial short.
        self.on_reply: Callable[[tsf.Frame], Any] | None = None
        self.on_tick: Callable[[], Any] | None = None
        self.collect: list[tsf.Frame] | None = None
        self.last_complete = True

    # -- frames in --------------------------------------------------------------------------
    def _frames(self) -> Iterator[tsf.Frame]:
        """Frames in arrival order (pushed-back ones first); raises ``_End`` at end of stream."""
        while True:
            while self._backlog:
                f = self._backlog.popleft()
                if f.type in (tsf.COMMAND, tsf.REPLY):
                    if self.on_reply is not None:
                        self.on_reply(f)
                    continue
                yield f
            try:
                chunk, reason = self.reader.queue.get(timeout=0.1)
            except queue.Empty:
                self._tick()
                continue
            if chunk is None:
                raise _End(reason)
            self._backlog.extend(chunk)
            self._tick()

    def _tick(self) -> None:
        if self.on_tick is not None:
            self.on_tick()
        if self.observer is not None:
            self.observer.on_tick()
        now = time.monotonic()
        if now - self._last_flush >= self.flush_s:
            self.writer.flush()
            self._last_flush = now
        if self.status is not None and now - self._last_status >= 0.5:
            st = self.reader.parser.stats
            rate = (
                (st.frames - self._last_frames) / (now - self._last_status)
                if self._last_status
                else 0.0
            )
            self._last_frames = st.frames
            self._last_status = now
            self.status(
                f"{rate:7.0f} frames/s  lost {st.lost}  crc {st.bad_crc}  malformed {st.malformed}"
                f"  trial {self._current or '-'}  ({len(self.result.trials)} done)"
            )

    def _signal(self, f: tsf.Frame) -> float | None:
        if f.type not in self._trig_types:
            return None
        if self.trigger.sensor is None:
            self.trigger = _replace_sensor(self.trigger, f.sensor)
        if f.sensor != self.trigger.sensor:
            return None
        if f.type == tsf.CYSKIN:
            return float(sum(f.value))
        if f.type != tsf.BIOTAC_SP:
            return float(f.value[19])
        if "pdc" in f.value:
            return float(f.value["pdc"])
        # no PDC (an electrodes-only SP): the electrodes' summed distance from their first
        # frame, which contact raises whichever way each electrode moves
        e = np.asarray(f.value.get("electrodes", ()), float)
        rest = self._rest.setdefault(f.sensor, e)
        return float(np.abs(e - rest).sum()) if rest.shape == e.shape else None

    # -- one trial --------------------------------------------------------------------------
    def _record(self, spec: TrialSpec, trial_id: str) -> None:
        """Wait for the trial's start, write its frames, end it."""
        frames = self._frames()
        trig = self.trigger
        dur_us = round((spec.duration_s or trig.duration_s) * 1e6)
        self._current = f"{trial_id} (waiting)"
        first: list[tsf.Frame] = []
        end_code = None
        contact: tuple[float, float] | None = None
        if trig.mode == "duration":
            for f in frames:
                if f.type in _DATA_TYPES:
                    first = [f]
                    break
                self._idle(f)
            end_at = first[0].device_us + dur_us
        elif trig.mode == "event":
            for f in frames:
                if f.type == tsf.EVENT and f.value[0] in (
                    tsf.EVENT_TRIAL_START,
                    tsf.EVENT_CONTACT_START,
                ):
                    self.result.events += 1
                    end_code = f.value[0] + 1
                    break
                self._idle(f)
            end_at = None
        else:
            first, onset, mu, threshold = self._wait_contact(frames)
            contact = (mu, threshold)
            end_at = onset + dur_us
        start_ns = first[0].host_ns if first else time.time_ns()
        self.clock.latch()
        trial = Trial(
            trial_id=trial_id,
            sensor=self.sensor,
            object=spec.object,
            movement=spec.movement,
            morphology=spec.morphology,
            session=self.session,
            labels=dict(spec.labels),
            start_ns=start_ns,
            source=self.source,
        )
        self.writer.begin_trial(trial)
        self._layouts = {}
        if self.observer is not None:
            self.observer.on_trial(trial)
        self._current = trial_id
        last_ns = start_ns
        peak = -np.inf
        ended = False
        try:
            self._backlog.extendleft(reversed(first))
            for f in frames:
                if f.type == tsf.EVENT:
                    code = f.value[0]
                    if code in (tsf.EVENT_TRIAL_START, tsf.EVENT_CONTACT_START) and end_code:
                        self._backlog.appendleft(f)  # its end was lost: the next trial starts
                        break
                    self.result.events += 1
                    if code == end_code:
                        last_ns = f.host_ns
                        break
                    continue
                if end_at is not None and f.device_us >= end_at:
                    self._backlog.appendleft(f)  # the next trial may start with it
                    break
                self._write(f)
                last_ns = f.host_ns
                if contact is not None:
                    sig = self._signal(f)
                    if sig is not None and sig > peak:
                        peak = sig
            ended = True
        finally:
            if contact is not None:
                # Released once the signal falls halfway back from its peak (robust to drift).
                self._release = max(contact[1], (contact[0] + peak) / 2)
            # cut short (port closed, Ctrl-C, a movement that timed out): kept, flagged
            self.last_complete = ended
            self.writer.end_trial(last_ns, complete=ended)
            self.result.trials.append(trial_id)
            if self.observer is not None:
                self.observer.on_trial_end(trial_id, last_ns, ended)
            self._current = ""

    def _wait_contact(
        self, frames: Iterator[tsf.Frame]
    ) -> tuple[list[tsf.Frame], int, float, float]:
        """Baseline, then the first frame above threshold.

        Returns (pre-roll frames ending with it, onset device time, baseline mean, threshold).
        """
        trig = self.trigger
        pre_us = int(trig.pre_s * 1e6)
        recent: deque[tsf.Frame] = deque()
        base: list[float] = []
        threshold = None
        mu = 0.0
        for f in frames:
            if f.type not in _DATA_TYPES:
                self._idle(f)
                continue
            recent.append(f)
            while recent and recent[0].device_us < f.device_us - pre_us:
                self._idle(recent.popleft())
            s = self._signal(f)
            if s is None:
                continue
            if threshold is None:
                if self._release is not None and s > self._release:
                    continue  # still touching from the last trial
                self._release = None
                base.append(s)
                if len(base) >= trig.baseline_frames:
                    mu = float(np.mean(base))
                    sigma = float(np.std(base, ddof=1))
                    threshold = mu + trig.k_sigma * max(sigma, trig.min_sigma)
                continue
            if s > threshold:
                return list(recent), f.device_us, mu, threshold
        raise AssertionError("unreachable")  # _frames raises _End instead of stopping

    def _idle(self, f: tsf.Frame) -> None:
        if f.type == tsf.EVENT:
            self.result.events += 1
        else:
            self.result.frames_idle += 1

    def _write(self, f: tsf.Frame) -> None:
        typ = f.type
        key = (typ, f.sensor)
        name = self._names.get(key)
        if name is None:
            name = self._names[key] = stream_name(typ, f.sensor)
        if typ in _BIOTAC_TYPES:
            fields = f.value if typ == tsf.BIOTAC_SP else tsf.biotac_fields(f.value)
            layout = tuple((c, np.size(v)) for c, v in fields.items())
            if self._layouts.setdefault(name, layout) != layout:
                self.result.mismatched += 1
                return
        elif typ == tsf.CYSKIN:
            fields = {"taxels": f.value}
        else:
            fields = {self.disp_key: f.value}
        device_ns = self.clock.to_host(f.device_us)
        self.writer.write_frame(name, f.host_ns, fields, device_ns)
        self._n_written += 1
        if self.observer is not None:
            self.observer.on_frame(name, f.host_ns, device_ns, fields)
        if self.collect is not None:
            self.collect.append(f)

    # -- the session ------------------------------------------------------------------------
    def run(self) -> AcquireResult:
        """Record every planned trial (or until ``q``, end of stream, or Ctrl-C)."""
        t0 = time.monotonic()
        todo = deque(self.specs)
        done: list[tuple[TrialSpec, str]] = []
        n = 0
        try:
            while todo:
                spec = todo[0]
                if self.prompter is not None:
                    answer = self._ask(spec, len(done) + 1, len(done) + len(todo), bool(done))
                    if answer == "q":
                        self.result.stopped = "quit"
                        break
                    if answer == "r":
                        prev, prev_id = done.pop()
                        self.result.discarded.append(prev_id)
                        # stays on disk (nothing recorded is lost); readers skip it
                        self.writer.discard_trial(prev_id, time.time_ns())
                        todo.appendleft(prev)
                        continue
                n += 1
                trial_id = f"{self.session}-{n:03d}"
                self._record(spec, trial_id)
                done.append((spec, trial_id))
                todo.popleft()
        except _End as end:
            self.result.stopped = end.reason
        except KeyboardInterrupt:
            self.result.stopped = "interrupted"
        finally:
            self.reader.stop()
            self.result.frames_written = self._n_written
            self.result.frames_idle += self.reader.discarded
            self.result.parser = self.reader.parser.stats.as_dict()
            self.result.elapsed_s = time.monotonic() - t0
        return self.result

    def _ask(self, spec: TrialSpec, i: int, total: int, can_redo: bool) -> str:
        assert self.prompter is not None
        self.reader.discard = True
        self._backlog.clear()
        try:
            answer = self.prompter.ask(f"[{i}/{total}] {spec.describe()}", can_redo)
        finally:
            # Frames that came in while the operator decided are before the trial: drop them.
            with contextlib.suppress(queue.Empty):
                while True:
                    chunk, reason = self.reader.queue.get_nowait()
                    if chunk is None:
                        self.reader.queue.put((None, reason))
                        break
                    self.reader.discarded += len(chunk)
            self.reader.discard = False
        return answer


def _replace_sensor(trig: Trigger, sensor: int) -> Trigger:
    from dataclasses import replace

    return replace(trig, sensor=sensor)


def acquire_serial(
    port: str | Any,
    output: str | Path,
    specs: Sequence[TrialSpec],
    *,
    sensor: str,
    session: str,
    baud: int = 921600,
    fmt: str = "tsf",
    trigger: Trigger | None = None,
    prompter: Prompter | None = None,
    status: Callable[[str], Any] | None = None,
    idle_timeout: float | None = None,
    disp_unit: str = "mm",
    observer: Observer | None = None,
) -> AcquireResult:
    """Open the port (a URL/path or an open pyserial object), record ``specs`` into ``output``;
    ``observer`` (the live view) watches the trials and frames as they come."""
    from tacticli.store import SessionWriter

    if sensor not in SENSORS:
        raise InputError(f"expected one of {', '.join(SENSORS)}", field="sensor")
    if not specs:
        raise InputError("no trials to record", field="trials")
    trigger = trigger or Trigger()
    ser = open_port(port, baud) if isinstance(port, str) else port
    name = port if isinstance(port, str) else str(getattr(port, "port", "port"))
    reader = PortReader(ser, make_parser(fmt), idle_timeout)
    meta = {
        "sensor": sensor,
        "source": f"serial:{name}",
        "baud": str(baud),
        "format": fmt,
        "trigger": trigger.mode,
        "rates_hz": RATES_HZ[sensor],
    }
    writer = SessionWriter(output, metadata=meta)
    acq = Acquisition(
        reader,
        writer,
        specs,
        sensor=sensor,
        session=session,
        trigger=trigger,
        prompter=prompter,
        status=status,
        disp_unit=disp_unit,
        source=f"serial:{name}",
        observer=observer,
    )
    if observer is not None:
        observer.on_start(SessionInfo("acquire", sensor, session, path=str(output)))
    reader.start()
    try:
        result = acq.run()
        if observer is not None:
            observer.on_end(result.as_dict())
    finally:
        reader.stop()
        reader.join(timeout=2.0)
        writer.close()
        if isinstance(port, str):
            with contextlib.suppress(Exception):
                ser.close()
    return result
