"""Where the emulator's bytes go: a pseudo-terminal (:class:`PtyPort`) or a serial port."""

from __future__ import annotations

import os
import select
import time
import tty

from tacticli.errors import InputError, ProtocolError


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
