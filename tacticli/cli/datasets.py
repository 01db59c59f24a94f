"""``tacticli datasets``: the dataset cards."""

from __future__ import annotations

from pathlib import Path

import click

from tacticli.cli._common import echo_json, echo_table, json_option


@click.command("datasets")
@click.argument("name", required=False)
@click.option(
    "--dir",
    "directory",
    type=click.Path(path_type=Path),
    default=None,
    help="Read cards from this folder instead of the checkout's datasets/ or the package.",
)
@json_option
def datasets(name: str | None, directory: Path | None, as_json: bool) -> None:
    """List the known datasets (source, license status, trials, how to import), or show one.

    \b
    tacticli datasets
    tacticli datasets scimeca2020
    tacticli datasets --json
    """
    from tacticli.datasets_catalog import get_card, list_cards

    if name is None:
        cards = list_cards(directory)
        if as_json:
            echo_json([c.as_dict() for c in cards])
        else:
            echo_table([c.row() for c in cards])
        return
    card = get_card(name, directory)
    if as_json:
        echo_json(card.as_dict())
    else:
        click.echo(card.text.rstrip())
