"""The ``tacticli`` entry point: registers command groups, turns TacticliError into exit codes."""

from __future__ import annotations

import importlib
import sys

import click

from tacticli import __version__
from tacticli.errors import TacticliError

# (module, attribute) of every command or group; imported lazily so `tacticli --help` stays fast.
COMMANDS: dict[str, tuple[str, str]] = {
    "info": ("tacticli.cli.store", "info"),
    "acquire": ("tacticli.cli.acquire", "acquire"),
    "validate": ("tacticli.cli.store", "validate"),
    "recover": ("tacticli.cli.store", "recover"),
    "view": ("tacticli.cli.viz", "view"),
    "import": ("tacticli.cli.importers", "import_group"),
    "datasets": ("tacticli.cli.datasets", "datasets"),
    "emulate": ("tacticli.cli.serial", "emulate"),
    "encode": ("tacticli.cli.encode", "encode_group"),
    "evaluate": ("tacticli.cli.evaluate", "evaluate"),
    "replay": ("tacticli.cli.replay", "replay"),
    "fit": ("tacticli.cli.beliefs", "fit"),
    "rank": ("tacticli.cli.beliefs", "rank"),
    "classify": ("tacticli.cli.beliefs", "classify"),
    "run": ("tacticli.cli.run", "run"),
}


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        module, attr = COMMANDS[cmd_name]
        return getattr(importlib.import_module(module), attr)

    def invoke(self, ctx: click.Context):  # type: ignore[override]
        try:
            return super().invoke(ctx)
        except TacticliError as exc:
            click.secho(f"error: {exc}", fg="red", err=True)
            ctx.exit(exc.exit_code)
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            ctx.exit(130)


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
