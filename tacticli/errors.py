"""One error hierarchy: the CLI turns each TacticliError into a one-line message and exit code."""

from __future__ import annotations


class TacticliError(Exception):
    """Base of every error tacticli raises on purpose; ``exit_code`` is what the CLI returns."""

    exit_code = 1

    def __init__(self, message: str, *, path: object | None = None, field: str | None = None):
        self.path = None if path is None else str(path)
        self.field = field
        where = ": ".join(p for p in (self.path, field) if p)
        super().__init__(f"{where}: {message}" if where else message)


class InputError(TacticliError):
    """A file, option or value the user gave is missing, malformed or impossible."""

    exit_code = 2


class FormatError(InputError):
    """A file exists but is not in the expected format (wrong layout, shape, columns)."""


class StoreError(TacticliError):
    """An MCAP session file could not be written or read as a tacticli session."""

    exit_code = 3


class OutputError(TacticliError):
    """An output file could not be written (disk full, no permission, not a folder)."""

    exit_code = 5
    reason = ""  # the message without the path


class DamagedFileError(StoreError):
    """Part of an MCAP file could not be read; ``report`` says what survived."""

    exit_code = 4


class NotFittedError(TacticliError, ValueError):
    """An encoder or belief model was used before ``fit``."""


class ProtocolError(TacticliError):
    """A serial stream or device misbehaved beyond what the reader can resynchronise."""


class RecipeError(InputError):
    """A YAML recipe is invalid; the message names file, line, column and what was expected."""
