"""``tacticli run``: a whole study from one YAML recipe."""

from __future__ import annotations

import contextlib

import click

from tacticli.cli._common import echo_json, echo_table, json_option, progress
from tacticli.recipes import load_recipe, plan, run_recipe
from tacticli.recipes.runner import output_folder


@click.command()
@click.argument("recipe", type=click.Path())
@click.option("--set", "overrides", multiple=True, metavar="STEP.OPTION=VALUE",
              help="Override a step option (repeatable), e.g. --set replay.seeds=100.")  # fmt: skip
@click.option("-o", "--output", type=click.Path(file_okay=False), default=None,
              help="Output folder (default: the recipe's `output`, else out/<name>).")  # fmt: skip
@click.option("--dry-run", is_flag=True,
              help="Show the plan and which steps the cache serves; run nothing.")  # fmt: skip
@click.option("--no-cache", is_flag=True, help="Recompute every step.")
@json_option
def run(
    recipe: str,
    overrides: tuple[str, ...],
    output: str | None,
    dry_run: bool,
    no_cache: bool,
    as_json: bool,
) -> None:
    """Validate a recipe, then run its steps; results go to one output folder.

    \b
    tacticli run recipes/quickstart.yaml
    tacticli run recipes/scimeca2020-real.yaml --set replay.seeds=100 --dry-run
    """
    r = load_recipe(recipe, overrides, output)
    if dry_run:
        rows = plan(r, use_cache=not no_cache)
        if as_json:
            echo_json({"recipe": r.path, "hash": r.hash, "output": str(r.output), "plan": rows})
            return
        click.echo(f"recipe {r.path} (hash {r.hash}) -> {r.output}")
        echo_table(rows)
        return
    echo = (lambda _msg: None) if as_json else (lambda msg: click.echo(msg, err=True))
    with contextlib.ExitStack() as stack:
        sink = None
        stack.enter_context(output_folder(r.output))  # before the recording is opened
        if r.rrd:
            from tacticli.viz import Sink

            sink = stack.enter_context(Sink(r.output / r.rrd, command="run"))
        report = run_recipe(
            r,
            use_cache=not no_cache,
            sink=sink,
            echo=echo,
            progress=None if as_json else _bar,
            lock=False,
        )
    if as_json:
        echo_json(report)
        return
    click.echo(f"\nresults: {r.output / 'report.md'} (and report.json)")
    if report.get("rrd"):
        click.echo(f"rerun:   {report['rrd']}  (tacticli view {report['rrd']})")


def _bar(length: int | None, label: str):
    """A step's own progress bar: click's, on stderr, indented under the step's line."""
    return progress(None, length=length or 0, label=f"  {label}")
