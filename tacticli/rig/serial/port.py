"""The port side of an acquisition: a background thread that reads the port and parses as it goes
(:class:`PortReader`), opening a port (:func:`open_port`) and the parser of a wire format."""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from typing import Any

from tacticli.errors import InputError
from tacticli.rig import tsf


class _End(Exception):
    def __init__(self, reason: str) -> None:
        self.reason = reason


class PortReader(threading.Thread):
    """Reads a pyserial port, parses as it goes, hands chunks of frames to the main thread.

    While ``discard`` is set (the operator is at a prompt) parsed frames are counted and
    dropped. The queue ends with ``(None, reason)``: ``closed`` (port error or hang-up),
    ``idle`` (no byte for ``idle_timeout`` s) or ``stopped``.
    """

    def __init__(self, port: Any, parser: Any, idle_timeout: float | None = None) -> None:
        super().__init__(daemon=True, name="tacticli-port-reader")
        self.port = port
        self.parser = parser
        self.idle_timeout = idle_timeout
        self.queue: queue.Queue[tuple[list[tsf.Frame] | None, str]] = queue.Queue()
        self.discard = False
        self.discarded = 0
        self._stop_event = threading.Event()

    def run(self) -> None:
        reason = "stopped"
        port = self.port
        last = time.monotonic()
        try:
            while not self._stop_event.is_set():
                data = port.read(1)
                if data:
                    n = port.in_waiting
                    if n:
                        data += port.read(n)
                now = time.monotonic()
                if not data:
                    if self.idle_timeout is not None and now - last > self.idle_timeout:
                        reason = "idle"
                        break
                    continue
                last = now
                self._hand(self.parser.feed(data, time.time_ns()))
        except Exception:
            reason = "closed" if not self._stop_event.is_set() else "stopped"
        self._hand(self.parser.close())
        self.queue.put((None, reason))

    def _hand(self, frames: list[tsf.Frame]) -> None:
        if not frames:
            return
        if self.discard:
            self.discarded += len(frames)
        else:
            self.queue.put((frames, ""))

    def stop(self) -> None:
        self._stop_event.set()
        with contextlib.suppress(Exception):
            self.port.cancel_read()


def open_port(url: str, baud: int = 921600) -> Any:
    """A pyserial port for a device path, a pty path or any pyserial URL."""
    import serial

    try:
        return serial.serial_for_url(url, baudrate=baud, timeout=0.05)
    except (serial.SerialException, ValueError) as exc:
        raise InputError(f"cannot open serial port: {exc}", path=url) from exc


def make_parser(fmt: str) -> tsf.FrameParser | tsf.LineParser:
    if fmt == "tsf":
        return tsf.FrameParser(keep_payload=False)
    if fmt == "csv":
        return tsf.LineParser()
    raise InputError("expected tsf or csv", field="format")
