"""A session laid out as wire frames on one device clock: ``session_frames`` (TSF) and
``csv_lines`` (line mode), and a trial as a reader receives it over TSF (``as_sent``,
``shift_taxels``)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from tacticli.errors import InputError
from tacticli.records import Trial
from tacticli.rig import tsf


@dataclass(frozen=True)
class WireFrame:
    """One frame to send: ``device_us`` unwrapped, ``seq`` unwrapped; ``data`` the encoded bytes.

    ``index`` is the frame's position in the session; ``value`` what a reader should decode.
    """

    index: int
    type: int
    sensor: int
    seq: int
    device_us: int
    data: bytes
    value: Any = None
    trial_id: str = ""


def _index_of(stream: str) -> int:
    tail = stream.rsplit("/", 1)[-1]
    digits = "".join(ch for ch in tail if ch.isdigit())
    return int(digits) if digits else 0


def _stream_rows(name: str, stream: Any, raw_spi: bool) -> tuple[int, int, list[bytes], list[Any]]:
    """(type, sensor, payloads, decoded values) of one trial stream."""
    kind = name.split("/", 1)[0]
    n = len(stream)
    if kind == "biotac":
        f = stream.fields
        cols = {c: np.asarray(f[c]).reshape(n, -1) for c in _BIOTAC_ORDER if c in f}
        if not cols:
            raise InputError("a BioTac stream without channels", field=name)
        widths = {c: a.shape[1] for c, a in cols.items()}
        if widths != _CLASSIC:
            return _sp_rows(name, cols, raw_spi)
        words = np.column_stack(list(cols.values()))
        words = _as_uint(words, 0xFFF if raw_spi else 0xFFFF, name)
        if raw_spi:
            blob = tsf.encode_raw_spi_many(words)
            payloads = [bytes(row) for row in blob]
            typ = tsf.BIOTAC_RAW_SPI
        else:
            blob = words.astype("<u2")
            payloads = [row.tobytes() for row in blob]
            typ = tsf.BIOTAC
        return typ, _index_of(name), payloads, [tuple(r) for r in words.tolist()]
    if kind == "cyskin":
        tax = _as_uint(np.asarray(stream.fields["taxels"]).reshape(n, -1), 0xFFFF, name)
        head = bytes([tax.shape[1]])
        payloads = [head + row.tobytes() for row in tax.astype("<u2")]
        return tsf.CYSKIN, _index_of(name), payloads, [tuple(r) for r in tax.tolist()]
    if kind == "robot":
        key = next((k for k in stream.fields if k.startswith("disp_")), None)
        if key is None:
            raise InputError("expected a disp_<unit> field", field=name)
        vals = np.asarray(stream.fields[key], dtype="<f4").reshape(n, -1)
        head = bytes([vals.shape[1]])
        payloads = [head + row.tobytes() for row in vals]
        return tsf.DISPLACEMENT, _index_of(name), payloads, [tuple(r) for r in vals.tolist()]
    raise InputError("cannot emulate this stream kind", field=name)


_BIOTAC_ORDER = ("electrodes", "pdc", "tac", "tdc", "pac")
_CLASSIC = {"electrodes": 19, "pdc": 1, "tac": 1, "tdc": 1, "pac": 22}


def _sp_rows(
    name: str, cols: dict[str, np.ndarray], raw_spi: bool
) -> tuple[int, int, list[bytes], list[Any]]:
    """A BioTac SP stream (24 electrodes) or one with only some channels as type-0x04 frames."""
    if raw_spi:
        have = ", ".join(f"{c}[{a.shape[1]}]" for c, a in cols.items())
        raise InputError(
            "raw SPI frames (0x02) carry a BioTac's 19 electrodes and every channel, this "
            f"stream has {have}: send it without --raw-spi (as BioTac SP frames, 0x04)",
            field=name,
        )
    cols = {c: _as_uint(a, 0xFFFF, name) for c, a in cols.items()}
    fields = {c: a[:, 0] if c in tsf.SP_SCALARS else a for c, a in cols.items()}
    try:
        payloads = tsf.encode_biotac_sp_many(fields)
    except ValueError as exc:
        raise InputError(f"cannot go on the wire as BioTac SP frames: {exc}", field=name) from exc
    lists = {c: a.tolist() for c, a in fields.items()}
    values = [
        {c: tuple(v[i]) if c in ("electrodes", "pac") else v[i] for c, v in lists.items()}
        for i in range(len(payloads))
    ]
    return tsf.BIOTAC_SP, _index_of(name), payloads, values


def _as_uint(a: np.ndarray, top: int, name: str) -> np.ndarray:
    if a.size and (not np.all(np.isfinite(a)) or np.any(a != np.round(a))):
        raise InputError("values must be integers to go on the wire", field=name)
    a = a.astype(np.int64)
    if a.size and (a.min() < 0 or a.max() > top):
        raise InputError(f"values must lie in 0..{top} (found {a.min()}..{a.max()})", field=name)
    return a


def session_frames(
    trials: Iterable[Trial],
    *,
    raw_spi: bool = False,
    events: bool = True,
    idle_s: float = 0.0,
    gap_s: float = 0.2,
    seq_start: int = 0,
    device_start_us: int = 0,
) -> Iterator[WireFrame]:
    """Every trial's frames as TSF on one device clock.

    Per trial: ``idle_s`` of rest frames (each stream's first frame repeated at the stream's
    rate, as a sensor at rest streams before contact), a trial-start event (code 3, text = trial
    id), the frames in time order, a trial-end event (code 4), then ``gap_s`` of silence.
    ``seq_start`` and ``device_start_us`` set the first sequence number of every (type, sensor)
    and the first device time, e.g. just below 2**16 and 2**32 to exercise wrap-around.
    """
    layout = Layout(seq_start=seq_start, device_start_us=device_start_us)
    for trial in trials:
        yield from layout.trial(trial, raw_spi=raw_spi, events=events, idle_s=idle_s, gap_s=gap_s)


class Layout:
    """One device clock and one sequence counter per (type, sensor) across trials and replies,
    so a bridge that streams trial after trial (and answers commands) looks like one device."""

    def __init__(self, *, seq_start: int = 0, device_start_us: int = 0) -> None:
        self.seq_start = seq_start
        self.seqs: dict[tuple[int, int], int] = {}
        self.cursor = int(device_start_us)
        self.index = 0

    def make(self, typ: int, sensor: int, dev: int, payload: bytes, value: Any, tid: str):
        key = (typ, sensor)
        s = self.seqs.get(key, self.seq_start)
        self.seqs[key] = s + 1
        wf = WireFrame(
            self.index,
            typ,
            sensor,
            s,
            dev,
            tsf.encode_frame(typ, sensor, s, dev, payload),
            value,
            tid,
        )
        self.index += 1
        return wf

    def reply(self, request_id: int, status: int, text: str = "{}") -> WireFrame:
        """A command reply (type 0x31) at the current device time."""
        payload = tsf.encode_reply(request_id, status, text)
        return self.make(tsf.REPLY, 0, self.cursor, payload, (request_id, status, text), "")

    def trial(
        self,
        trial: Trial,
        *,
        raw_spi: bool = False,
        events: bool = True,
        idle_s: float = 0.0,
        gap_s: float = 0.2,
    ) -> Iterator[WireFrame]:
        """One trial's frames (see :func:`session_frames`); the clock moves on past it."""
        make = self.make
        names = [n for n, s in trial.streams.items() if len(s)]
        rows = [_stream_rows(n, trial.streams[n], raw_spi) for n in names]
        t_ns = [np.asarray(trial.streams[n].t_ns, np.int64) for n in names]
        t0 = min((int(t[0]) for t in t_ns), default=int(trial.start_ns))
        if idle_s > 0 and names:
            # Rest frames at each stream's own period before the trial.
            idle: list[tuple[int, int, int]] = []
            for k, t in enumerate(t_ns):
                period = int(np.median(np.diff(t))) // 1000 if len(t) > 1 else 10_000
                period = max(period, 1)
                idle += [(j * period, k, j) for j in range(int(idle_s * 1e6) // period)]
            idle.sort()
            for dt, k, _ in idle:
                typ, sensor, payloads, values = rows[k]
                yield make(typ, sensor, self.cursor + dt, payloads[0], values[0], "")
            self.cursor += int(idle_s * 1e6)
        if events:
            text = trial.trial_id
            yield make(
                tsf.EVENT,
                0,
                self.cursor,
                tsf.encode_event(tsf.EVENT_TRIAL_START, text),
                (tsf.EVENT_TRIAL_START, text),
                trial.trial_id,
            )
            self.cursor += 1
        if names:
            t_all = np.concatenate(t_ns)
            which = np.concatenate([np.full(len(t), k) for k, t in enumerate(t_ns)])
            row = np.concatenate([np.arange(len(t)) for t in t_ns])
            order = np.lexsort((row, which, t_all))
            rel = (t_all - t0) // 1000
            cursor = self.cursor
            for o in order.tolist():
                typ, sensor, payloads, values = rows[which[o]]
                r = int(row[o])
                yield make(
                    typ, sensor, cursor + int(rel[o]), payloads[r], values[r], trial.trial_id
                )
            self.cursor += int(rel.max()) + 1
        if events:
            text = trial.trial_id
            yield make(
                tsf.EVENT,
                0,
                self.cursor,
                tsf.encode_event(tsf.EVENT_TRIAL_END, text),
                (tsf.EVENT_TRIAL_END, text),
                trial.trial_id,
            )
        self.cursor += int(gap_s * 1e6)


def csv_lines(
    trials: Iterable[Trial], *, gap_s: float = 0.2, device_start_us: int = 0
) -> Iterator[WireFrame]:
    """Line mode: one header per sensor kind, then ``t_us[,sensor],values`` per frame.

    Only BioTac or CySkin streams can be written (displacement has no line format); a session
    must hold one kind. ``WireFrame.data`` is the line with its newline.
    """
    header: str | None = None
    cursor = int(device_start_us)
    index = 0
    for trial in trials:
        names = [
            n
            for n, s in trial.streams.items()
            if len(s) and n.split("/")[0] in ("biotac", "cyskin")
        ]
        if not names:
            continue
        rows = [_stream_rows(n, trial.streams[n], False) for n in names]
        kinds = {r[0] for r in rows}
        if len(kinds) != 1:
            raise InputError("line mode carries one sensor kind per session", field=trial.trial_id)
        typ = kinds.pop()
        if typ == tsf.BIOTAC_SP:
            raise InputError(
                "line mode (PROTOCOL.md) has columns for a BioTac's 44 channels only; send a "
                "BioTac SP or partial-channel session with --format tsf",
                field=trial.trial_id,
            )
        multi = len(names) > 1 or any(r[1] != 0 for r in rows)
        h = tsf.csv_header(typ, len(rows[0][3][0]), with_sensor=multi)
        if h != header:
            header = h
            yield WireFrame(index, -1, 0, -1, cursor, (h + "\n").encode())
            index += 1
        t_ns = [np.asarray(trial.streams[n].t_ns, np.int64) for n in names]
        t_all = np.concatenate(t_ns)
        which = np.concatenate([np.full(len(t), k) for k, t in enumerate(t_ns)])
        row = np.concatenate([np.arange(len(t)) for t in t_ns])
        rel = (t_all - t_all.min()) // 1000
        for o in np.lexsort((row, which, t_all)).tolist():
            _, sensor, _, values = rows[which[o]]
            dev = cursor + int(rel[o])
            v = values[int(row[o])]
            line = tsf.csv_line(dev, v, sensor if multi else None) + "\n"
            yield WireFrame(index, typ, sensor, -1, dev, line.encode(), v, trial.trial_id)
            index += 1
        cursor += int(rel.max()) + 1 + int(gap_s * 1e6)


def as_sent(trial: Trial) -> Trial:
    """The trial as a reader receives it over TSF: times whole microseconds after the trial's
    first frame (the device clock's resolution), displacements rounded to f32 (their wire
    type). Encoding this gives exactly what a live loop encodes from the emulated trial."""
    from dataclasses import replace

    names = [n for n, s in trial.streams.items() if len(s)]
    t0 = min((int(trial.streams[n].t_ns[0]) for n in names), default=0)
    streams = {}
    for name, s in trial.streams.items():
        t = np.asarray(s.t_ns, np.int64)
        t = t0 + (t - t0) // 1000 * 1000
        fields = {
            k: np.asarray(v, np.float32).astype(np.float64) if k.startswith("disp_") else v
            for k, v in s.fields.items()
        }
        streams[name] = replace(s, t_ns=t, fields=fields, device_t_ns=t)
    return replace(trial, streams=streams)


def shift_taxels(trial: Trial, offset: int) -> Trial:
    """The trial with ``offset`` added to every CySkin count. TSF carries counts as u16, but
    recorded counts can be negative (Scimeca's experiment_1 goes down to -122); a constant
    offset leaves frame differences, and so the PCA encoding, unchanged."""
    from dataclasses import replace

    streams = {
        k: replace(s, fields={**s.fields, "taxels": np.asarray(s["taxels"], np.int64) + offset})
        if k.startswith("cyskin")
        else s
        for k, s in trial.streams.items()
    }
    return replace(trial, streams=streams)
