"""Who mounts a morphology when the next pair needs another: the operator, asked on stdin
(:class:`OperatorMount`), or the rig, trusted with the command's ``morphology``
(:class:`RigMount`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from tacticli.live.rig import Quit


class OperatorMount:
    """Asks the operator to mount a morphology: Enter when mounted, ``q`` stops the session
    (end of input too)."""

    def __init__(self, stdin: Any, out: Callable[[str], Any]) -> None:
        self.stdin, self.out = stdin, out

    def mount(self, morphology: str, was: str | None) -> None:
        now = "" if was is None else f" (replacing {was})"
        while True:
            self.out(f"mount morphology {morphology}{now} — Enter when mounted, q: stop > ")
            line = self.stdin.readline()
            answer = line.strip().lower() if line else "q"
            if answer in ("", "d", "done"):
                return
            if answer in ("q", "quit", "stop"):
                raise Quit
            self.out(f"unknown answer {answer!r}\n")


class RigMount:
    """The rig mounts what each "perform movement" command's ``morphology`` names: nothing is
    asked (PROTOCOL.md has no mount command)."""

    def mount(self, morphology: str, was: str | None) -> None:
        return None
