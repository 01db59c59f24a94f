"""What the step kinds share: a step's input trials or table, its output file, its tasks, the
recording's loggers and the step names."""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from tacticli.errors import RecipeError
from tacticli.features import FeatureTable, read_table
from tacticli.fileio import write_atomic
from tacticli.recipes.spec import (
    STEP_KINDS,
    Option,
    RunContext,
    Step,
)
from tacticli.recipes.steps.results import Table, Trials
from tacticli.records import Trial


def _trials_of(ctx: RunContext, step: Step) -> list[Trial]:
    value = ctx.input(step)
    if isinstance(value, Trials):
        return list(value.trials)
    if isinstance(value, Path):
        from tacticli.store.cache import read_cached

        return read_cached(value)
    raise RecipeError(
        f"{step.mark}: {step.id}.input: expected trials (an acquire/import step "
        f"or an MCAP file), got a {type(value).__name__} step"
    )


def _table_of(ctx: RunContext, step: Step) -> FeatureTable:
    value = ctx.input(step)
    if isinstance(value, Table):
        return value.table
    if isinstance(value, Path):
        return read_table(value)
    raise RecipeError(
        f"{step.mark}: {step.id}.input: expected a features table (an encode "
        f"step or a .parquet/.csv file), got a {type(value).__name__} step"
    )


def _name(step: Step) -> str | None:
    """The step's output file as the recipe names it (relative to the output folder)."""
    name = step.params.get("output")
    return str(name) if name else None


def _write_json(path: Path, doc: Any) -> None:
    text = json.dumps(doc, indent=1)
    write_atomic(path, lambda fh: fh.write(text), binary=False)


def _out(ctx: RunContext, step: Step) -> Path | None:
    name = step.params.get("output")
    return ctx.out(str(name)) if name else None


def _counted(items: Iterable[Any], bar: Any) -> Iterator[Any]:
    for item in items:
        yield item
        bar.update(1)


def _tasks(ctx: RunContext, step: Step, table: FeatureTable) -> list[str]:
    task = ctx.param(step, "task")
    tasks = task if isinstance(task, list) else [task]
    bad = [t for t in tasks if t not in table.tasks and t != "object"]
    if bad:
        raise RecipeError(
            f"{step.mark}: {step.id}.task: no label column {bad[0]!r}; the table has "
            f"{', '.join(table.tasks) or 'none'}"
        )
    return tasks


def _logger(target: str, arg: Callable[[Any], tuple[tuple[Any, ...], dict[str, Any]]]):
    """A step's ``log``: import ``module:function`` of tacticli.viz only when a recording is
    open, and call it with the sink and what ``arg(result)`` picks from the step's result."""

    def log(ctx: RunContext, step: Step, result: Any) -> None:
        module, _, attr = target.partition(":")
        fn = getattr(importlib.import_module(module), attr)
        args, kwargs = arg(result)
        fn(ctx.sink, *args, **kwargs)

    return log


_COMMON = {"output": Option("path", help="file to write in the output folder", writes=True)}


def step_names() -> Sequence[str]:
    return sorted(STEP_KINDS)
