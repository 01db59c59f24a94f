"""The entry point: lazy command list, errors as exit codes."""

from __future__ import annotations

import subprocess
import sys

import click
from click.testing import CliRunner

from tacticli.cli.main import COMMANDS, cli


def test_listed_help_lines_are_the_commands_own():
    ctx = click.Context(cli)
    for name, (_, _, summary) in COMMANDS.items():
        assert cli.get_command(ctx, name).get_short_help_str(limit=1000) == summary, name


def test_top_level_help_lists_every_command_without_importing_them():
    code = (
        "import sys; from click.testing import CliRunner; from tacticli.cli.main import cli;"
        "r = CliRunner().invoke(cli, ['--help']); assert r.exit_code == 0, r.output;"
        "print(r.output); print('LOADED', *sorted(m for m in sys.modules"
        " if m.startswith('tacticli.cli.') or m in ('sklearn', 'rerun', 'mcap')))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    listed = {line.split()[0] for line in out.split("Commands:")[1].splitlines() if line.strip()}
    assert listed - {"LOADED"} == set(COMMANDS)
    loaded = out.rsplit("LOADED", 1)[1].split()
    assert loaded == ["tacticli.cli.main"]


def test_unknown_command_is_a_usage_error():
    res = CliRunner().invoke(cli, ["frobnicate"])
    assert res.exit_code == 2 and "No such command" in res.output


def test_command_help_imports_no_numerical_library():
    """`rank --help`, `encode pca --help` (issue 14 target 6: under 0.2 s) and `fit --help`
    import the command's module but not numpy, scikit-learn, pyarrow or rerun."""
    code = (
        "import sys; from click.testing import CliRunner; from tacticli.cli.main import cli\n"
        "for args in (['rank', '--help'], ['encode', 'pca', '--help'], ['fit', '--help']):\n"
        "    r = CliRunner().invoke(cli, args); assert r.exit_code == 0, r.output\n"
        "print(sorted(m for m in ('numpy', 'sklearn', 'scipy', 'pandas', 'pyarrow', 'rerun')"
        " if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


def test_evaluate_and_replay_help_import_no_scikit_learn():
    """`evaluate --help` and the replay commands' help import tacticli.evaluate but not
    scikit-learn (1.5-2 s), pandas or scipy.stats (0.5 s): the encoder clone and the
    bootstrap intervals import them on first use."""
    code = (
        "import sys; from click.testing import CliRunner; from tacticli.cli.main import cli\n"
        "for args in (['evaluate', '--help'], ['replay', 'coopt', '--help'],\n"
        "             ['replay', 'identify', '--help'], ['replay', 'session', '--help']):\n"
        "    r = CliRunner().invoke(cli, args); assert r.exit_code == 0, r.output\n"
        "print('tacticli.evaluate' in sys.modules,"
        " sorted(m for m in ('sklearn', 'pandas', 'scipy.stats') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "True []"
