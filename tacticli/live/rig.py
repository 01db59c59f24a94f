"""The host's side of a rig in a live loop: how a movement is made — the bridge's command
channel (PROTOCOL.md types 0x30/0x31), a robot command, or the operator — and how its trial is
recorded (the :class:`~tacticli.rig.serial.Acquisition` of ``acquire serial``) and rebuilt in
memory on the device clock. :mod:`tacticli.live.identify` and :mod:`tacticli.live.coopt` both
make their movements through :class:`RigLink`."""

from __future__ import annotations

import contextlib
import json
import queue
import shlex
import subprocess
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from tacticli.errors import InputError
from tacticli.records import NO_MORPHOLOGY, Movement, Stream, Trial, split_pair
from tacticli.rig import serial as acq
from tacticli.rig import tsf


class Quit(Exception):
    """The operator stopped the session."""


def drain(rec: acq.Acquisition) -> int:
    """Drop the frames that arrived so far (an operator's redo); the frames dropped."""
    n = len(rec._backlog)
    rec._backlog.clear()
    with contextlib.suppress(queue.Empty):
        while True:
            chunk, reason = rec.reader.queue.get_nowait()
            if chunk is None:
                rec.reader.queue.put((None, reason))  # the end of the stream stays
                break
            n += len(chunk)
    return n


class RobotCommand:
    """Makes a movement by running a user command, ``{field}``s substituted: ``object`` (the
    object to touch, when the host names it: ``explore coopt``), ``movement``,
    ``kind``, ``morphology``, ``pair``, ``presentation``, ``duration_s``, ``params`` (JSON) and
    each parameter by name (``{force_n}``). Run without a shell (the template is split like a
    shell would, each word substituted) unless ``shell``; a non-zero exit fails the movement."""

    def __init__(self, template: str, *, shell: bool = False, timeout_s: float = 60.0) -> None:
        self.template = template
        self.shell = shell
        self.timeout_s = timeout_s
        self.words = shlex.split(template)
        if not self.words:
            raise InputError("expected a command", field="--robot-cmd")

    def fields(self, mov: Movement, morph: str, presentation: int, obj: str = "") -> dict[str, str]:
        f = {k: f"{float(v):g}" for k, v in mov.params.items()}
        f.update(
            object=obj,
            movement=mov.id,
            kind=mov.kind,
            morphology=morph,
            pair=f"{mov.id}@{morph}",
            presentation=str(presentation),
            duration_s=f"{mov.duration_s:g}",
            params=json.dumps(dict(mov.params), sort_keys=True),
        )
        return f

    def argv(self, mov: Movement, morph: str, presentation: int, obj: str = "") -> list[str] | str:
        f = self.fields(mov, morph, presentation, obj)
        try:
            if self.shell:
                return self.template.format_map({k: shlex.quote(v) for k, v in f.items()})
            return [w.format_map(f) for w in self.words]
        except (KeyError, IndexError, ValueError) as exc:
            raise InputError(
                f"unknown field {exc} in the command template (fields: {', '.join(sorted(f))})",
                field="--robot-cmd",
            ) from None

    def perform(
        self, mov: Movement, morph: str, presentation: int, rec: Any, obj: str = ""
    ) -> tuple[str, str]:
        cmd = self.argv(mov, morph, presentation, obj)
        try:
            done = subprocess.run(
                cmd,
                shell=self.shell,
                capture_output=True,
                text=True,
                timeout=mov.duration_s + self.timeout_s,
                check=False,
            )
        except subprocess.TimeoutExpired:
            return "timeout", "the robot command did not finish in duration + timeout"
        except OSError as exc:
            return "failed", f"cannot run the robot command: {exc.strerror or exc}"
        if done.returncode != 0:
            tail = (done.stderr or "").strip().splitlines()[-1:] or [""]
            return "failed", f"the robot command exited {done.returncode}: {tail[0]}".rstrip(": ")
        return "done", ""


class Operator:
    """Asks the operator to make each movement: Enter when done, ``r`` redo (what came in so far
    is dropped), ``q`` stop the session. End of input counts as ``q``."""

    def __init__(self, stdin: Any, out: Callable[[str], Any]) -> None:
        self.stdin = stdin
        self.out = out

    def perform(
        self, mov: Movement, morph: str, presentation: int, rec: Any, obj: str = ""
    ) -> tuple[str, str]:
        params = ", ".join(f"{k}={float(v):g}" for k, v in mov.params.items())
        what = f"{mov.id} ({mov.kind}{': ' + params if params else ''})"
        where = ("" if morph == NO_MORPHOLOGY else f" with {morph}") + (f" on {obj}" if obj else "")
        while True:
            self.out(
                f"[presentation {presentation}] make {what}{where} — "
                "Enter when done, r: redo, q: stop > "
            )
            line = self.stdin.readline()
            answer = line.strip().lower() if line else "q"
            if answer in ("", "d", "done"):
                return "done", ""
            if answer in ("q", "quit", "stop"):
                raise Quit
            if answer in ("r", "redo"):
                drain(rec)
                continue
            self.out(f"unknown answer {answer!r}\n")


class _Refused(Exception):
    def __init__(self, status: int, text: str) -> None:
        self.status, self.text = status, text


class _Timeout(Exception):
    pass


class _Done(Exception):
    pass


def beliefs_encoder(meta: Mapping[str, Any], beliefs_path: Any) -> Any:
    """The fitted encoder saved in a beliefs file's ``meta`` (by ``tacticli fit`` on an encoded
    table); a file without one, or with a foreign or hand-edited one, is a one-line error."""
    from tacticli.encode import encoder_from_dict

    if not meta.get("encoder"):
        raise InputError(
            "these beliefs carry no encoder; fit them with `tacticli fit` on an encoded table",
            path=beliefs_path,
            field="meta.encoder",
        )
    try:
        return encoder_from_dict(meta["encoder"])
    except Exception as exc:  # a foreign or hand-edited file: say where, not a traceback
        raise InputError(
            f"not a saved encoder ({exc})", path=beliefs_path, field="meta.encoder"
        ) from None


def movements_of(meta: Mapping[str, Any], pairs: Sequence[str]) -> dict[str, Movement]:
    """Each pair's movement (kind, parameters, duration): from the encoder saved in the beliefs
    where it recorded them, else the movement id as its kind (``press``, ``slide``, ...)."""
    specs = dict((meta.get("encoder") or {}).get("movements") or {})
    dur = dict(meta.get("durations_s") or {})
    out = {}
    for p in pairs:
        mov, _ = split_pair(p)
        d = dur.get(p, dur.get(mov))
        duration = float(d) if isinstance(d, int | float) and np.isfinite(d) else 0.0
        if specs.get(p):
            spec = json.loads(specs[p][0])
            out[p] = Movement(mov, spec.get("kind", "other"), spec.get("params", {}), duration)
        else:
            out[p] = Movement(mov, mov, {}, duration)
    return out


def trial_from_frames(
    header: Trial, frames: Sequence[tsf.Frame], clock: tsf.ClockMap, disp_key: str = "disp_mm"
) -> Trial:
    """The trial as recorded, in memory, timed on the device clock (what ``publish_time``
    holds): receive times bunch frames that came in one read, device times do not."""
    by: dict[str, list[tsf.Frame]] = {}
    for f in frames:
        by.setdefault(acq.stream_name(f.type, f.sensor), []).append(f)
    streams = {}
    for name, fs in by.items():
        if name.startswith("biotac"):
            # as Acquisition stores them: a BioTac SP frame (type 0x04) carries only the
            # channels present, and a frame of another layout than the stream's first is dropped
            rows = [f.value if f.type == tsf.BIOTAC_SP else tsf.biotac_fields(f.value) for f in fs]
            layout = [(c, np.size(v)) for c, v in rows[0].items()]
            keep = [
                i for i, r in enumerate(rows) if [(c, np.size(v)) for c, v in r.items()] == layout
            ]
            fs = [fs[i] for i in keep]
            fields = {c: np.array([rows[i][c] for i in keep]) for c, _ in layout}
        t = np.array([clock.to_host(f.device_us) for f in fs], np.int64)
        if not name.startswith("biotac"):
            v = np.array([f.value for f in fs])
            fields = {"taxels": v} if name.startswith("cyskin") else {disp_key: v.astype(float)}
        streams[name] = Stream(t, fields, device_t_ns=t)
    return replace(header, streams=streams)


class CommandChannel:
    """The host's side of PROTOCOL.md's command channel on an open port."""

    def __init__(self, port: Any) -> None:
        self.port = port
        self.rid = 0
        self.seq = 0

    def send(self, code: int, text: str = "") -> int:
        self.rid = (self.rid + 1) & 0xFFFF
        payload = tsf.encode_command(self.rid, code, text)
        self.port.write(tsf.encode_frame(tsf.COMMAND, 0, self.seq, 0, payload))
        self.port.flush()
        self.seq += 1
        return self.rid


class RigLink:
    """Makes one movement at a time on the rig and records its trial: by the bridge's command
    channel (``chan``: perform, wait for ``done``, ``abort`` past the movement's duration plus
    ``timeout_s``) or, without one, by ``mover`` (a :class:`RobotCommand` or an
    :class:`Operator`) while ``rec`` (the :class:`~tacticli.rig.serial.Acquisition` of the
    session) cuts the trial with its trigger."""

    def __init__(
        self, rec: acq.Acquisition, chan: CommandChannel, *, mover: Any = None,
        timeout_s: float = 10.0,
    ) -> None:  # fmt: skip
        self.rec, self.chan, self.mover, self.timeout_s = rec, chan, mover, timeout_s
        self.replies: dict[int, list[tuple[int, str]]] = {}
        self.state: dict[str, Any] = {"rid": None, "deadline": None, "wait_done": False}
        rec.on_reply, rec.on_tick = self._on_reply, self._on_tick

    def _on_reply(self, f: tsf.Frame) -> None:
        if f.type != tsf.REPLY:
            return
        rid, st, text = f.value
        self.replies.setdefault(rid, []).append((st, text))
        if rid == self.state["rid"]:
            if st in (tsf.REFUSED, tsf.FAILED):
                raise _Refused(st, text)
            if st == tsf.DONE and self.state.get("wait_done"):
                raise _Done

    def _on_tick(self) -> None:
        if self.state["deadline"] is not None and time.monotonic() > self.state["deadline"]:
            raise _Timeout

    def perform(
        self, mov: Movement, morph: str, cmd: Mapping[str, Any], spec: acq.TrialSpec,
        trial_id: str, presentation: int,
    ) -> tuple[str, str, dict[str, Any] | None, list[tsf.Frame]]:  # fmt: skip
        """(outcome, reason, the rig's ``done`` text as JSON, the trial's frames); outcome is
        done, failed, refused or timeout. ``cmd`` is the "perform movement" JSON."""
        rec, state, replies = self.rec, self.state, self.replies
        outcome, reason, rig = "done", "", None
        rec.collect = []
        if self.mover is None:  # the bridge's command channel
            state.update(rid=self.chan.send(tsf.CMD_PERFORM, json.dumps(cmd)), wait_done=False)
            state["deadline"] = time.monotonic() + mov.duration_s + self.timeout_s
            try:
                rec._record(spec, trial_id)
                state["wait_done"] = True
                if any(s == tsf.DONE for s, _ in replies.get(state["rid"], [])):
                    raise _Done
                for f in rec._frames():
                    rec._idle(f)
            except _Done:
                rig = next((_json(t) for s, t in replies[state["rid"]] if s == tsf.DONE), None)
            except _Refused as r:
                outcome = "refused" if r.status == tsf.REFUSED else "failed"
                reason = r.text
            except _Timeout:
                outcome, reason = "timeout", "no done within duration + timeout"
                self.chan.send(tsf.CMD_ABORT)
        else:  # a robot command or the operator makes it; the rig only streams
            on = {"obj": str(cmd["object"])} if cmd.get("object") else {}
            outcome, reason = self.mover.perform(mov, morph, presentation, rec, **on)
            if outcome == "done":
                state["deadline"] = time.monotonic() + mov.duration_s + self.timeout_s
                try:
                    rec._record(spec, trial_id)
                except _Timeout:
                    outcome, reason = "timeout", "no trial within duration + timeout"
        frames, rec.collect = rec.collect or [], None
        state.update(rid=None, deadline=None, wait_done=False)
        return outcome, reason, rig, frames


@contextlib.contextmanager
def session_running(
    reader: acq.PortReader, writer: Any, ser: Any, result: Any, *, close_port: bool
) -> Iterator[None]:
    """Run a live session's loop with ``reader`` started: the session ending by the end of the
    stream, the operator's ``q`` or Ctrl-C is not an error but ``result.stopped`` (the end's
    reason, ``"quit"``, ``"interrupted"``); whatever ends it, the reader is stopped, the
    session file closed (what was recorded is kept) and the port closed when the session
    opened it (``close_port``)."""
    reader.start()
    try:
        yield
    except acq._End as end:
        result.stopped = end.reason
    except Quit:
        result.stopped = "quit"
    except KeyboardInterrupt:
        result.stopped = "interrupted"
    finally:
        reader.stop()
        reader.join(timeout=2.0)
        writer.close()
        if close_port:
            with contextlib.suppress(Exception):
                ser.close()


def _json(text: str) -> dict[str, Any] | None:
    try:
        doc = json.loads(text)
    except ValueError:
        return {"text": text}
    return doc if isinstance(doc, dict) else {"text": text}
