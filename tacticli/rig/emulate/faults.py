"""The paced writer that injects seeded faults (:class:`Emulator`) and what a reader must
receive despite them (``expected_frames``, ``expected_lost``)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tacticli.errors import InputError
from tacticli.rig import tsf
from tacticli.rig.emulate.frames import WireFrame
from tacticli.rig.emulate.ports import ReaderGone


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
