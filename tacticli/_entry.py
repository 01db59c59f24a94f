"""The console script and ``python -m tacticli``: Ctrl-C at any moment is one line, exit 130.

:func:`main` installs the SIGINT handler of :mod:`tacticli._sigint` before importing anything
heavy, then runs the CLI (which enters :func:`tacticli._sigint.command_body` around a command).
The handler lives apart so that the CLI imports it, not this module: no import circle.
"""

from __future__ import annotations

from tacticli._sigint import install


def main() -> None:
    install()
    from tacticli.cli.main import main as cli_main

    cli_main()
