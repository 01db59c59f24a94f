"""The ``tacticli`` entry point: registers command groups, turns TacticliError into exit codes."""

from __future__ import annotations

import importlib
import sys
from typing import Any

import click

from tacticli import __version__
from tacticli._sigint import command_body
from tacticli.errors import TacticliError

# (module, attribute, one-line help) of every command or group; imported lazily so that
# `tacticli --help` stays fast (tests/cli/test_main.py checks the help lines are current).
COMMANDS: dict[str, tuple[str, str, str]] = {
    "info": (
        "tacticli.cli.store",
        "info",
        "Summarise a session file or a folder of them (--rrd: its raw signals in Rerun).",
    ),
    "acquire": (
        "tacticli.cli.acquire",
        "acquire",
        "Record trials into MCAP sessions, from a simulated rig or a serial port.",
    ),
    "validate": (
        "tacticli.cli.store",
        "validate",
        "Say what is intact and what is not; exit 0 only if every file is intact.",
    ),
    "recover": (
        "tacticli.cli.store",
        "recover",
        "Rewrite every intact trial of an unfinished or damaged file into a finished one.",
    ),
    "view": (
        "tacticli.cli.viz",
        "view",
        "Open saved Rerun files in the viewer (native, or the web viewer with --web).",
    ),
    "import": (
        "tacticli.cli.importers",
        "import_group",
        "Import recordings made elsewhere (Scimeca HDF5, PHAC-2 .mat, CSV, ROS bags) into MCAP.",
    ),
    "export": (
        "tacticli.cli.export",
        "export",
        "Write a session in another tool's format (a ROS 2 bag that ros2 bag play reads).",
    ),
    "datasets": (
        "tacticli.cli.datasets",
        "datasets",
        "List the known datasets (source, license status, trials, how to import), or show one.",
    ),
    "emulate": (
        "tacticli.cli.serial",
        "emulate",
        "Stream a simulated or recorded session as TSF frames into a pty or serial port.",
    ),
    "explore": (
        "tacticli.cli.explore",
        "explore",
        "Explore live with the rig in the loop (DESIGN §6): every decision is recorded.",
    ),
    "encode": (
        "tacticli.cli.encode",
        "encode_group",
        "Encode trials into a features table, one encoder per (movement, morphology) pair.",
    ),
    "evaluate": (
        "tacticli.cli.evaluate",
        "evaluate",
        "Best-pair accuracy: train on all but one object per class, test on the held-out objects.",
    ),
    "replay": (
        "tacticli.cli.replay",
        "replay",
        "Replay explorations offline on recorded trials and compare policies over seeds.",
    ),
    "fit": (
        "tacticli.cli.beliefs",
        "fit",
        "Fit one class-conditional belief per (movement, morphology) pair and save it.",
    ),
    "rank": (
        "tacticli.cli.beliefs",
        "rank",
        "Rank pairs by how well they separate the classes (Bhattacharyya confusion, best first).",
    ),
    "classify": (
        "tacticli.cli.beliefs",
        "classify",
        "Posterior class of each trial (or object) under saved beliefs.",
    ),
    "run": (
        "tacticli.cli.run",
        "run",
        "Validate a recipe, then run its steps; results go to one output folder.",
    ),
}


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        module, attr, _ = COMMANDS[cmd_name]
        return getattr(importlib.import_module(module), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The command list from :data:`COMMANDS`, importing none of them."""
        limit = formatter.width - 6 - max(len(name) for name in COMMANDS)
        rows = [
            # a command's own shortening (click.utils.make_default_short_help is deprecated)
            (name, click.Command(name, help=COMMANDS[name][2]).get_short_help_str(limit))
            for name in self.list_commands(ctx)
        ]
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def main(self, *args: Any, **kwargs: Any) -> Any:  # type: ignore[override]
        """click's main, with a usage error (bad option value, missing argument) printed as
        one line naming the option and what was expected, not click's usage block."""
        if not kwargs.get("standalone_mode", True):
            return super().main(*args, **kwargs)
        try:
            rv = super().main(*args, **{**kwargs, "standalone_mode": False})
        except click.UsageError as exc:
            path = exc.ctx.command_path if exc.ctx is not None else "tacticli"
            click.secho(f"error: {exc.format_message()} (see: {path} --help)", fg="red", err=True)
            sys.exit(exc.exit_code)
        except click.ClickException as exc:
            exc.show()
            sys.exit(exc.exit_code)
        except click.exceptions.Abort as exc:
            if isinstance(exc.__cause__, KeyboardInterrupt):  # Ctrl-C outside the command
                click.echo("interrupted", err=True)
                sys.exit(130)
            click.echo("aborted", err=True)
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)

    def invoke(self, ctx: click.Context):  # type: ignore[override]
        try:
            with command_body():  # Ctrl-C raises KeyboardInterrupt here, exits at once elsewhere
                return super().invoke(ctx)
        except TacticliError as exc:
            click.secho(f"error: {exc}", fg="red", err=True)
            ctx.exit(exc.exit_code)
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            ctx.exit(130)
        except OSError as exc:
            # a write or read failing where no TacticliError names it (disk full, I/O error)
            where = f"{exc.filename}: " if exc.filename else ""
            click.secho(f"error: {where}{exc.strerror or exc}", fg="red", err=True)
            ctx.exit(5)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="tacticli")
def cli() -> None:
    """Record, encode, fit, rank and replay tactile exploration studies.

    \b
    tacticli import scimeca ../shared/datasets/scimeca2020/experiment_1 -o exp1.mcap
    tacticli info exp1.mcap
    """


def main() -> None:
    cli(prog_name="tacticli")


if __name__ == "__main__":
    sys.exit(main())
