"""The live view: a session on the rig drawn in Rerun as it happens (``--rrd/--spawn/--connect``
on ``acquire serial`` and ``explore``).

:class:`LiveView` is a :class:`tacticli.rig.observe.Observer`: the acquisition and the live
loops call it, it queues what it is told and a thread of its own draws it: frames about every
``send_s`` seconds and at each trial's end (``send_columns``: a second of BioTac frames is a
handful of calls), decisions as they come. Everything sits on the ``time`` timeline (host time:
frames at their receive time, decisions when they were made), so the recording plays as the
session went; the viewer follows the newest data while it comes. ``sample_time`` (the trial's
own device clock, trials end to end) and ``trial`` are there too, as in ``info --rrd``.

Entities:

- ``raw/...``: the raw signals (:mod:`tacticli.viz.raw`'s entities and its ``trial`` and
  ``sample_time`` timelines too: the "raw" tab shows the trials end to end).
- ``live/posterior``: bars of the posterior after the latest decision, one per object (the
  ``MAX_BARS`` most likely of more, most likely first), with the claim threshold as a line
  (:func:`tacticli.viz.charts.hbars`; ``AnyValues`` ``value`` and ``name`` hold the exact
  numbers); ``live/ranking``: bars of the ranking's top scores. Any other numeric ``*_after``
  mapping of a decision gets its own bars (``live/<name>``).
- ``identify/<presentation>/posterior``: the posterior, one series per object (named and
  coloured by it; one row of K scalars per decision, so a decision is one call even at 60
  objects), on ``time`` and on ``movement`` (0 = before the first movement, s = after
  movement s).
- ``live/claim``: the current claim (markdown); ``live/log``: one line per decision (WARN for a
  refused, failed or timed-out movement, or a claim the operator corrected).

:func:`log_dataset` (``info --rrd`` and friends) draws any session file or folder: a live
session as its view drew it, anything else as :mod:`tacticli.viz.raw`'s raw signals.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from tacticli.records import Trial
from tacticli.rig.observe import Observer, SessionInfo
from tacticli.viz import Sink
from tacticli.viz.beliefs import MAX_BARS, class_color
from tacticli.viz.blueprints import entity, live_view
from tacticli.viz.charts import hbars, legend
from tacticli.viz.raw import CYSKIN_HEX_LAYOUT, SECOND_NS, RawLogger, RawSummary, log_trials

__all__ = ["DECISION_TOPIC", "LiveView", "log_dataset", "log_session"]
DECISION_TOPIC = "/tacticli/decision"  # tacticli.live.identify's (viz imports no loop code)

_SCORE_AXIS = {
    "bayes": "expected confusion (lower is better)",
    "per_second": "expected gain per second",
    "infogain": "expected information gain (nats)",
}


class LiveView(Observer):
    """Draws a session into ``sink`` as it happens (module docstring).

    The observer methods only queue what they are told (with the time it happened); one
    thread of the view's own converts and sends it, so the loop never waits for Rerun (a
    decision with two bar charts is ~15 calls into rerun; the first call in a process takes
    most of a second). ``on_end`` waits until everything is sent and raises what the view's
    thread raised, if anything; ``stop`` ends the thread without drawing the rest.
    """

    def __init__(
        self, sink: Sink, *, heatmap: str = "trial", send_s: float = 0.25, threaded: bool = True
    ) -> None:
        self.threaded = threaded  # False: draw in the caller's thread (a recorded session)
        self.defer_s = 0.02
        self._queue: queue.SimpleQueue[tuple[str, tuple[Any, ...]] | None] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="tacticli-live-view", daemon=True)
        self.sink = sink
        self.rec = sink.rec
        self.raw = RawLogger(sink, heatmap=heatmap, max_rows=1 << 62)  # sent by us, not by size
        self.send_s = send_s
        self.info: SessionInfo | None = None
        self.decisions = 0
        # per stream: device times, host receive times, field -> values (since the last send)
        self._buf: dict[str, tuple[list[int], list[int], dict[str, list[Any]]]] = {}
        self._taxels: dict[str, tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]] = {}
        self._trial: tuple[int, int] | None = None  # (index, start_ns) of the open trial
        self._span = 0
        self._sent = time.monotonic()
        self._streams: dict[str, list[str]] = {}
        self._bars: dict[str, str] = {}
        self._started_ns: dict[int, int] = {}  # presentation -> when its first trial began
        self._last_trial_ns = 0
        if threaded:
            self._thread.start()

    # ------------------------------------------------------------------ observer: queue only
    def on_start(self, info: SessionInfo) -> None:
        self._put("_start", (info, time.time_ns()))

    def on_trial(self, header: Trial) -> None:
        self._put("_trial_begin", (header,))

    def on_frame(self, stream: str, t_ns: int, device_t_ns: int, fields: Mapping[str, Any]) -> None:
        self._put("_frame", (stream, t_ns, device_t_ns, fields))

    def on_trial_end(self, trial_id: str, end_ns: int, complete: bool) -> None:
        self._put("_trial_end", ())

    def on_decision(self, decision: Mapping[str, Any]) -> None:
        self._put("_decision", (decision, time.time_ns()))

    def on_end(self, summary: Mapping[str, Any]) -> None:
        self._put("_end", (summary, time.time_ns()))
        self.stop()
        if self._error is not None:
            raise self._error

    def _put(self, handler: str, args: tuple[Any, ...]) -> None:
        if self.threaded:
            self._queue.put((handler, args))
        else:
            getattr(self, handler)(*args)

    def stop(self) -> None:
        """End the view's thread once what is queued so far is done."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()

    def _run(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=self.send_s)
            except queue.Empty:
                item = ("_send", ())
            if item is None:
                return
            if self._error is not None:
                continue  # the view failed: the session goes on, on_end reports it
            if item[0] in ("_trial_end", "_decision"):
                # the loop is busy now (encode, update, rank, next command): draw just after
                # it, not beside it (both hold the GIL), a delay nobody sees
                time.sleep(self.defer_s)
            try:
                getattr(self, item[0])(*item[1])
                if time.monotonic() - self._sent >= self.send_s:
                    self._send()
            except BaseException as exc:  # handed to the loop's thread by on_end
                self._error = exc

    # ------------------------------------------------------------------ the view's thread
    def _start(self, info: SessionInfo, now: int) -> None:
        self.info = info
        if info.classes:
            legend(
                self.rec,
                entity("live", "legend"),
                list(info.classes),
                [class_color(k).tolist() for k in range(len(info.classes))],
            )
            self._bars["posterior"] = "posterior after the latest movement"
            self._bars["ranking"] = "ranking of the next movement"
        # on the timeline, not static: static data would hide every later line of the log
        self.rec.reset_time()
        self.rec.set_time("time", timestamp=np.datetime64(now, "ns"))  # when it was told
        self.rec.log(
            entity("live", "log"),
            rr.TextLog(f"{info.kind} session {info.session} on {info.sensor} -> {info.path}"),
        )
        self._layout()

    def draw_trial(self, trial: Trial, *, after_ns: int | None = None) -> None:
        """A whole recorded trial at once (drawing a session from its file): its frames on
        ``time`` at their receive times, on ``sample_time`` on the device clock."""
        self._trial_begin(trial)
        i, start = self._trial  # type: ignore[misc]
        for name, st in trial.streams.items():
            if len(st) and st.fields:
                dev = st.t_ns if st.device_t_ns is None else st.device_t_ns
                span = self.raw.add_stream(i, name, st.fields, dev, start, time_ns=st.t_ns)
                self._span = max(self._span, span)
        self._trial_end()

    def _trial_begin(self, header: Trial) -> None:
        i = self.raw.begin(header)
        self._trial = (i, int(header.start_ns))
        self._last_trial_ns = int(header.start_ns)
        self._span = 0

    def _frame(self, stream: str, t_ns: int, device_t_ns: int, fields: Mapping[str, Any]) -> None:
        buf = self._buf.get(stream)
        if buf is None:
            buf = self._buf[stream] = ([], [], {k: [] for k in fields})
        buf[0].append(device_t_ns)
        buf[1].append(t_ns)
        for k, v in fields.items():
            buf[2][k].append(v)

    def _trial_end(self) -> None:
        self._send()
        if self._trial is None:
            return
        i, start = self._trial
        for name, (values, dev, host) in self._taxels.items():
            self.raw.add_heatmap(i, name, np.concatenate(values), np.concatenate(dev), start,
                                 time_ns=np.concatenate(host))  # fmt: skip
        self._taxels.clear()
        self.raw.end(self._span)
        self.raw.flush()
        self._trial = None
        self._relayout()

    def _decision(self, d: Mapping[str, Any], now: int) -> None:
        self.decisions += 1
        presentation = int(d.get("presentation", 0))
        step = int(d.get("step", 0))
        classes = list(self.info.classes) if self.info is not None else []
        after = d.get("posterior_after")
        if isinstance(after, Mapping) and after:
            classes = classes or list(after)
            if step == 0 and isinstance(d.get("posterior_before"), Mapping):
                # the prior, when the presentation's first movement began
                self._at(self._last_trial_ns or now, movement=0)
                self._posterior(presentation, classes, d["posterior_before"])
            self._at(now, movement=step + 1)
            self._posterior(presentation, classes, after)
            threshold = d.get("threshold", self.info.threshold if self.info else None)
            many = len(classes) > MAX_BARS
            shown = sorted(classes, key=lambda c: -float(after.get(c, 0.0)))[:MAX_BARS]
            shown = shown if many else classes
            axis = f"posterior (presentation {presentation}, after movement {step + 1})"
            hbars(
                self.rec,
                entity("live", "posterior"),
                shown,
                [float(after.get(c, np.nan)) for c in shown],
                axis=axis + (f", the {MAX_BARS} most likely of {len(classes)}" if many else ""),
                hi=1.0,
                reference=None if threshold is None else (float(threshold), "threshold"),
                fmt="{:.4f}",
                static=False,
            )
        else:
            self._at(now, movement=step + 1)
        ranking = d.get("ranking")
        if isinstance(ranking, Sequence) and ranking:
            names = [str(r.get("pair")) for r in ranking]
            scores = [np.nan if r.get("score") is None else float(r["score"]) for r in ranking]
            policy = str(d.get("policy", ""))
            hbars(
                self.rec,
                entity("live", "ranking"),
                names,
                scores,
                axis=f"{policy} score: {_SCORE_AXIS.get(policy, 'score')}; chose {d.get('pair')}",
                fmt="{:.4g}",
                static=False,
            )
        for key, value in d.items():
            if key == "posterior_after" or not key.endswith("_after"):
                continue
            if not isinstance(value, Mapping) or not value:
                continue
            if not all(isinstance(v, int | float) for v in value.values()):
                continue
            name = key[: -len("_after")]
            if name not in self._bars:
                self._bars[name] = name.replace("_", " ")
                self._layout()
            hbars(
                self.rec,
                entity("live", name),
                [str(k) for k in value],
                [float(v) for v in value.values()],
                axis=name.replace("_", " "),
                fmt="{:.4g}",
                static=False,
            )
        self._claim(d, presentation, step)

    def _end(self, summary: Mapping[str, Any], now: int) -> None:
        self._send()
        self.rec.reset_time()
        self.rec.set_time("time", timestamp=np.datetime64(now, "ns"))
        shown = ", ".join(f"{k}={v}" for k, v in summary.items() if _short(v))
        self.rec.log(entity("live", "log"), rr.TextLog(f"session ended: {shown}", level="INFO"))
        self.raw.finish()  # the "raw" tab: trials end to end on sample_time
        self._layout(send=False)

    # ------------------------------------------------------------------ helpers
    def _at(self, t_ns: int, *, movement: int) -> None:
        self.rec.reset_time()
        self.rec.set_time("time", timestamp=np.datetime64(int(t_ns), "ns"))
        self.rec.set_time("movement", sequence=movement)

    def _posterior(self, presentation: int, classes: list[str], post: Mapping[str, Any]) -> None:
        """One row of K scalars (a series per object: one call, not K, at 60 objects)."""
        path = entity("identify", str(presentation), "posterior")
        if presentation not in self._started_ns:
            self.rec.log(
                path,
                rr.SeriesLines(
                    names=classes, colors=[class_color(k).tolist() for k in range(len(classes))]
                ),
                static=True,
            )
            self._started_ns[presentation] = self._last_trial_ns
        self.rec.log(path, rr.Scalars(np.array([float(post.get(c, np.nan)) for c in classes])))

    def _claim(self, d: Mapping[str, Any], presentation: int, step: int) -> None:
        claim = d.get("claim")
        outcome = str(d.get("outcome", ""))
        answer = d.get("answer", d.get("truth"))
        after = d.get("posterior_after")
        best = ""
        if isinstance(after, Mapping) and after:
            top = max(after, key=lambda c: after[c])
            best = f"; max posterior {top} {float(after[top]):.4f}"
        text = d.get("message") or (
            f"presentation {presentation} step {step}: {d.get('pair')} {outcome}"
            + (f" ({d['reason']})" if d.get("reason") else "")
            + best
            + (f"; claims {claim}" if claim is not None else "")
            + (f", operator: {answer}" if claim is not None and answer is not None else "")
        )
        wrong = claim is not None and answer is not None and answer != claim
        level = "WARN" if outcome not in ("done", "") or wrong else "INFO"
        self.rec.log(entity("live", "log"), rr.TextLog(str(text), level=level))
        if claim is not None:
            p = float(after.get(claim, np.nan)) if isinstance(after, Mapping) else np.nan
            doc = f"## presentation {presentation}\n\n**claims {claim}** (p = {p:.4f})"
            doc += f" after {step + 1} movement{'s' * (step > 0)}"
            if answer is not None:
                doc += f"\n\noperator: **{answer}**" + (" (corrected)" if wrong else " (right)")
        else:
            doc = f"## presentation {presentation}\n\nexploring: movement {step + 1}"
            doc += f" {d.get('pair')} {outcome}{best}"
        self.rec.log(entity("live", "claim"), rr.TextDocument(doc, media_type="text/markdown"))

    def _send(self) -> None:
        """Send the frames buffered since the last call (and the trials begun since)."""
        self._sent = time.monotonic()
        if self._trial is None or not self._buf:
            self._buf.clear()
            return
        i, start = self._trial
        every = self.raw.heatmap == "every"
        for name, (dev, host, fields) in self._buf.items():
            if not dev:
                continue
            t = np.asarray(dev, np.int64)
            tt = np.asarray(host, np.int64)
            arrays = {k: np.asarray(v) for k, v in fields.items()}
            span = self.raw.add_stream(i, name, arrays, t, start, heatmap=every, time_ns=tt)
            self._span = max(self._span, span)
            tax = arrays.get("taxels")
            if not every and tax is not None and tax.shape[1:] == (len(CYSKIN_HEX_LAYOUT),):
                vals, ds, hs = self._taxels.setdefault(name, ([], [], []))
                vals.append(tax)
                ds.append(t)
                hs.append(tt)
        self._buf.clear()
        self.raw.flush()
        self._relayout()

    def _relayout(self) -> None:
        """Lay the viewer out again when a stream or channel appeared (a few times a session)."""
        if self.raw.summary.streams != self._streams:
            self._streams = {k: list(v) for k, v in self.raw.summary.streams.items()}
            self._layout()

    def _layout(self, *, send: bool = True) -> None:
        window = max(self.raw.slot_ns / SECOND_NS, 3.0)
        self.sink.add_view(
            "live",
            live_view(self._streams, bars=list(self._bars.items()), window_s=window),
            timeline="time",
        )
        if send:
            self.sink.send_blueprint()


def _short(v: Any) -> bool:
    return isinstance(v, str | int | float | type(None)) and len(str(v)) < 60


def log_session(sink: Sink, path: str | Path, *, heatmap: str = "trial") -> int:
    """Draw a recorded live session (``explore identify`` / ``coopt``, or ``acquire serial``)
    as its live view drew it: its trials and its ``/tacticli/decision`` records in the order
    they were made, on ``time``. Returns the decisions drawn."""
    from tacticli.store import ReadReport, iter_file

    rep = ReadReport()
    trials = list(iter_file(path, report=rep, partial=True))
    decisions = [(int(t), d) for topic, t, d in rep.records if topic == DECISION_TOPIC]
    view = LiveView(sink, heatmap=heatmap, threaded=False)
    first = decisions[0][1] if decisions else {}
    after = first.get("posterior_after")
    meta = rep.sessions[0] if rep.sessions else {}
    events: list[tuple[int, int, Any]] = [(int(t.start_ns), 0, t) for t in trials]
    events += [(t, 1, d) for t, d in decisions]
    info = SessionInfo(
        str(meta.get("live", "acquire")),
        str(meta.get("sensor", trials[0].sensor if trials else "")),
        str(first.get("session", trials[0].session if trials else "")),
        path=str(path),
        classes=tuple(after) if isinstance(after, Mapping) else (),
        threshold=first.get("threshold"),
    )
    view._start(info, min((e[0] for e in events), default=time.time_ns()))
    for t_ns, kind, item in sorted(events, key=lambda e: (e[0], e[1])):
        if kind == 0:
            view.draw_trial(item)
        else:
            view._decision(item, t_ns)
    end = max((e[0] for e in events), default=time.time_ns())
    view._end({"path": str(path), "trials": len(trials), "decisions": len(decisions)}, end)
    return len(decisions)


def log_dataset(
    sink: Sink, path: str | os.PathLike[str], *, heatmap: str = "trial", **filters: object
) -> RawSummary:
    """Read a session file or folder and log its raw streams. The trials come through the
    decoded-trials cache (:func:`tacticli.store.cache.read_cached`): a file already read by
    another command (or a second ``info --rrd``) is not decoded again."""
    from tacticli.store.cache import read_cached

    if not filters and _has_decisions(path):
        # a live session (explore, or acquire serial): drawn as its live view drew it, so a
        # session whose .rrd was lost (a kill keeps the MCAP, not the view) can be redrawn
        trials = read_cached(path)
        log_session(sink, path, heatmap=heatmap)
        return RawSummary(trials=len(trials))
    return log_trials(sink, read_cached(path, **filters), heatmap=heatmap)  # type: ignore[arg-type]


def _has_decisions(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is one session file whose summary lists the live loop's decisions."""
    from mcap.reader import make_reader

    if not os.path.isfile(path):
        return False
    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except Exception:  # a damaged or cut file: its raw signals are drawn as for any other
        return False
    return summary is not None and any(c.topic == DECISION_TOPIC for c in summary.channels.values())
