"""A sensor-bridge emulator: a session as TSF frames (or CSV lines) into a pty or serial port.

``session_frames(trials)`` lays trials out on one device clock (idle rest frames, a trial-start
event, the trial's frames in time order, a trial-end event, a gap) and encodes every frame.
``Emulator`` writes them at the real rate, ``speed`` times faster, or unpaced, injecting seeded
faults — junk bytes before a frame, one flipped bit in a frame, dropped frames — and counts exactly
what it injected. ``PtyPort`` / ``SerialPort`` are where the bytes go.
"""

from __future__ import annotations

import math
import os
import select
import time
import tty
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tacticli.errors import InputError, ProtocolError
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


# -- faults ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Faults:
    """Per-frame fault probabilities; ``seed`` makes the injection reproducible.

    ``junk_rate``: junk (1..``junk_max`` random bytes, or a garbage line in line mode) before a
    frame; ``flip_rate``: one random bit of the frame flipped; ``drop_rate``: the frame not sent.
    Events are spared unless ``events`` (a lost trial-start event loses the whole trial).
    """

    junk_rate: float = 0.0
    flip_rate: float = 0.0
    drop_rate: float = 0.0
    junk_max: int = 32
    seed: int = 0
    events: bool = False

    def __post_init__(self) -> None:
        for name in ("junk_rate", "flip_rate", "drop_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise InputError(f"expected a probability in [0, 1], got {v}", field=name)
        if self.junk_max < 1:
            raise InputError("expected at least 1", field="junk_max")

    @property
    def any(self) -> bool:
        return bool(self.junk_rate or self.flip_rate or self.drop_rate)


@dataclass
class EmulatorStats:
    """What the emulator did; ``faulted`` maps a frame index to ``drop`` or ``flip``."""

    frames: int = 0
    sent: int = 0
    dropped: int = 0
    flipped: int = 0
    flipped_bytes: int = 0
    junk: int = 0
    junk_bytes: int = 0
    bytes: int = 0
    elapsed_s: float = 0.0
    stopped: str = "done"
    faulted: dict[int, str] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "sent": self.sent,
            "dropped": self.dropped,
            "flipped": self.flipped,
            "junk": self.junk,
            "junk_bytes": self.junk_bytes,
            "bytes": self.bytes,
            "elapsed_s": round(self.elapsed_s, 3),
            "stopped": self.stopped,
        }


class _Draws:
    """Uniform draws in blocks: one Generator call per 4096 frames instead of three per frame."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self._u = np.empty((0, 3))
        self._i = 0

    def next(self) -> tuple[float, float, float]:
        if self._i >= len(self._u):
            self._u = self.rng.random((4096, 3))
            self._i = 0
        u = self._u[self._i]
        self._i += 1
        return float(u[0]), float(u[1]), float(u[2])


class Emulator:
    """Writes frames through ``write(bytes)``, paced by device time divided by ``speed``.

    ``speed`` = 1 is the real rate; ``math.inf`` sends as fast as the port takes them (in
    batches of about ``batch_bytes``). ``line_mode`` makes junk a garbage text line.
    """

    def __init__(
        self,
        frames: Iterable[WireFrame],
        write: Callable[[bytes], Any],
        *,
        speed: float = 1.0,
        faults: Faults | None = None,
        line_mode: bool = False,
        batch_bytes: int = 16384,
        record: bool = True,
    ) -> None:
        if not speed > 0:
            raise InputError(f"expected a positive speed, got {speed}", field="speed")
        self.frames = frames
        self.write = write
        self.speed = speed
        self.faults = faults or Faults()
        self.line_mode = line_mode
        self.batch_bytes = batch_bytes
        self.record = record
        self.stats = EmulatorStats()
        self._stop = False

    def stop(self) -> None:
        self._stop = True

    def run(self) -> EmulatorStats:
        """Stream every frame; stops early (``stats.stopped``) if the reader goes away."""
        start = time.perf_counter()
        try:
            self._run()
        except ReaderGone:
            self.stats.stopped = "reader closed"
        finally:
            self.stats.elapsed_s = time.perf_counter() - start
        return self.stats

    def _run(self) -> None:
        st = self.stats
        fz = self.faults
        rng = np.random.default_rng(fz.seed)
        draws = _Draws(rng)
        paced = math.isfinite(self.speed)
        start = time.perf_counter()
        t_first: int | None = None
        out: list[bytes] = []
        pending = 0
        for wf in self.frames:
            if self._stop:
                break
            is_data = wf.type >= 0  # headers (line mode) are never faulted
            st.frames += is_data
            if paced:
                if t_first is None:
                    t_first = wf.device_us
                due = start + (wf.device_us - t_first) / 1e6 / self.speed
                wait = due - time.perf_counter()
                if wait > 0.0005:
                    if out:
                        self._flush(out)
                        out, pending = [], 0
                    time.sleep(wait)
            data = wf.data
            if fz.any and is_data and (fz.events or wf.type != tsf.EVENT):
                uj, ud, uf = draws.next()
                if uj < fz.junk_rate:
                    junk = self._junk(rng)
                    out.append(junk)
                    pending += len(junk)
                    st.junk += 1
                    st.junk_bytes += len(junk)
                if ud < fz.drop_rate:
                    st.dropped += 1
                    if self.record:
                        st.faulted[wf.index] = "drop"
                    continue
                if uf < fz.flip_rate:
                    bit = int(rng.integers(len(data) * 8))
                    b = bytearray(data)
                    b[bit // 8] ^= 1 << (bit % 8)
                    data = bytes(b)
                    st.flipped += 1
                    st.flipped_bytes += len(data)
                    if self.record:
                        st.faulted[wf.index] = "flip"
            out.append(data)
            pending += len(data)
            st.sent += is_data
            if pending >= self.batch_bytes:
                self._flush(out)
                out, pending = [], 0
        if out:
            self._flush(out)
        if self._stop:
            st.stopped = "stopped"

    def _junk(self, rng: np.random.Generator) -> bytes:
        n = int(rng.integers(1, self.faults.junk_max + 1))
        if self.line_mode:
            # Letters never parse as a number, so every junk line is a bad line.
            return bytes(rng.integers(ord("g"), ord("z") + 1, n, dtype=np.uint8)) + b"\n"
        return rng.bytes(n)

    def _flush(self, out: list[bytes]) -> None:
        data = b"".join(out)
        self.write(data)
        self.stats.bytes += len(data)


# -- ports ----------------------------------------------------------------------------------
class ReaderGone(ProtocolError):
    """The reader closed the port; there is no one left to stream to."""


class PtyPort:
    """A pseudo-terminal: the emulator writes the master, a reader opens ``path`` (the slave).

    The slave is put in raw mode (no echo, no CR/LF translation) and closed, so the master
    reports a hang-up until a reader opens it: ``wait_for_reader`` uses that to start streaming
    only once someone listens (pyserial flushes the input queue when it opens a port). With
    ``drop_unread``, what is written before any reader opened it is dropped (``unread_bytes``)
    instead of waiting for one.
    """

    def __init__(self, drop_unread: bool = False) -> None:
        self.drop_unread = drop_unread
        self.unread_bytes = 0
        self.master, slave = os.openpty()
        os.set_blocking(self.master, False)
        self.path = os.ttyname(slave)
        tty.setraw(slave)
        os.close(slave)
        self._poll = select.poll()
        self._poll.register(self.master, select.POLLOUT)
        self._poll_in = select.poll()
        self._poll_in.register(self.master, select.POLLIN)
        self._reader_seen = False

    def _hung_up(self) -> bool:
        return any(ev & select.POLLHUP for _, ev in self._poll.poll(0))

    def wait_for_reader(self, timeout: float | None = None, settle_s: float = 0.2) -> bool:
        """Block until a reader opened the slave (then ``settle_s`` more); False on timeout."""
        end = None if timeout is None else time.monotonic() + timeout
        while self._hung_up():
            if end is not None and time.monotonic() > end:
                return False
            time.sleep(0.01)
        self._reader_seen = True
        time.sleep(settle_s)
        return True

    def wait_closed(self, timeout: float | None = None) -> bool:
        """Block until the reader closed the slave (it has read what it wanted)."""
        end = None if timeout is None else time.monotonic() + timeout
        while not self._hung_up():
            if end is not None and time.monotonic() > end:
                return False
            time.sleep(0.01)
        return True

    def write(self, data: bytes) -> None:
        """Write everything (waits while the reader lags); ``ReaderGone`` once it closed."""
        view = memoryview(data)
        while view:
            events = 0
            for _, ev in self._poll.poll(100):
                events |= ev
            if events & select.POLLHUP:
                if self._reader_seen:
                    raise ReaderGone("the reader closed the pty", path=self.path)
                if self.drop_unread:
                    # no one has opened the pty (--no-wait): a rig streams into the void
                    self.unread_bytes += len(view)
                    return
            else:
                self._reader_seen = True
            if not events & select.POLLOUT:
                continue
            try:
                n = os.write(self.master, view)
            except BlockingIOError:
                continue
            except OSError as exc:
                raise ProtocolError(f"pty write failed: {exc.strerror}", path=self.path) from exc
            view = view[n:]

    def read(self, timeout: float) -> bytes:
        """What the reader sent (commands), waiting up to ``timeout`` s; ``ReaderGone`` once
        a reader that was seen closed the slave."""
        events = 0
        for _, ev in self._poll_in.poll(int(timeout * 1000)):
            events |= ev
        if events & select.POLLIN:
            try:
                return os.read(self.master, 65536)
            except BlockingIOError:
                return b""
            except OSError:
                if self._reader_seen:
                    raise ReaderGone("the reader closed the pty", path=self.path) from None
                return b""
        if events & select.POLLHUP:
            if self._reader_seen:
                raise ReaderGone("the reader closed the pty", path=self.path)
            time.sleep(min(timeout, 0.01))
        else:
            self._reader_seen = True
        return b""

    def close(self) -> None:
        if self.master >= 0:
            os.close(self.master)
            self.master = -1

    def __enter__(self) -> PtyPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialPort:
    """A real serial port (or any pyserial URL: ``loop://``, ``socket://host:port``, ...)."""

    def __init__(self, url: str, baud: int = 921600) -> None:
        import serial

        try:
            self._port = serial.serial_for_url(url, baudrate=baud, timeout=1, write_timeout=5)
        except (serial.SerialException, ValueError) as exc:
            raise InputError(f"cannot open serial port: {exc}", path=url) from exc
        self.path = url

    def write(self, data: bytes) -> None:
        self._port.write(data)

    def close(self) -> None:
        self._port.flush()
        self._port.close()

    def __enter__(self) -> SerialPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def expected_frames(frames: Sequence[WireFrame], faulted: dict[int, str]) -> list[WireFrame]:
    """The frames a reader must receive intact: every frame not dropped or flipped."""
    return [f for f in frames if f.index not in faulted and f.type >= 0]


def expected_lost(frames: Sequence[WireFrame], faulted: dict[int, str]) -> int:
    """How many faulted frames a sequence-gap counter can see (a later frame of its stream came)."""
    last_ok: dict[tuple[int, int], int] = {}
    for f in frames:
        if f.index not in faulted and f.type >= 0:
            last_ok[(f.type, f.sensor)] = f.index
    return sum(
        1 for f in frames if f.index in faulted and f.index < last_ok.get((f.type, f.sensor), -1)
    )


def trials_from_file(path: str, **filters: Any) -> Iterator[Trial]:
    """A recorded session (MCAP file or folder) as a trial source."""
    from tacticli.store.cache import read_cached

    yield from read_cached(path, **filters)


def simulated_trials(
    sensor: str,
    n: int,
    obj: str | None = None,
    movement: str | None = None,
    morphology: str | None = None,
    seed: int = 0,
    model: str = "biotac",
) -> Iterator[Trial]:
    """The first ``n`` trials of a simulated rig (``tacticli.sim.biotac``, ``.cyskin``) filtered;
    ``model="sp"``: the BioTac SP (24 electrodes, what ``acquire sim biotac --model sp`` makes)."""
    import importlib
    import inspect
    import itertools

    from tacticli.sim import objects as catalogue

    try:
        mod = importlib.import_module(f"tacticli.sim.{sensor}")
        simulate = getattr(mod, f"simulate_{sensor}")
    except (ImportError, AttributeError) as exc:
        raise InputError(
            f"the simulated {sensor} rig is not available ({exc}); use --from FILE.mcap",
            field="SENSOR",
        ) from exc
    sets = catalogue.BIOTAC_OBJECT_SETS if sensor == "biotac" else catalogue.CYSKIN_OBJECT_SETS
    objs = next(iter(sets.values()))
    if obj is not None:
        objs = tuple(o for o in objs if o.name == obj)
        if not objs:
            names = ", ".join(o.name for o in next(iter(sets.values())))
            raise InputError(
                f"unknown simulated object {obj!r}; expected one of {names}", field="--object"
            )
    params = inspect.signature(simulate).parameters
    # The two rigs name their knobs differently (repeats/trials; morphologies only on CySkin).
    kwargs: dict[str, Any] = {
        "objects": objs,
        "repeats": n,
        "trials": n,
        "sessions": 1,
        "seed": seed,
    }
    if model != "biotac":
        if "model" not in params:
            raise InputError(f"the simulated {sensor} rig has no model {model!r}", field="--model")
        kwargs["model"] = model
    if morphology is not None and "morphologies" in params:
        kwargs["morphologies"] = [morphology]
    default_moves = params["movements"].default if "movements" in params else None
    if movement is not None and isinstance(default_moves, tuple | list):
        moves = [m for m in default_moves if m.id == movement]
        if not moves:
            ids = ", ".join(m.id for m in default_moves)
            raise InputError(
                f"unknown simulated movement {movement!r}; expected one of {ids}",
                field="--movement",
            )
        kwargs["movements"] = moves
    trials = simulate(**{k: v for k, v in kwargs.items() if k in params})
    if movement is not None and "movements" not in kwargs:
        trials = (t for t in trials if t.movement.id == movement)
    return itertools.islice(trials, n)


# -- a bridge that answers commands ----------------------------------------------------------
class Pools:
    """Which recorded trial answers "perform movement": an unused trial of the presented object
    under the requested pair, from a pool per (object, pair) shuffled with ``rng`` and
    reshuffled once used up (as ``replay identify``'s draws: :func:`replay_draws`).

    ``schedule`` (object names, one per presentation) says which object the world presents
    at each presentation; ``object`` presents one object throughout; a command that names its
    object (``"object"``: the host asked for it to be presented, as ``explore coopt`` does)
    overrides both. ``reuse=False``: a used-up pool refuses instead of reshuffling.
    """

    def __init__(
        self,
        trials: Sequence[Trial],
        rng: np.random.Generator,
        *,
        object: str | None = None,
        schedule: Sequence[str] | None = None,
        reuse: bool = True,
    ) -> None:
        self.trials = list(trials)
        self.reuse = reuse
        self.rng = rng
        self.object = object
        self.schedule = None if schedule is None else list(schedule)
        self.groups: dict[tuple[str, str], np.ndarray] = {}
        idx: dict[tuple[str, str], list[int]] = {}
        for i, t in enumerate(self.trials):
            idx.setdefault((t.object, t.pair), []).append(i)
        self.groups = {k: np.asarray(v) for k, v in idx.items()}
        self.left: dict[tuple[str, str], list[int]] = {}
        self.reused = 0
        if object is not None and not any(o == object for o, _ in self.groups):
            names = ", ".join(sorted({o for o, _ in self.groups}))
            raise InputError(f"no trials of object {object!r} (objects: {names})", field="--object")

    def presented(self, presentation: int) -> str | None:
        if self.schedule is not None:
            return self.schedule[presentation] if 0 <= presentation < len(self.schedule) else None
        return self.object

    def draw(self, presentation: int, pair: str, obj: str | None = None) -> Trial | str:
        """The trial to stream, or why the command is refused."""
        obj = obj or self.presented(presentation)
        if obj is None:
            return f"no object at presentation {presentation}"
        key = (obj, pair)
        if key not in self.groups:
            return f"no recorded trial of {obj} under {pair}"
        if not self.left.get(key):
            if key in self.left:
                if not self.reuse:
                    return f"no unused trial of {obj} under {pair}"
                self.reused += 1
            self.left[key] = [int(r) for r in self.rng.permutation(self.groups[key])]
        return self.trials[self.left[key].pop()]


def replay_draws(
    trials: Sequence[Trial],
    *,
    seed: int = 0,
    run: int = 0,
    phase: str = "test",
    per_object: int = 10,
    session: str | None = None,
) -> Pools:
    """Pools that draw exactly what run ``run`` of ``replay identify --seed SEED`` draws in
    ``phase`` (``test``: the validation; ``correct``: the supervised correction) on a session:
    the same presentation order (``per_object`` presentations of each object, objects sorted)
    and, for the same requested movements, the same trials. ``trials`` are the session's
    trials in recorded order (a features table of them has its rows in the same order)."""
    from tacticli.replay.common import children, spawn_seeds

    if phase not in ("test", "correct"):
        raise InputError(f"expected test or correct, got {phase!r}", field="phase")
    if session is not None:
        trials = [t for t in trials if t.session == session]
    if not trials:
        raise InputError("no trials to draw from", field="session")
    _, cor, test, _, _ = children(spawn_seeds(seed, run + 1)[run], 5)
    rng = np.random.default_rng(test if phase == "test" else cor)
    objects = sorted({t.object for t in trials})
    order = rng.permutation(np.repeat(np.arange(len(objects)), per_object))
    return Pools(trials, rng, schedule=[objects[int(o)] for o in order])


def coopt_draws(trials: Sequence[Trial], *, seed: int = 0, run: int = 0) -> Pools:
    """Pools that draw exactly what run ``run`` of ``replay coopt --seed SEED`` draws (the
    initial belief first, then one more trial per object at each iteration of a pair) on a
    table of ``trials`` (in recorded order, every object under every pair): each (object,
    pair)'s trials in the replay's order (:func:`tacticli.replay.coopt.coopt_draw_order`),
    none reused. The object comes with each command."""
    from tacticli.replay.cooptimiser import coopt_draw_order, coopt_seed

    trials = list(trials)
    if not trials:
        raise InputError("no trials to draw from", field="--from")
    pairs = sorted({t.pair for t in trials})  # a features table's order (FeatureTable.pairs)
    objects = sorted({t.object for t in trials})
    rows: dict[tuple[str, str], list[int]] = {}
    for i, t in enumerate(trials):
        rows.setdefault((t.object, t.pair), []).append(i)
    grid = [[np.asarray(rows.get((o, p), []), int) for o in objects] for p in pairs]
    pools = Pools(trials, np.random.default_rng(0), reuse=False)
    order = coopt_draw_order(grid, coopt_seed(seed, run)[0])
    for p, per in zip(pairs, order, strict=True):
        for o, perm in zip(objects, per, strict=True):
            if len(perm):
                pools.left[(o, p)] = [int(r) for r in perm[::-1]]  # draw() pops from the end
    return pools


@dataclass
class BridgeStats:
    """What a commanded emulator did: commands per code, replies per status, trials streamed."""

    commands: int = 0
    performed: int = 0
    refused: int = 0
    aborted: int = 0
    malformed: int = 0
    streamed: list[str] = field(default_factory=list)
    frames: EmulatorStats = field(default_factory=EmulatorStats)
    stopped: str = "done"

    def as_dict(self) -> dict[str, Any]:
        return {
            "commands": self.commands,
            "performed": self.performed,
            "refused": self.refused,
            "aborted": self.aborted,
            "malformed_commands": self.malformed,
            "trials_streamed": len(self.streamed),
            **{k: v for k, v in self.frames.as_dict().items() if k not in ("elapsed_s", "stopped")},
            "stopped": self.stopped,
        }


class Bridge:
    """A sensor bridge with a command channel (PROTOCOL.md, types 0x30/0x31) on a pty.

    For each "perform movement" command it replies ``accepted``, streams the trial ``pools``
    draws for the command's presentation and pair (trial-start event, frames, trial-end event)
    and replies ``done`` with ``{"trial": <recorded id>, "object": ..., "labels": {...}}`` (what
    the world presented, so a session against it can be scored); a request it
    cannot serve is ``refused`` with the reason; ``abort`` stops the movement under way
    (``failed``: aborted) and is answered ``done``; ``ping`` is answered ``done``. With
    ``commands=False`` it never replies and reads the operator's lines instead (``lines``:
    ``PAIR [PRESENTATION]`` each), as a rig without a bridge would be driven by hand or by a
    robot command; ``PAIR PRESENTATION OBJECT`` names the object too. ``taxel_offset`` is
    added to every CySkin count on the wire (see :func:`shift_taxels`).
    """

    def __init__(
        self,
        port: PtyPort,
        pools: Pools,
        *,
        speed: float = math.inf,
        faults: Faults | None = None,
        raw_spi: bool = False,
        idle_s: float = 0.0,
        gap_s: float = 0.05,
        commands: bool = True,
        lines: Any = None,
        taxel_offset: int = 0,
    ) -> None:
        self.port = port
        self.taxel_offset = taxel_offset
        self.pools = pools
        self.speed = speed
        self.faults = faults or Faults()
        self.raw_spi = raw_spi
        self.idle_s = idle_s
        self.gap_s = gap_s
        self.commands = commands
        self.lines = lines
        self.layout = Layout()
        self.parser = tsf.FrameParser()
        self.stats = BridgeStats()
        self._pending: list[tsf.Frame] = []
        self._abort: int | None = None

    # -- wire
    def _send(self, frames: Iterable[WireFrame]) -> None:
        for f in frames:
            self.port.write(f.data)

    def _reply(self, rid: int, status: int, text: str = "{}") -> None:
        self._send([self.layout.reply(rid, status, text)])

    def _poll(self, timeout: float) -> None:
        data = self.port.read(timeout)
        if data:
            self._pending += [f for f in self.parser.feed(data) if f.type == tsf.COMMAND]

    def run(self) -> BridgeStats:
        """Serve commands (or operator lines) until the reader closes the port."""
        try:
            if self.commands:
                while True:
                    self._poll(0.1)
                    while self._pending:
                        self._handle(self._pending.pop(0))
            else:
                for line in self.lines:
                    parts = line.split()
                    if not parts:
                        continue
                    pres = int(parts[1]) if len(parts) > 1 else 0
                    self._perform(None, pres, parts[0], parts[2] if len(parts) > 2 else None)
        except ReaderGone:
            self.stats.stopped = "reader closed"
        st = self.parser.stats
        self.stats.malformed += st.malformed
        return self.stats

    def _handle(self, f: tsf.Frame) -> None:
        import json

        rid, code, text = f.value
        self.stats.commands += 1
        if code == tsf.CMD_PING:
            self._reply(rid, tsf.DONE)
            return
        if code == tsf.CMD_ABORT:
            self._reply(rid, tsf.DONE)  # nothing under way: aborts end inside _perform
            return
        try:
            cmd = json.loads(text)
            mov = str(cmd["movement"])
            morph = str(cmd.get("morphology") or "none")
            pres = int(cmd.get("presentation", 0))
            obj = None if cmd.get("object") is None else str(cmd["object"])
        except (ValueError, KeyError, TypeError) as exc:
            self.stats.refused += 1
            self._reply(rid, tsf.REFUSED, f"expected JSON with a movement id ({exc})")
            return
        self._perform(rid, pres, f"{mov}@{morph}", obj)

    def _perform(
        self, rid: int | None, presentation: int, pair: str, obj: str | None = None
    ) -> None:
        import json

        if "@" not in pair:
            pair = f"{pair}@none"
        trial = self.pools.draw(presentation, pair, obj)
        if isinstance(trial, str):
            self.stats.refused += 1
            if rid is not None:
                self._reply(rid, tsf.REFUSED, trial)
            return
        if self.taxel_offset:
            trial = shift_taxels(trial, self.taxel_offset)
        try:
            frames = list(
                self.layout.trial(trial, raw_spi=self.raw_spi, idle_s=self.idle_s, gap_s=self.gap_s)
            )
        except InputError as exc:  # a trial the wire cannot carry: say so, serve the next
            self.stats.refused += 1
            if rid is not None:
                self._reply(rid, tsf.REFUSED, f"trial {trial.trial_id}: {exc}")
            return
        if rid is not None:
            self._reply(rid, tsf.ACCEPTED)
        fz = self.faults
        n = len(self.stats.streamed)
        emu = Emulator(
            self._watch(iter(frames), rid),
            self.port.write,
            speed=self.speed,
            faults=Faults(fz.junk_rate, fz.flip_rate, fz.drop_rate, fz.junk_max, fz.seed + n),
            batch_bytes=4096,
            record=False,
        )
        st = emu.run()
        if st.stopped == "reader closed":
            raise ReaderGone("the reader closed the pty", path=self.port.path)
        total = self.stats.frames
        for k in ("frames", "sent", "dropped", "flipped", "junk", "junk_bytes", "bytes"):
            setattr(total, k, getattr(total, k) + getattr(st, k))
        self.stats.streamed.append(trial.trial_id)
        if rid is None:
            self.stats.performed += 1
            return
        if self._abort is not None:
            self.stats.aborted += 1
            self._reply(rid, tsf.FAILED, "aborted")
            self._reply(self._abort, tsf.DONE)
            self._abort = None
            return
        self.stats.performed += 1
        done = {"trial": trial.trial_id, "object": trial.object, "labels": dict(trial.labels)}
        self._reply(rid, tsf.DONE, json.dumps(done))

    def _watch(self, frames: Iterator[WireFrame], rid: int | None) -> Iterator[WireFrame]:
        """The trial's frames, stopping at an abort command for this movement."""
        for i, f in enumerate(frames):
            if rid is not None and self.commands and i % 64 == 0:
                self._poll(0)
                for c in [c for c in self._pending if c.value[1] == tsf.CMD_ABORT]:
                    self._pending.remove(c)
                    self.stats.commands += 1
                    self._abort = c.value[0]
                if self._abort is not None:
                    return
            yield f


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
