"""tacticli: tactile exploration studies from the shell, with results in Rerun."""

__version__ = "0.1.0"
