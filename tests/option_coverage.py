"""Which options of which ``tacticli`` command the suite passes on a command line (issue 19, 4).

While the suite runs, :func:`install` wraps click's ``Parameter.consume_value`` (the one place where
click decides that a value came from the command line) and records ``(command, option)`` for every
option the parser produced, whether the command was run through ``CliRunner`` or called directly.
Command lines given to subprocesses (``tacticli ...``, ``python -m tacticli ...``,
``python -c "from tacticli.cli.X import cmd; cmd()" ...``) are recorded too and parsed afterwards
with click's resilient parsing, which goes through the same wrapped method.

tests/conftest.py gathers the records of every xdist worker on the controller and, after a complete
run, fails the session with one line per option that no test passed (see
tests/cli/unexercised_options.txt for the few that cannot run in CI; it is empty). The tests
that pass the options and check their effect are tests/cli/test_*_options.py and the tests of
each feature.
"""

from __future__ import annotations

import contextlib
import re
import shlex
import subprocess
from collections.abc import Iterator
from pathlib import Path

import click
from click.core import ParameterSource

ALLOW_LIST = Path(__file__).parent / "cli" / "unexercised_options.txt"

# Whether a complete run fails when an option is never passed (else it only lists them);
# ``pytest --option-coverage`` always fails. A partial run never does (see _complete_run in
# tests/conftest.py).
FAIL_SESSION = True

# click's own option; test_help covers it for every command
IGNORED = {"--help"}

_seen_commands: set[tuple[int, str]] = set()  # (id(command), option name)
_commands_by_id: dict[int, click.Command] = {}
_argvs: list[list[str]] = []
_installed = False


def command_tree() -> Iterator[tuple[str, click.Command]]:
    """Every command and group of ``tacticli`` with its path ("" for the root, "encode pca")."""
    from tacticli.cli.main import cli

    def walk(cmd: click.Command, path: str) -> Iterator[tuple[str, click.Command]]:
        yield path, cmd
        if isinstance(cmd, click.Group):
            ctx = click.Context(cmd, info_name=path or "tacticli")
            for name in cmd.list_commands(ctx):
                sub = cmd.get_command(ctx, name)
                assert sub is not None, f"{path} {name}"
                yield from walk(sub, f"{path} {name}".strip())

    yield from walk(cli, "")


def option_label(opt: click.Option) -> str:
    """The option's longest spelling (``--output`` for ``-o/--output``)."""
    return max(opt.opts, key=len)


def every_option() -> set[tuple[str, str]]:
    """``(command path, option)`` of every option of every command, help excluded."""
    out = set()
    for path, cmd in command_tree():
        for p in cmd.params:
            if isinstance(p, click.Option) and option_label(p) not in IGNORED:
                out.add((path, option_label(p)))
    return out


def install() -> None:
    """Start recording (idempotent); the wrappers only observe, they change no value."""
    global _installed
    if _installed:
        return
    _installed = True
    original = click.core.Parameter.consume_value

    def consume_value(self, ctx, opts):
        value, source = original(self, ctx, opts)
        if source is ParameterSource.COMMANDLINE and isinstance(self, click.Option):
            _commands_by_id[id(ctx.command)] = ctx.command
            _seen_commands.add((id(ctx.command), self.name))
        return value, source

    click.core.Parameter.consume_value = consume_value

    popen_init = subprocess.Popen.__init__

    def init(self, args, *a, **kw):
        try:
            argv = shlex.split(args) if isinstance(args, str) else [str(x) for x in args]
            tail = tacticli_args(argv)
            if tail is not None:
                _argvs.append(tail)
        except Exception:  # recording must never break a test's subprocess
            pass
        popen_init(self, args, *a, **kw)

    subprocess.Popen.__init__ = init


_DIRECT = re.compile(r"from (tacticli\.cli\.\w+) import (\w+)\s*;\s*\2\(\)")


def tacticli_args(argv: list[str]) -> list[str] | None:
    """The arguments after ``tacticli`` of a tacticli command line, else None.

    A ``python -c "from tacticli.cli.serial import serial; serial()" ...`` line comes back as
    ``["@tacticli.cli.serial:serial", ...]``: that command called without its parents.
    """
    if not argv:
        return None
    if Path(argv[0]).name == "tacticli":
        return argv[1:]
    if len(argv) >= 3 and "python" in Path(argv[0]).name:
        if argv[1] == "-m" and argv[2] in ("tacticli", "tacticli.cli.main"):
            return argv[3:]
        if argv[1] == "-c" and (m := _DIRECT.search(argv[2])):
            return [f"@{m[1]}:{m[2]}", *argv[3:]]
    return None


def _parse_offline(args: list[str]) -> None:
    """Parse a recorded subprocess command line with click's resilient parsing (nothing runs)."""
    import importlib

    from tacticli.cli.main import cli

    cmd: click.Command = cli
    name = "tacticli"
    if args and args[0].startswith("@"):
        module, attr = args[0][1:].split(":")
        cmd, name, args = getattr(importlib.import_module(module), attr), attr, args[1:]
    parent = None
    while True:
        ctx = cmd.make_context(name, list(args), parent=parent, resilient_parsing=True)
        if not isinstance(cmd, click.Group):
            return
        rest = [*ctx._protected_args, *ctx.args]
        if not rest:
            return
        name, sub, args = cmd.resolve_command(ctx, rest)
        if sub is None:
            return
        cmd, parent = sub, ctx


def seen() -> set[tuple[str, str]]:
    """``(command path, option)`` pairs recorded in this process so far."""
    for argv in _argvs:
        with contextlib.suppress(click.ClickException, click.exceptions.Exit, click.Abort):
            _parse_offline(argv)
    _argvs.clear()
    paths = {id(cmd): path for path, cmd in command_tree()}
    out = set()
    for cid, name in _seen_commands:
        if cid not in paths:
            continue  # a command object that is not part of the tree (a test's own)
        opt = next((p for p in _commands_by_id[cid].params if p.name == name), None)
        if opt is not None:  # None: click's own --help, which is not in ``params``
            out.add((paths[cid], option_label(opt)))
    return out


def read_allow_list(path: Path = ALLOW_LIST) -> dict[tuple[str, str], str]:
    """``{(path or "*", option): reason}`` from ``<command path> <option>  # reason`` lines."""
    out = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        spec, sep, reason = line.partition("#")
        words = spec.split()
        if not sep or not reason.strip() or not words or not words[-1].startswith("-"):
            raise ValueError(f"{path}:{n}: expected '<command path> <option>  # reason'")
        out[(" ".join(words[:-1]), words[-1])] = reason.strip()
    return out


def unexercised(
    seen_pairs: set[tuple[str, str]], allowed: dict[tuple[str, str], str]
) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """(options never passed and not allow-listed, allow-list entries that are stale)."""
    every = every_option()
    wild = {opt for (path, opt) in allowed if path == "*"}
    missing = sorted(
        (p, o) for p, o in every - seen_pairs if (p, o) not in allowed and o not in wild
    )
    stale = sorted(
        (p, o)
        for p, o in allowed
        if (p != "*" and ((p, o) not in every or (p, o) in seen_pairs))
        or (p == "*" and not any(o == opt for _, opt in every))
    )
    return missing, stale
