"""Every command explains itself: help on every option, examples on what tacticli writes."""

from __future__ import annotations

import importlib
from collections.abc import Iterator

import click
import pytest
from click.testing import CliRunner

from tacticli.cli.main import COMMANDS, cli


def _commands() -> Iterator[tuple[str, click.Command]]:
    def walk(cmd: click.Command, name: str) -> Iterator[tuple[str, click.Command]]:
        if isinstance(cmd, click.Group):
            for sub, c in cmd.commands.items():
                yield from walk(c, f"{name} {sub}")
        else:
            yield name, cmd

    for key, (module, attr, _) in COMMANDS.items():
        yield from walk(getattr(importlib.import_module(module), attr), key)


COMMAND_LIST = list(_commands())


def test_the_walk_reaches_every_command_and_subcommand():
    names = {n for n, _ in COMMAND_LIST}
    assert {
        "fit",
        "rank",
        "replay coopt",
        "replay identify",
        "acquire sim cyskin",
        "emulate",
    } <= names


@pytest.mark.parametrize("name,cmd", COMMAND_LIST, ids=[n for n, _ in COMMAND_LIST])
def test_every_visible_option_has_help(name: str, cmd: click.Command):
    missing = [
        p.opts[0]
        for p in cmd.params
        if isinstance(p, click.Option) and not p.hidden and not (p.help or "").strip()
    ]
    assert not missing, f"tacticli {name}: options without help: {missing}"
    assert (cmd.help or "").strip(), f"tacticli {name} has no docstring"


@pytest.mark.parametrize("name,cmd", COMMAND_LIST, ids=[n for n, _ in COMMAND_LIST])
def test_help_renders(name: str, cmd: click.Command):
    res = CliRunner().invoke(cli, [*name.split(), "--help"])
    assert res.exit_code == 0, res.output
    assert "Usage:" in res.output


def test_runs_is_the_count_and_seeds_a_hidden_alias():
    res = CliRunner().invoke(cli, ["replay", "coopt", "--help"])
    assert "--runs" in res.output and "--seeds" not in res.output
    res = CliRunner().invoke(cli, ["replay", "identify", "--help"])
    assert "--runs" in res.output and "--seeds" not in res.output
    # the examples use the session names the simulator writes (day1, day2, day3)
    assert "--train-session day1" in res.output and "--test-session day3" in res.output
